"""One ping in, its obstacle verdict out: detection + persistence (pure; no Zenoh, no device).

:func:`process_ping` is the whole per-ping algorithm of the paper's "Obstacle Detection with
Sonar" (``bench/`` times it): :func:`services.sonar.detect.detect` on the intensities, then
:class:`services.sonar.persistence.PersistenceFilter` on the detection, then the boat-frame
geometry. :func:`obstacles_message` turns the result into the ``sonar/obstacles`` message.

Geometry: ranges are from the transducer, which sits at boat FLU ``mount = (forward, left)``
metres (0.6, 0: the bow, as the simulator's Ping360); a detection at range ``r`` on
boat-frame bearing ``theta`` is the point ``mount + r (cos theta, sin theta)``.

What a ping says along its bearing (``sonar/obstacles``), rays starting at the transducer:

- ``[0, min_range_m)`` (2.5 m) — the blind zone: **unknown**. It is never reported free:
  ``clear_range_m`` is measured from the transducer and the free segment of a clear angle
  is ``[min_range_m, clear_range_m]``; a consumer must not clear the blind zone.
- a confirmed obstacle at ``r``: one point, and the angle is clear up to ``r``;
- an unconfirmed detection at ``r`` (first sighting, or inconsistent with the previous
  scan): no point, clear only up to ``r`` (what is behind it is not known);
- no detection: clear to the ping's full range.

:class:`DeadReckoning` integrates ``nav/odom`` (speed along the heading) into a smooth local
pose for the persistence filter's motion compensation (GPS jumps do not enter it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.messages import SonarObstacles
from services.sonar.angles import grad_to_boat_rad
from services.sonar.detect import DetectConfig, Detection, PingAnalysis, detect
from services.sonar.persistence import PersistenceFilter, Pose, Verdict

DEFAULT_DETECT = DetectConfig()


@dataclass(frozen=True)
class PingResult:
    """The outcome of one ping.

    ``angle_grad``: head angle (gradians CW from the bow); ``bearing``: boat-frame rad (CCW,
    0 = bow); ``range_m``: the ping's range; ``analysis``: the detection stage's output;
    ``verdict``: the persistence filter's; ``point``: boat FLU (x, y) m of the confirmed
    obstacle or None; ``clear_range_m``: the bearing is clear (beyond the blind zone) up to
    this range from the transducer.
    """

    angle_grad: int
    bearing: float
    range_m: float
    analysis: PingAnalysis
    verdict: Verdict
    point: tuple[float, float] | None
    clear_range_m: float

    @property
    def detection(self) -> Detection | None:
        return self.analysis.detection

    @property
    def confirmed(self) -> bool:
        return self.verdict.confirmed


def process_ping(
    intensities: np.ndarray,
    angle_grad: int,
    range_m: float,
    persistence: PersistenceFilter,
    detect_cfg: DetectConfig | None = None,
    *,
    stamp: float = 0.0,
    pose: Pose | None = None,
) -> PingResult:
    """Detection + persistence for one ping.

    ``intensities``: (n,) uint8 echo strengths; ``angle_grad``: the Ping360 head angle
    (gradians, clockwise from the bow); ``range_m``: metres covered by the n samples;
    ``persistence``: the filter (holds the per-bearing state, and the transducer mount);
    ``detect_cfg``: thresholds (default :class:`DetectConfig`); ``stamp``: the ping's time
    (s); ``pose``: the boat's local pose (x, y, yaw) at the ping, or None.
    """
    cfg = detect_cfg or DEFAULT_DETECT
    bearing = float(grad_to_boat_rad(angle_grad))
    analysis = detect(intensities, range_m, cfg)
    verdict = persistence.update(int(angle_grad), analysis, bearing, stamp, pose)
    det = analysis.detection
    point = None
    clear = float(range_m)
    if det is not None:
        clear = det.range_m
        if verdict.confirmed:
            fx, fy = persistence.mount
            point = (fx + det.range_m * math.cos(bearing), fy + det.range_m * math.sin(bearing))
    return PingResult(int(angle_grad), bearing, float(range_m), analysis, verdict, point, clear)


def obstacles_message(result: PingResult, stamp: float) -> SonarObstacles:
    """``sonar/obstacles`` for one ping: the confirmed point (0 or 1 rows), the ping's
    bearing as the one clear angle, ``clear_range_m`` (see the module docstring)."""
    pts = np.zeros((0, 2), np.float32) if result.point is None else np.array([result.point])
    return SonarObstacles(
        points=pts.astype(np.float32),
        clear_angles=np.array([result.bearing], np.float32),
        clear_range_m=result.clear_range_m,
        stamp=stamp,
    )


class DeadReckoning:
    """A smooth local pose from odometry: ``x, y`` integrate the forward speed ``v`` along
    the heading ``yaw`` between odometry messages (stamps in s); ``yaw`` is the latest.

    :meth:`pose_at` extrapolates to a time (constant speed and turn rate) and returns None
    when the latest odometry is older than ``max_age_s``.
    """

    def __init__(self, max_age_s: float = 0.5) -> None:
        self.max_age_s = max_age_s
        self.x = self.y = 0.0
        self._last: tuple[float, float, float, float] | None = None  # stamp, yaw, v, omega

    def update(self, stamp: float, yaw: float, v: float, omega: float = 0.0) -> None:
        last = self._last
        if last is not None:
            dt = stamp - last[0]
            if dt < 0:
                return  # out of order: keep the newer one
            if dt <= 1.0:  # a longer gap (link loss) is not integrated
                self.x += last[2] * math.cos(last[1]) * dt
                self.y += last[2] * math.sin(last[1]) * dt
        self._last = (stamp, yaw, v, omega)

    def pose_at(self, t: float) -> Pose | None:
        last = self._last
        if last is None or abs(t - last[0]) > self.max_age_s:
            return None
        dt = t - last[0]
        return (
            self.x + last[2] * math.cos(last[1]) * dt,
            self.y + last[2] * math.sin(last[1]) * dt,
            last[1] + last[3] * dt,
        )
