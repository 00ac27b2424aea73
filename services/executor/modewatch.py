"""Mode recovery after an autopilot link outage (pure: ``vehicle/status`` and clock time in).

ArduPilot's GCS failsafe (Rover ``FS_GCS_ENABLE``; the simulator's
``failsafe_timeout_s``) switches the autopilot to HOLD when the companion's heartbeats stop
for ``FS_GCS_TIMEOUT`` (3 s): a MAVLink link lost for longer, or the vehicle bridge
restarted after a crash, leaves the boat holding when the link is back, and the mission
would stall there. The executor, which owns the mission, asks for MANUAL again, but only
for the HOLD an outage left behind, never for an operator's:

* an *outage* is ``vehicle/status`` with ``link_ok`` false, or no ``vehicle/status`` for
  ``status_timeout_s`` (the bridge down);
* the mode to restore is the last one seen with the link up before the outage; only
  MANUAL is restored (a HOLD chosen before the outage stays);
* once the link is up again and the autopilot is armed and in HOLD, :meth:`ModeWatch.due`
  says "request MANUAL now", every ``retry_s``, for at most ``give_up_s``; the status
  showing MANUAL (or disarmed, or another mode set meanwhile) ends the recovery.

A HOLD set by an operator while the link is up is never undone: no outage preceded it.
Times are clock seconds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Outcome = Literal["restored", "gave_up", "cancelled"]


@dataclass
class ModeWatch:
    """See the module docstring. ``outage`` is true from an outage's start until it is
    resolved (MANUAL again, given up, or nothing to restore)."""

    status_timeout_s: float = 3.0
    retry_s: float = 2.0
    give_up_s: float = 30.0

    def __post_init__(self) -> None:
        self._last_t: float | None = None  # clock time of the latest status
        self._mode_before: str | None = None  # the mode with the link up, before an outage
        self.outage = False
        self._armed = False
        self._mode = ""
        self._link = False
        self._since: float | None = None  # when the link came back with HOLD to undo
        self._next = 0.0

    def on_status(self, t: float, armed: bool, mode: str, link_ok: bool) -> Outcome | None:
        """One ``vehicle/status`` at clock ``t``; how a pending recovery ended, if it did."""
        if self._last_t is not None and t - self._last_t > self.status_timeout_s:
            self._start_outage()
        self._last_t, self._armed, self._mode, self._link = t, armed, mode, link_ok
        if not link_ok:
            self._start_outage()
            return None
        if not self.outage:
            self._mode_before = mode
            return None
        # Outcomes are reported only for a recovery under way (a HOLD seen after the
        # outage); an outage that left the mode as it was ends silently.
        pending = self._since is not None
        if self._mode_before != "MANUAL" or not armed or mode not in ("HOLD", "MANUAL"):
            return self._end("cancelled", pending)
        if mode == "MANUAL":
            return self._end("restored", pending)
        if self._since is None:
            self._since, self._next = t, t
        return None

    def check(self, t: float) -> bool:
        """At clock ``t``: notices a silent bridge (no status for ``status_timeout_s``)."""
        if self._last_t is not None and t - self._last_t > self.status_timeout_s:
            self._start_outage()
        return self.outage

    def due(self, t: float) -> bool:
        """Whether to request MANUAL at clock ``t`` (then again after ``retry_s``)."""
        self.check(t)
        if not self.outage or self._since is None or not self._link:
            return False
        if t - self._since > self.give_up_s:
            return False
        if t < self._next:
            return False
        self._next = t + self.retry_s
        return True

    def gave_up(self, t: float) -> bool:
        """True once, when a recovery has run ``give_up_s`` without MANUAL coming back."""
        if self.outage and self._since is not None and t - self._since > self.give_up_s:
            self._end("gave_up")
            return True
        return False

    def _start_outage(self) -> None:
        if not self.outage:
            self.outage = True
            self._since = None

    def _end(self, how: Outcome, report: bool = True) -> Outcome | None:
        self.outage = False
        self._since = None
        self._mode_before = self._mode if self._link else None
        return how if report else None
