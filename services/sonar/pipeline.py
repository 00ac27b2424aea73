"""One ping in, its obstacle verdict out: detection + persistence (pure; no Zenoh, no device).

Source: Huang, Dugmag, Barfoot, Shkurti, "Stochastic Planning for ASV Navigation Using
Satellite Images" (ICRA 2023), Sec. "Obstacle Detection with Sonar" (detection,
persistence, boat-frame points).

:func:`process_ping` is the whole per-ping algorithm of the paper's "Obstacle Detection with
Sonar" (``bench/`` times it): :func:`services.sonar.detect.detect` on the intensities, then
:class:`services.sonar.persistence.PersistenceFilter` on the detection, then the boat-frame
geometry. :func:`obstacles_message` turns the result into the ``sonar/obstacles`` message,
:func:`scan_message` the raw ping into ``sonar/scan``. :class:`Scanner` is the sweep-level
state around them (the back-and-forth sweep, the filter, restarting both after a device
loss): the service's whole scan → obstacles path, with the device and the bus left outside.

Geometry: ranges are from the transducer, which sits at boat FLU ``mount = (forward, left)``
metres (the vehicle description's Ping360 mount, ``common.vehicle``; (0.6, 0) on the
Heron: the bow); a detection at range ``r`` on boat-frame bearing ``theta`` is the point
``mount + r (cos theta, sin theta)``.

What a ping says along its bearing (``sonar/obstacles``), rays starting at the transducer:

- ``[0, min_range_m)`` (2.5 m) — the blind zone: **unknown**. It is never reported free:
  ``clear_range_m`` is measured from the transducer and the free segment of a clear angle
  is ``[min_range_m, clear_range_m]``; a consumer must not clear the blind zone.
- a confirmed obstacle at ``r``: one point, and the angle is clear up to ``r``; when the
  ping ends a run of detections in this sweep that confirms it
  (:mod:`~.persistence`, "An arc within one sweep"), also the run's earlier detections,
  given out unconfirmed, as points in the boat frame now (``PingResult.arc_points``);
- an unconfirmed detection at ``r`` (first sighting, or inconsistent with the previous
  scan): no point, clear only up to ``r`` (what is behind it is not known);
- no detection: clear to the ping's full range.

The motion compensation's pose (the boat's local pose at the ping, or None) is given by the
caller: :class:`services.sonar.motion.DeadReckoning` integrates ``nav/odom`` into it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.geo import enu_to_body
from common.messages import SonarObstacles, SonarScan
from services.sonar.angles import Sweep, grad_to_boat_rad
from services.sonar.detect import DetectConfig, Detection, PingAnalysis, detect
from services.sonar.persistence import (
    ArcPing,
    PersistenceConfig,
    PersistenceFilter,
    Pose,
    Verdict,
)

DEFAULT_DETECT = DetectConfig()


@dataclass(frozen=True)
class PingResult:
    """The outcome of one ping.

    ``angle_grad``: head angle (gradians CW from the bow); ``bearing``: boat-frame rad (CCW,
    0 = bow); ``range_m``: the ping's range; ``analysis``: the detection stage's output;
    ``verdict``: the persistence filter's; ``point``: boat FLU (x, y) m of the confirmed
    obstacle or None; ``clear_range_m``: the bearing is clear (beyond the blind zone) up to
    this range from the transducer; ``arc_points``: see the attribute.
    """

    angle_grad: int
    bearing: float
    range_m: float
    analysis: PingAnalysis
    verdict: Verdict
    point: tuple[float, float] | None
    clear_range_m: float
    arc_points: tuple[tuple[float, float], ...] = ()
    """Earlier pings' detections this one confirmed (boat FLU m now; module docstring)."""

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
    fx, fy = persistence.mount
    if det is not None:
        clear = det.range_m
        if verdict.confirmed:
            point = _flu((fx, fy), det.range_m, bearing)
    arc = tuple(_boat_point(p, (fx, fy), pose) for p in verdict.arc_points)
    return PingResult(
        int(angle_grad), bearing, float(range_m), analysis, verdict, point, clear, arc
    )


