"""The speed the boat makes under way on a crossing: the wind-aware crossing timer's speed.

Source: Huang, Dugmag, Barfoot, Shkurti, "Stochastic Planning for ASV Navigation Using
Satellite Images" (ICRA 2023), Sec. "Stochastic Edge Disambiguation": a stochastic edge is
traversable when the boat reaches its far end before a timer runs out. The paper's timer
is a fixed function of the edge's length at the boat's nominal speed; in a head wind or
drag (weeds) the boat is slower through no fault of the edge, and an open edge is decided
blocked (the campaign's gusts-01000: 194 s of a 193 s limit in a 6.3 m/s head wind). Here
the limit uses the speed the boat actually makes while under way on the crossing
(:class:`UnderwaySpeed`): the odometry's forward speed over ground, averaged over the
samples at or above ``underway_mps``. A blocked edge does not stretch it: the boat held
by a planner with no way (speed below ``underway_mps``) adds nothing, and one that detours
or circles makes its nominal speed (m/s throughout; s of the walker's clock).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any


@dataclass
class UnderwaySpeed:
    """Mean forward speed over ground (m/s) while under way, from odometry samples.

    ``add(t, v)``: a sample at clock ``t`` (s) of forward speed ``v`` (m/s); the interval
    since the previous sample (at most ``max_gap_s``: a gap in the odometry is not counted
    as time under way) counts as under way when ``|v| >= underway_mps``.
    """

    underway_mps: float
    max_gap_s: float = 1.0
    seconds: float = 0.0
    """Clock seconds under way so far."""
    metres: float = 0.0
    """Distance made under way so far (|v| integrated), m."""
    last_t: float | None = None

    def add(self, t: float, v: float) -> None:
        """One odometry sample (clock s, m/s); a non-finite one or one not after the last
        is ignored."""
        if not (math.isfinite(t) and math.isfinite(v)):
            return
        if self.last_t is not None and t > self.last_t and abs(v) >= self.underway_mps:
            dt = min(t - self.last_t, self.max_gap_s)
            self.seconds += dt
            self.metres += abs(v) * dt
        if self.last_t is None or t > self.last_t:
            self.last_t = t

    def mean_mps(self, min_seconds: float) -> float | None:
        """The mean speed under way (m/s), or None before ``min_seconds`` under way."""
        if self.seconds < min_seconds or self.seconds <= 0:
            return None
        return self.metres / self.seconds

    def to_dict(self) -> dict[str, Any]:
        """JSON-able state (the walker's snapshot)."""
        return {"seconds": self.seconds, "metres": self.metres, "last_t": self.last_t}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], underway_mps: float) -> UnderwaySpeed:
        """The state :meth:`to_dict` wrote (KeyError / TypeError / ValueError when malformed)."""
        last = d["last_t"]
        u = cls(underway_mps, seconds=float(d["seconds"]), metres=float(d["metres"]))
        u.last_t = None if last is None else float(last)
        if not (u.seconds >= 0 and u.metres >= 0):
            raise ValueError(f"underway {dict(d)!r}: negative seconds or metres")
        return u


def timer_speed(nominal_mps: float, mean_mps: float | None, max_stretch: float) -> float:
    """The speed (m/s) the crossing timer allows for: the mean under way speed, clamped to
    ``[nominal_mps / max_stretch, nominal_mps]`` (the timer never shrinks below the
    paper's, nor stretches beyond ``max_stretch`` times its crossing time); the nominal
    without a measurement."""
    if mean_mps is None:
        return nominal_mps
    return min(nominal_mps, max(nominal_mps / max_stretch, mean_mps))
