"""One device link's loss / retry state machine, shared by every device-facing service.

Source: the project's own device-loss rules (docs/architecture.md "Sonar": three failed
exchanges or an I/O error → lost, reopened every ``retry_interval_s``; "Vehicle bridge":
no autopilot HEARTBEAT for ``link_timeout_s`` → lost, reopened every ``link_timeout_s``),
merged into one pure machine. No threads, no I/O, no clock of its own: every call is given
``now`` (any monotonic clock, seconds), so a test drives it with plain numbers and a node
with ``common.clock.monotonic()``. A caller sharing one across threads guards it with its
own lock.

States:

- ``connecting``: no usable exchange yet since the process started.
- ``up``: the last exchange was usable (and, with a ``silence_timeout_s``, recent).
- ``lost``: given up on: ``lost_after`` successive failed exchanges, one ``fatal`` failure
  (an I/O error), a failed open, or silence for longer than ``silence_timeout_s``. The
  caller closes the connection and reopens it when :meth:`DeviceLink.should_retry` says.

What the caller reports, and what it learns (an :data:`Event` or None):

- :meth:`~DeviceLink.on_success` — a usable reply / heartbeat: ``"up"`` the first time,
  ``"back"`` after a loss, else None.
- :meth:`~DeviceLink.on_failure` — a failed exchange (timeout, refusal, bad reply; ``fatal``
  for an I/O error): None while tolerated; ``"lost"`` when it ends an ``up`` link,
  ``"failed"`` when the link was not up (never answered, or reopened and failing again).
  On either the caller closes the connection.
- :meth:`~DeviceLink.on_open` — an open attempt (either outcome) was made; a successful
  one also clears the failure count. :meth:`~DeviceLink.on_open_failed` — the attempt
  failed: the link is lost ("unavailable"), ``"failed"`` (or ``"lost"`` if it was up).
- :meth:`~DeviceLink.poll` — applies the silence timeout: ``"lost"`` / ``"failed"`` once,
  when it expires. :meth:`~DeviceLink.state_at` is the same verdict without changing
  anything (for readers on other threads).

Retry schedule: while not up, a reopen is due ``retry_interval_s`` after the last sign of
life or attempt (the latest of the last success, the last open attempt and the last failed
exchange) — right after a failure-driven loss that is one interval later; after a
silence-driven loss, whose silence already lasted the timeout, it may be at once.
"""

from __future__ import annotations

import math
from typing import Literal

LinkState = Literal["connecting", "up", "lost"]
Event = Literal["up", "back", "lost", "failed"]