def _flu(mount: tuple[float, float], r: float, bearing: float) -> tuple[float, float]:
    """Boat FLU (x, y) m of a detection ``r`` m from the transducer at ``mount`` along the
    boat-frame ``bearing`` (rad)."""
    return (mount[0] + r * math.cos(bearing), mount[1] + r * math.sin(bearing))


def _boat_point(p: ArcPing, mount: tuple[float, float], pose: Pose | None) -> tuple[float, float]:
    """An earlier ping's detection in the boat frame now: from its local point with a pose,
    else where it was in the boat frame at its ping (the boat taken as still between)."""
    if pose is not None and p.point is not None:
        bx, by = enu_to_body(p.point, *pose)[0]
        return float(bx), float(by)
    return _flu(mount, p.range_m, p.bearing)


def obstacles_message(result: PingResult, stamp: float) -> SonarObstacles:
    """``sonar/obstacles`` for one ping: the earlier detections it confirmed and its own
    confirmed point (0 or more rows), the ping's bearing as the one clear angle,
    ``clear_range_m`` (see the module docstring)."""
    rows = list(result.arc_points) + ([] if result.point is None else [result.point])
    return SonarObstacles(
        points=np.array(rows, np.float32).reshape(-1, 2),
        clear_angles=np.array([result.bearing], np.float32),
        clear_range_m=result.clear_range_m,
        stamp=stamp,
    )


def scan_message(result: PingResult, intensities: np.ndarray, stamp: float) -> SonarScan:
    """``sonar/scan`` for one ping: its boat-frame bearing, range and raw intensities."""
    return SonarScan(
        angle=result.bearing, range_m=result.range_m, intensities=intensities, stamp=stamp
    )


@dataclass(frozen=True)
class ScanOutput:
    """One processed ping: the ``result`` and its two messages (same ``stamp``)."""

    result: PingResult
    scan: SonarScan
    obstacles: SonarObstacles


class Scanner:
    """The Ping360 scan → obstacles path between the device and the bus (pure).

    ``angles``: the sweep's head angles (gradians, :func:`services.sonar.angles.
    sector_angles`); ``range_m``: what a ping's samples cover (m); ``mount``: the
    transducer's boat FLU (forward, left) position (m); ``persistence`` / ``detect``: the
    filter's and the detector's settings. :meth:`next_angle` gives the head angle to ping
    next, :meth:`process` turns its reply into the messages, :meth:`restart` starts sweep
    and filter afresh (after the device was lost: what it saw before is stale).
    """

    def __init__(
        self,
        angles: list[int],
        range_m: float,
        mount: tuple[float, float],
        persistence: PersistenceConfig | None = None,
        detect: DetectConfig | None = None,
    ) -> None:
        self.sweep = Sweep(angles)
        self.range_m = float(range_m)
        self.filter = PersistenceFilter(persistence, mount)
        self.detect_cfg = detect or DEFAULT_DETECT

    @property
    def mount(self) -> tuple[float, float]:
        return self.filter.mount

    def restart(self) -> None:
        """Forget every bearing and go back to the sweep's first angle."""
        self.filter.reset()
        self.sweep.restart()

    def next_angle(self) -> int:
        """The head angle (gradians, clockwise from the bow) to ping next."""
        return self.sweep.next()

    def process(
        self, intensities: np.ndarray, angle_grad: int, stamp: float, pose: Pose | None = None
    ) -> ScanOutput:
        """One ping's reply (``intensities`` uint8 (n,)) at head ``angle_grad`` commanded
        at ``stamp`` (s), the boat's local pose then (``pose`` or None): the verdict and
        the ``sonar/scan`` and ``sonar/obstacles`` messages."""
        result = process_ping(
            intensities,
            angle_grad,
            self.range_m,
            self.filter,
            self.detect_cfg,
            stamp=stamp,
            pose=pose,
        )
        return ScanOutput(
            result, scan_message(result, intensities, stamp), obstacles_message(result, stamp)
        )
