"""Station keeping: hold the boat where it lost its path, or at a point it is given (pure:
poses in, a reference out).

Source: Huang, Dugmag, Barfoot, Shkurti, "Stochastic Planning for ASV Navigation Using
Satellite Images" (ICRA 2023), its lessons learned ("stop and stabilise") and Sec.
"Local Path Tracking and Control" (the MPC that holds the point).

With no usable path (none yet, stale, infeasible, or while waiting for a replan) the
boat must not drift with the wind on zero thrust; and when the local path is one point
(the executor's explicit hold, e.g. sampling at a target) that point is to be held. The
point is held with the tracking
MPC itself (:mod:`.mpc`), given a one-point reference: every one of its K states is the
held point, every reference control (0, 0), and the speed bound lowered to ``v_max``
(0.5 m/s) for these solves.

The MPC's model is a unicycle (it cannot move sideways), so the reference heading says
how to get back:

* farther than ``face_m`` (1.5 m) from the point: the bearing to the point (turn
  towards it and go), until closer than ``settle_m`` (0.5 m) (hysteresis, so the
  heading reference does not flip on the boundary);
* otherwise: the boat's current heading (no turning for its own sake; the position
  weight corrects along the heading, ahead or astern, and turns a little for a
  sideways error). Near the point the bearing is meaningless (GPS noise), which is why
  the heading is not chased there.

The MPC's model is kinematic: the speed it commands is what it expects, wind or not. The
thrust model drives feed-forward when tracking (``k_v_fb`` 0 in the simulated Heron's
gains: GPS speed feedback only roughens the thrust there), but a held boat is
all disturbance: without feedback the wind wins until the position error makes the
MPC ask for the speed that balances it, and a boat pushed from astern cannot back into
it (-0.3 m/s feed-forward gives 5 N astern against 6 N of a 5 m/s wind). So while
holding, the thrust model runs with the speed feedback ``k_v_fb`` (1: the command is
boosted by its shortfall against the measured speed). In a gusty 5 m/s wind the
simulated Heron, losing its path at 0.8 m/s, then stays within 1.4 m of where it lost it
for 60 s, against 3.0-3.4 m without the feedback and 17-20 m on zero thrust
(``tests/services/controller/test_station.py``, 2 seeds); the GPS speed noise
(0.08 m/s) costs 0.05 of thrust.

The point is latched (:meth:`StationKeeper.hold`) at the measured position the first
time it is asked for, and kept until :meth:`StationKeeper.release` (the node releases
it when it tracks a path again or loses its odometry). A boat found farther than
``relatch_m`` (5 m) from its point was not under this controller's authority in the
meantime (disarmed, in the autopilot's HOLD, towed); it is latched again where it is
rather than driven back across the lake.

A point that is *given* (:meth:`StationKeeper.hold_at`: the one-point local path) is
latched as given, wherever the boat is, and driven to with the same face/settle logic at
``v_max``; there is no ``relatch_m`` for it (it was asked for). The same point again
(within ``SAME_POINT_M``, 1 cm) keeps the latch and the heading mode; another point is a
new latch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from services.controller.prediction import Pose
from services.controller.reference import Reference

SAME_POINT_M = 0.01
"""A given point this close (m) to the latched one is the same point (:meth:`hold_at`)."""


@dataclass
class StationConfig:
    """Station keeping (TOML section ``[station]``; module doc)."""

    enabled: bool = True
    """False: zero thrust without a usable path (the boat drifts)."""
    v_max: float = 0.5
    """Speed bound (m/s) while holding."""
    face_m: float = 1.5
    """Farther than this (m) from the point: face it and go."""
    settle_m: float = 0.5
    """Closer than this (m): keep the current heading again."""
    relatch_m: float = 5.0
    """Farther than this (m) from the point: latch a new one where the boat is."""
    k_v_fb: float = 1.0
    """Speed feedback of the thrust model while holding (``thrust_model`` k_v_fb): the
    MPC's kinematic speed is realised against the wind."""

    def __post_init__(self) -> None:
        if not (self.v_max > 0 and 0 < self.settle_m < self.face_m < self.relatch_m):
            raise ValueError("station needs v_max > 0 and 0 < settle_m < face_m < relatch_m")
        if self.k_v_fb < 0:
            raise ValueError("station k_v_fb must be >= 0")


class StationKeeper:
    """The latched point and the heading mode (module doc)."""

    def __init__(self, cfg: StationConfig | None = None) -> None:
        self.cfg = cfg if cfg is not None else StationConfig()
        self.point: Pose | None = None
        self.facing = False
        self.latches = 0

    def release(self) -> None:
        """Forget the point (the next :meth:`hold` latches a new one)."""
        self.point = None
        self.facing = False

    def hold(self, x: float, y: float, yaw: float) -> Pose:
        """The point to hold for a boat measured at (x, y) (m) heading ``yaw`` (rad):
        the latched one, or (x, y, yaw) latched now (module doc)."""
        p = self.point
        if p is None or math.hypot(x - p.x, y - p.y) > self.cfg.relatch_m:
            self.point = Pose(float(x), float(y), float(yaw))
            self.facing = False
            self.latches += 1
        assert self.point is not None
        return self.point

    def hold_at(self, x: float, y: float, yaw: float) -> Pose:
        """Hold the given point (x, y) (m; ``yaw`` rad, the boat's heading when latched):
        latched unless it is the latched point already (within :data:`SAME_POINT_M`:
        latch and heading mode kept); never relatched for the boat's distance from it
        (module doc)."""
        p = self.point
        if p is None or math.hypot(x - p.x, y - p.y) > SAME_POINT_M:
            p = self.point = Pose(float(x), float(y), float(yaw))
            self.facing = False
            self.latches += 1
        return p

    def reference(self, boat: Pose, K: int) -> Reference:
        """The one-point MPC reference (K steps) for a boat at ``boat`` (the predicted
        pose) holding the latched point. Call :meth:`hold` or :meth:`hold_at` first."""
        p = self.point
        if p is None:
            raise RuntimeError("StationKeeper.reference before hold")
        dx, dy = p.x - boat.x, p.y - boat.y
        d = math.hypot(dx, dy)
        if d > self.cfg.face_m:
            self.facing = True
        elif d < self.cfg.settle_m:
            self.facing = False
        yaw = math.atan2(dy, dx) if self.facing else boat.yaw
        states = np.tile([p.x, p.y, yaw], (K, 1))
        return Reference(
            states=states,
            controls=np.zeros((K, 2)),
            s=np.zeros(K + 1),
            yaw0=yaw,
            progress=0.0,
            cross_track=d,
            length=0.0,
        )