class DeviceLink:
    """The loss / retry state machine of one device (module docstring).

    ``name``: how health and logs call the device (e.g. "Ping360"); ``lost_after``:
    successive failed exchanges that mark it lost (>= 1); ``retry_interval_s``: seconds
    between reopen attempts while it is not up; ``silence_timeout_s``: seconds without a
    success (or, before the first, since the last open attempt) after which it is lost
    (None: no silence rule, only failures count); ``silence_reason``: the health text of a
    silence loss (default "no reply for N s").
    """

    def __init__(
        self,
        name: str,
        lost_after: int = 3,
        retry_interval_s: float = 2.0,
        silence_timeout_s: float | None = None,
        silence_reason: str = "",
    ) -> None:
        if lost_after < 1:
            raise ValueError(f"{name}: lost_after must be >= 1, got {lost_after}")
        if not retry_interval_s > 0:
            raise ValueError(f"{name}: retry_interval_s must be > 0, got {retry_interval_s}")
        if silence_timeout_s is not None and not silence_timeout_s > 0:
            raise ValueError(f"{name}: silence_timeout_s must be > 0, got {silence_timeout_s}")
        self.name = name
        self.lost_after = int(lost_after)
        self.retry_interval_s = float(retry_interval_s)
        self.silence_timeout_s = silence_timeout_s
        self.silence_reason = silence_reason or (
            f"no reply for {silence_timeout_s:g} s" if silence_timeout_s else ""
        )
        self.state: LinkState = "connecting"
        self.failures = 0
        """Successive failed exchanges since the last success or open."""
        self.reason = ""
        """Why the link is lost ("" unless ``state`` is lost)."""
        self.losses = 0
        """Times the link went from up to lost."""
        self.opens = 0
        """Successful open attempts (the first is the connection, the rest reconnections)."""
        self.t_success: float | None = None
        self.t_attempt: float | None = None
        self.t_failure: float | None = None
        self._unavailable = False

    # -- reports ------------------------------------------------------------------------
    def on_success(self, now: float) -> Event | None:
        """A usable exchange at ``now``: ``"up"`` (first ever), ``"back"`` (after a loss or
        a failed open), else None."""
        self.t_success = now
        self.failures = 0
        if self.state == "up":
            return None
        came_back = self.state == "lost"
        self.state, self.reason, self._unavailable = "up", "", False
        return "back" if came_back else "up"

    def on_failure(self, now: float, reason: str, *, fatal: bool = False) -> Event | None:
        """A failed exchange at ``now`` (``reason`` for health); ``fatal``: lost at once.
        None while tolerated, else ``"lost"`` (it was up) or ``"failed"``: close the link."""
        self.t_failure = now
        self.failures += 1
        if not fatal and self.failures < self.lost_after:
            return None
        return self._lose(reason, unavailable=False)

    def on_open(self, now: float, ok: bool = True) -> None:
        """An open attempt at ``now``; ``ok``: it succeeded (the failure count restarts).
        A failed attempt that should mark the link lost is :meth:`on_open_failed`."""
        self.t_attempt = now
        if ok:
            self.opens += 1
            self.failures = 0

    def on_open_failed(self, now: float, reason: str) -> Event:
        """The open attempt at ``now`` failed (``reason``): lost ("unavailable")."""
        self.t_attempt = now
        return self._lose(reason, unavailable=True)

    def poll(self, now: float) -> Event | None:
        """Apply the silence timeout at ``now``; the event when it expired just now."""
        if self.state != "lost" and self._silent(now):
            return self._lose(self.silence_reason, unavailable=False)
        return None

    # -- queries ----------------------------------------------------------------------------
    def state_at(self, now: float) -> LinkState:
        """The state :meth:`poll` would leave at ``now`` (changes nothing)."""
        return "lost" if self.state != "lost" and self._silent(now) else self.state

    @property
    def retry_at(self) -> float | None:
        """When the next reopen is due (None while up; -inf when at once, never tried)."""
        if self.state == "up":
            return None
        marks = [t for t in (self.t_success, self.t_attempt, self.t_failure) if t is not None]
        return max(marks) + self.retry_interval_s if marks else -math.inf

    def retry_in(self, now: float) -> float:
        """Seconds (of ``now``'s clock) until the next reopen is due; 0 when it is due, up,
        or never tried."""
        at = self.retry_at
        return 0.0 if at is None or math.isinf(at) else max(at - now, 0.0)

    def should_retry(self, now: float) -> bool:
        """True when the link is not up and a (re)open attempt is due at ``now``."""
        at = self.retry_at
        return at is not None and now >= at

    @property
    def is_up(self) -> bool:
        return self.state == "up"

    @property
    def is_lost(self) -> bool:
        return self.state == "lost"

    @property
    def status_text(self) -> str:
        """Health text: "" while up, "connecting to NAME" before the first success, and
        "NAME lost: WHY; retrying every N s" (or "NAME unavailable: ...") while lost."""
        if self.state == "up":
            return ""
        if self.state == "connecting":
            return f"connecting to {self.name}"
        what = "unavailable" if self._unavailable else "lost"
        return f"{self.name} {what}: {self.reason}; retrying every {self.retry_interval_s:g} s"

    # -- internals --------------------------------------------------------------------------
    def _silent(self, now: float) -> bool:
        if self.silence_timeout_s is None:
            return False
        ref = self.t_success if self.t_success is not None else self.t_attempt
        return ref is not None and now - ref > self.silence_timeout_s

    def _lose(self, reason: str, *, unavailable: bool) -> Event:
        was_up = self.state == "up"
        if was_up:
            self.losses += 1
        self.state, self.reason, self._unavailable = "lost", reason, unavailable
        self.failures = 0
        return "lost" if was_up else "failed"
