"""Position-jump guard: GLOBAL_POSITION_INT fixes the boat cannot have reached are held back
(pure; the caller's clock).

Source: the project's own rule (docs/architecture.md "Vehicle bridge"), after ArduPilot's
GPS glitch protection (EK3_GLITCH_RAD: a measurement too far from the prediction is
rejected; one that stays away resets the filter to it).

Consistency. A fix B is *consistent* with an earlier fix A when their distance (m,
great-circle on the mean Earth radius, within 0.5 % of WGS84) is at most
``max_speed_mps * dt + slack_m``: ``max_speed_mps`` is the fastest the boat may move
(m/s), ``slack_m`` the position noise a fix may carry (m), and ``dt`` (s) the time from A
to B by the autopilot's clock (GLOBAL_POSITION_INT ``time_boot_ms``), capped at the
receive-time difference + :data:`RX_SLACK_S` (so a forged boot time cannot make room for
a jump); when the autopilot's clock did not advance (a reboot, a repeated stamp) the
receive-time difference. The implied speed reported is distance / dt.

Decision, one fix at a time:

- a fix off the globe (latitude beyond ±90°, longitude beyond ±180°, not finite) is
  rejected as "invalid" and changes nothing else;
- the first fix is accepted;
- a fix consistent with the last accepted fix is accepted; if fixes were being rejected,
  that rejection spell ends ("recovered": the jump was an outlier);
- any other fix is rejected: nothing of it is used (no ``nav/odom`` from it). It starts or
  continues a rejection spell and becomes the spell's latest candidate;
- ``recover_fixes`` rejected fixes in a row, each consistent with the one before it (the
  run restarts at a fix that is not), make the last of them accepted: the track is
  "reanchored" there (the boat really is elsewhere: a position reset, a glitch that
  persisted). An accepted fix in between ends the spell, so a forged track interleaved
  with the true one never reanchors.

While a spell lasts, :attr:`JumpGuard.reason` is the health text of its first rejection.

Scope: this stops GPS glitches, position resets and a forged jump that got past the
address, id and signing checks. It is no defence against a sender who can inject accepted
packets at will: ``recover_fixes`` consistent fixes sent in a burst reanchor the track,
and fixes each within the limit of the one before walk it away. Those checks are the
defence against such a sender.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

RX_SLACK_S = 1.0  # s: how much longer than the receive-time gap the boot-time gap may be
EARTH_RADIUS_M = 6371008.8  # IUGG mean radius

Event = Literal["first", "ok", "jump", "held", "recovered", "reanchored", "invalid"]


@dataclass(frozen=True)
class Fix:
    """One position: WGS84 ``lat``/``lon`` (deg), ``t_boot`` the autopilot's time of it (s
    since its boot), ``t_rx`` when it arrived (s, the caller's monotonic clock)."""

    lat: float
    lon: float
    t_boot: float
    t_rx: float


@dataclass(frozen=True)
class Verdict:
    """The decision on one fix: ``accepted`` (use it), ``event`` (module doc: "first",
    "ok", "recovered", "reanchored" accepted; "jump" starts a spell, "held" continues it,
    "invalid" is off the globe), ``distance_m`` / ``dt_s`` from the last accepted fix (0
    for the first and an invalid one), ``rejected``: the fixes a spell that a "recovered" or
    "reanchored" fix ends had rejected (0 otherwise), ``reason``: the health text of the
    spell the fix started, continued or ended ("" otherwise)."""

    accepted: bool
    event: Event
    distance_m: float = 0.0
    dt_s: float = 0.0
    rejected: int = 0
    reason: str = ""

    @property
    def speed_mps(self) -> float:
        """The implied speed from the last accepted fix (m/s; inf for dt 0 and a move)."""
        if self.dt_s > 0:
            return self.distance_m / self.dt_s
        return math.inf if self.distance_m > 0 else 0.0


class JumpGuard:
    """Accepts or rejects position fixes by the rule of the module doc.

    ``max_speed_mps`` (m/s, > 0), ``slack_m`` (m, >= 0), ``recover_fixes`` (>= 1)."""

    def __init__(
        self, max_speed_mps: float = 10.0, slack_m: float = 5.0, recover_fixes: int = 10
    ) -> None:
        if not (max_speed_mps > 0 and slack_m >= 0 and recover_fixes >= 1):
            raise ValueError(
                "JumpGuard: need max_speed_mps > 0, slack_m >= 0 and recover_fixes >= 1"
            )
        self.max_speed_mps = float(max_speed_mps)
        self.slack_m = float(slack_m)
        self.recover_fixes = int(recover_fixes)
        self.last: Fix | None = None  # the last accepted fix
        self.candidate: Fix | None = None  # the latest rejected fix of the spell
        self.run = 0  # rejected fixes in a row, each consistent with the one before
        self.rejected = 0  # rejected fixes in this spell
        self.reason = ""  # the health text of the spell's first rejection ("" = no spell)

    @property
    def rejecting(self) -> bool:
        """True during a rejection spell."""
        return bool(self.reason)

    def check(self, fix: Fix) -> Verdict:
        """Decide on ``fix`` (module doc) and update the guard."""
        if not (abs(fix.lat) <= 90.0 and abs(fix.lon) <= 180.0):  # also NaN
            return Verdict(False, "invalid")
        last = self.last
        if last is None:
            self.last = fix
            return Verdict(True, "first")
        dist, dt = self.distance_m(last, fix), self.dt_s(last, fix)
        if self._consistent(dist, dt):
            event: Event = "recovered" if self.rejecting else "ok"
            return self._accept(fix, Verdict(True, event, dist, dt, self.rejected, self.reason))
        cand = self.candidate
        if cand is not None and self._consistent(self.distance_m(cand, fix), self.dt_s(cand, fix)):
            self.run += 1
        else:
            self.run = 1
        self.candidate = fix
        self.rejected += 1
        first = not self.rejecting
        if first:
            self.reason = (
                f"position jump rejected: {dist:.0f} m in {dt:.2f} s from the last accepted "
                f"fix (limit {self.max_speed_mps:g} m/s × dt + {self.slack_m:g} m)"
            )
        if self.run >= self.recover_fixes:
            # this fix is used: the spell rejected the ones before it
            v = Verdict(True, "reanchored", dist, dt, self.rejected - 1, self.reason)
            return self._accept(fix, v)
        return Verdict(False, "jump" if first else "held", dist, dt, reason=self.reason)

    # -- the rule ------------------------------------------------------------------------
    def _consistent(self, dist: float, dt: float) -> bool:
        return dist <= self.max_speed_mps * dt + self.slack_m

    @staticmethod
    def dt_s(a: Fix, b: Fix) -> float:
        """Seconds from ``a`` to ``b`` (module doc: boot time, capped by receive time)."""
        rx = b.t_rx - a.t_rx
        boot = b.t_boot - a.t_boot
        return min(boot, max(rx, 0.0) + RX_SLACK_S) if boot > 0 else max(rx, 0.0)

    @staticmethod
    def distance_m(a: Fix, b: Fix) -> float:
        """Great-circle distance from ``a`` to ``b`` (m; haversine on the mean radius)."""
        p1, p2 = math.radians(a.lat), math.radians(b.lat)
        dp, dl = p2 - p1, math.radians(b.lon - a.lon)
        h = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
        return 2.0 * EARTH_RADIUS_M * math.asin(math.sqrt(min(1.0, h)))

    def _accept(self, fix: Fix, verdict: Verdict) -> Verdict:
        self.last, self.candidate = fix, None
        self.run = self.rejected = 0
        self.reason = ""
        return verdict
