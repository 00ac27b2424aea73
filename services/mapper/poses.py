"""A short history of ``nav/odom`` poses, interpolated at sensor stamps.

Waterlines carry the camera frame's stamp (often 0.1–0.3 s old when they arrive) and sonar
pings their own; placing them with the newest pose instead would smear a shore 20 m away
by metres while the boat turns. :class:`PoseBuffer` keeps ``horizon_s`` seconds of poses
and gives the pose at a stamp: linear in x, y and (wrapped) yaw between the two bracketing
samples; after the newest sample, up to ``max_extrapolation_s``, the unicycle prediction
from its v and omega; before the oldest (within ``tolerance_s``) the oldest; otherwise None.
"""

from __future__ import annotations

import bisect
import math
from typing import NamedTuple

from common.geo import wrap_angle


class Pose(NamedTuple):
    """A boat pose: ENU metres, yaw rad (ENU, CCW from east)."""

    x: float
    y: float
    yaw: float


class _Sample(NamedTuple):
    t: float
    x: float
    y: float
    yaw: float
    v: float
    omega: float


class PoseBuffer:
    """Odometry poses by stamp (clock s); see the module docstring."""

    def __init__(
        self, horizon_s: float = 3.0, max_extrapolation_s: float = 0.25, tolerance_s: float = 0.05
    ) -> None:
        self.horizon_s = horizon_s
        self.max_extrapolation_s = max_extrapolation_s
        self.tolerance_s = tolerance_s
        self._t: list[float] = []
        self._s: list[_Sample] = []

    def __len__(self) -> int:
        return len(self._s)

    def add(
        self, t: float, x: float, y: float, yaw: float, v: float = 0.0, omega: float = 0.0
    ) -> None:
        """Insert a pose (in stamp order; a repeated stamp replaces the sample)."""
        s = _Sample(t, x, y, yaw, v, omega)
        i = bisect.bisect_left(self._t, t)
        if i < len(self._t) and self._t[i] == t:
            self._s[i] = s
        else:
            self._t.insert(i, t)
            self._s.insert(i, s)
        cut = bisect.bisect_left(self._t, self._t[-1] - self.horizon_s)
        if cut > 0:
            del self._t[:cut], self._s[:cut]

    @property
    def latest(self) -> _Sample | None:
        return self._s[-1] if self._s else None

    def at(self, t: float) -> Pose | None:
        """The pose at stamp ``t``, or None when ``t`` is outside the covered span."""
        if not self._s:
            return None
        i = bisect.bisect_right(self._t, t)
        if i == len(self._s):
            s = self._s[-1]
            dt = t - s.t
            if dt > self.max_extrapolation_s:
                return None
            yaw_mid = s.yaw + 0.5 * s.omega * dt
            return Pose(
                s.x + s.v * dt * math.cos(yaw_mid),
                s.y + s.v * dt * math.sin(yaw_mid),
                wrap_angle(s.yaw + s.omega * dt),
            )
        if i == 0:
            s = self._s[0]
            return Pose(s.x, s.y, s.yaw) if s.t - t <= self.tolerance_s else None
        a, b = self._s[i - 1], self._s[i]
        f = (t - a.t) / (b.t - a.t)
        dyaw = wrap_angle(b.yaw - a.yaw)
        return Pose(a.x + f * (b.x - a.x), a.y + f * (b.y - a.y), wrap_angle(a.yaw + f * dyaw))
