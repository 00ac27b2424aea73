"""Persistence filter over successive scans of a bearing (pure numpy; the paper's "Obstacle
Detection with Sonar").

Source: Huang, Dugmag, Barfoot, Shkurti, "Stochastic Planning for ASV Navigation Using
Satellite Images" (ICRA 2023), Sec. "Obstacle Detection with Sonar" (an obstacle must
persist over successive scans).

A single ping's detection may be a noise spike, a fish or a bubble cloud; a real obstacle
is there again the next time the head passes the same bearing. A detection is
**confirmed** when the same head angle gave a detection in ``n_scans`` (2) successive
scans, each consistent with the one before:

- **range**: ``|r_now - r_expected| <= range_tolerance_m`` (0.5 m), where ``r_expected``
  is the previous detection's range, or, when the boat's pose is known at both pings
  (:meth:`PersistenceFilter.update`'s ``pose``, any fixed local frame, e.g. dead-reckoned
  odometry), the range from the transducer now to where the previous detection was
  (so a boat moving at 1 m/s still confirms what it approaches; without a pose this is
  the paper's plain rule, valid while the boat is slow or still);
- **echo shape**: the cosine similarity of the two intensity vectors is above
  ``min_cosine`` (0.9). The vectors are the smoothed intensities within
  ``+-window_m`` (1 m) of each detection (each centred on its own detection, so a
  range change does not misalign them; blind-zone samples count as 0).

A bearing that had no detection, or whose previous detection is older than
``max_gap_s`` (10 s, e.g. across a device outage), starts again at a streak of 1. Bearings
are keyed by the integer head angle in gradians.

**Neighbouring bearings** (when the pose is known): a rock a few head steps wide seen from
a boat that moves and turns between sweeps is met at other head angles on the next scan,
so the same-angle rule alone confirmed few of them (in the campaign's recording of
rock-garden-01016 one in four detections of the rocks the boat hit, most of the others
with no earlier detection at their angle but one at a neighbouring one). A detection
therefore also continues the streak of an earlier detection at another head angle whose
point (in the local frame) is, seen from the transducer now, within ``neighbour_deg``
(5.4 deg: three 1.8 deg steps) of this ping's bearing, consistent in range and echo shape
as above, and at least ``min_revisit_s`` (0.5 s) older, so that neighbouring pings of one
sweep (38 ms apart) never confirm each other. The longest such streak counts.

**An arc within one sweep** (this project's addition, ``arc_pings``): a detection is also
confirmed when it ends a run of ``arc_pings`` (4 when on) successive pings of one sweep —
head angles at most ``arc_max_step_grad`` (4 gradians: two 1.8 deg steps) apart, each within
``arc_max_dt_s`` (0.25 s) of the one before — that all had a detection, each within
``range_tolerance_m`` of the one before (seen from the transducer then: a surface, not
scattered spikes); the run's earlier pings, given out unconfirmed, are confirmed with it
(:attr:`Verdict.arc_points`, the points to add to this ping's message). Why: a rock met near
the blind zone is often in the sector for one sweep only (the boat turning to avoid it), so
no later scan confirms it, and the boat hit it unmapped (the campaign's recording of
rock-garden-01008: a submerged rock detected at 2.6-3.6 m in 7-10 successive pings on each of
two sweeps 13 s apart, never confirmed, passed 0.93 m from the boat's centre). Every ping's
detection needs its echo's acoustic shadow (:mod:`~.detect`), and a run of four spans 5.4
deg, more than a fish or a bubble seen through the 2 deg beam.

**Off by default** (``arc_pings = 0``, the paper's rule alone). Replaying the sonar pings of
two recorded garden runs through the filter (``asv campaign mapcheck DIR --rescan --sonar
T``, :mod:`sim.campaign.mapcheck`), the part of the submerged rocks' outline within 4 m of
the boat that the map (with the planner's memory) held went from 0.85 to 0.96 and from
0.58 to 0.67 with ``arc_pings = 4`` — but the openings between the rocks got narrower on
the map too (passable for the boat's clearance in 0.11 of the grids instead of 0.19, and
0.32 instead of 0.34), and in closed loop (549d15f, ``asv campaign run --scenario-set
rock-garden --seed 1``) the first four garden missions, which had all passed without it,
failed: three trapped in front of a 4-5 m opening, one hull on a rock
bounding one. The sonar is not what limits the garden there; set 4 to use it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from common.config import require_positive
from common.geo import body_to_enu
from services.sonar.angles import GRAD_PER_TURN
from services.sonar.detect import PingAnalysis

Pose = tuple[float, float, float]  # x, y (m), yaw (rad, CCW) in any fixed local frame


@dataclass
class PersistenceConfig:
    """Persistence filter settings (TOML section ``[persistence]``)."""

    n_scans: int = 2
    """Successive consistent scans of a bearing needed to confirm (1 = no filter)."""
    min_cosine: float = 0.9
    """Cosine similarity of the intensity vectors must exceed this."""
    range_tolerance_m: float = 0.5
    """|range now - range expected| must not exceed this (m)."""
    window_m: float = 1.0
    """Half-length (m) of the intensity vector around each detection."""
    max_gap_s: float = 10.0
    """A previous detection older than this (s) does not count."""
    neighbour_deg: float = 5.4
    """With poses: an earlier detection at another head angle within this angle (deg) of
    the ping's bearing, seen from the transducer now, can continue the streak (0 = the
    same head angle only)."""
    min_revisit_s: float = 0.5
    """An earlier detection at another head angle must be at least this old (s)."""
    arc_pings: int = 0
    """Successive pings of one sweep with consistent detections that confirm each other
    (module docstring, "An arc within one sweep"; 4 when used); 0 = off (the default)."""
    arc_max_step_grad: int = 4
    """Largest head-angle step (gradians) between two pings of one arc."""
    arc_max_dt_s: float = 0.25
    """Largest time (s) between two pings of one arc."""

    def __post_init__(self) -> None:
        if self.n_scans < 1:
            raise ValueError(f"persistence.n_scans must be >= 1, got {self.n_scans}")
        if not -1.0 <= self.min_cosine < 1.0:
            raise ValueError(f"persistence.min_cosine must be in [-1, 1), got {self.min_cosine}")
        require_positive(self, ("range_tolerance_m", "window_m", "max_gap_s"), "persistence.")
        if self.neighbour_deg < 0 or self.min_revisit_s < 0:
            raise ValueError("persistence.neighbour_deg and min_revisit_s must be >= 0")
        if self.arc_pings < 0 or self.arc_pings == 1 or self.arc_max_step_grad < 1:
            raise ValueError(
                "persistence.arc_pings must be 0 (off) or >= 2 and arc_max_step_grad >= 1, "
                f"got {self.arc_pings} and {self.arc_max_step_grad}"
            )
        require_positive(self, ("arc_max_dt_s",), "persistence.")


@dataclass(frozen=True)
class Verdict:
    """The filter's answer for one ping: ``confirmed``; ``streak`` (successive consistent
    scans including this one, 0 without a detection); ``cosine`` and ``range_error_m``
    against the previous detection of the bearing (None when there was none);
    ``arc_points``: the run's earlier pings, given out unconfirmed, that this one confirms
    (module docstring): where their detections were."""

    confirmed: bool
    streak: int
    cosine: float | None = None
    range_error_m: float | None = None
    arc_points: tuple[ArcPing, ...] = ()


@dataclass(frozen=True)
class ArcPing:
    """One ping of a run of detections within a sweep: its head angle (gradians), time (s),
    detection range (m from the transducer), boat-frame bearing (rad), the detection in the
    local frame (None without a pose), and whether it was given out confirmed."""

    key: int
    stamp: float
    range_m: float
    bearing: float
    point: tuple[float, float] | None
    confirmed: bool


@dataclass
class _Track:
    streak: int
    range_m: float
    stamp: float
    offsets: np.ndarray  # m, relative to the detection
    profile: np.ndarray  # smoothed intensities at the offsets (blind zone = 0)
    point: tuple[float, float] | None  # the detection in the local frame (pose known)


def cosine(a: np.ndarray, b: np.ndarray) -> float:
    """Cosine similarity of two vectors (0 when either is all zeros)."""
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    if na == 0.0 or nb == 0.0:
        return 0.0
    return float(np.dot(a, b)) / (na * nb)


class PersistenceFilter:
    """Per-bearing streaks of consistent detections (see the module docstring).

    ``mount``: the transducer's (forward, left) position in the boat frame (m), used with
    poses to predict ranges.
    """

    def __init__(
        self, cfg: PersistenceConfig | None = None, mount: tuple[float, float] = (0.0, 0.0)
    ) -> None:
        self.cfg = cfg or PersistenceConfig()
        self.mount = (float(mount[0]), float(mount[1]))
        self._tracks: dict[int, _Track] = {}
        self._arc: list[ArcPing] = []

    def reset(self) -> None:
        """Forget every bearing (e.g. after the device was lost)."""
        self._tracks.clear()
        self._arc.clear()

    def __len__(self) -> int:
        return len(self._tracks)

    def _local(self, pose: Pose, bearing: float, r: float) -> tuple[float, float]:
        bx = self.mount[0] + r * math.cos(bearing)
        by = self.mount[1] + r * math.sin(bearing)
        px, py = body_to_enu((bx, by), *pose)[0]
        return float(px), float(py)

    def _range_from(self, pose: Pose, point: tuple[float, float]) -> float:
        tx, ty = body_to_enu(self.mount, *pose)[0]
        return math.hypot(point[0] - tx, point[1] - ty)

    def _expected_range(
        self, pose: Pose | None, point: tuple[float, float] | None, range_m: float
    ) -> float:
        """Where an earlier detection (its local ``point``, its ``range_m``) should be now:
        its range from the transducer at ``pose`` when both are known, else its own range
        (the paper's plain rule)."""
        if point is not None and pose is not None:
            return self._range_from(pose, point)
        return range_m

    def update(
        self,
        key: int,
        analysis: PingAnalysis,
        bearing: float,
        stamp: float,
        pose: Pose | None = None,
    ) -> Verdict:
        """Fold in one ping of head angle ``key`` (gradians) at time ``stamp`` (s).

        ``analysis``: the ping's :func:`services.sonar.detect.detect` result; ``bearing``:
        its boat-frame angle (rad); ``pose``: the boat's pose at the ping, or None.
        """
        det = analysis.detection
        if det is None:
            self._tracks.pop(key, None)
            self._arc.clear()
            return Verdict(False, 0)
        cfg = self.cfg
        dr = analysis.spacing_m
        k = max(1, int(round(cfg.window_m / dr)))
        idx = det.index + np.arange(-k, k + 1)
        inside = (idx >= 0) & (idx < analysis.n)
        prof = np.zeros(idx.shape[0])
        prof[inside] = analysis.smoothed[idx[inside]]
        prof = np.nan_to_num(prof, nan=0.0)
        offsets = (idx - det.index) * dr
        point = self._local(pose, bearing, det.range_m) if pose is not None else None

        streak, cos, err = 1, None, None
        prev = self._tracks.get(key)
        if prev is not None and 0.0 <= stamp - prev.stamp <= cfg.max_gap_s:
            streak, cos, err = self._continue(prev, det.range_m, offsets, prof, pose)
        if pose is not None and cfg.neighbour_deg > 0:
            tx, ty = body_to_enu(self.mount, *pose)[0]
            gate, ahead = math.radians(cfg.neighbour_deg), pose[2] + bearing
            for other_key, t in self._tracks.items():
                if other_key == key or t.point is None or t.streak < streak:
                    continue
                if not cfg.min_revisit_s <= stamp - t.stamp <= cfg.max_gap_s:
                    continue
                dx, dy = t.point[0] - tx, t.point[1] - ty
                off = (math.atan2(dy, dx) - ahead + math.pi) % (2.0 * math.pi) - math.pi
                if abs(off) > gate or abs(math.hypot(dx, dy) - det.range_m) > cfg.range_tolerance_m:
                    continue  # cheap gates first: outside the angle, inconsistent range
                s2, c2, e2 = self._continue(t, det.range_m, offsets, prof, pose)
                if s2 > streak:
                    streak, cos, err = s2, c2, e2
        self._tracks[key] = _Track(streak, det.range_m, stamp, offsets, prof, point)
        confirmed = streak >= cfg.n_scans
        by_arc, earlier = self._extend_arc(key, stamp, det.range_m, bearing, point, pose, confirmed)
        return Verdict(confirmed or by_arc, streak, cos, err, earlier)

    def _extend_arc(
        self,
        key: int,
        stamp: float,
        range_m: float,
        bearing: float,
        point: tuple[float, float] | None,
        pose: Pose | None,
        confirmed: bool,
    ) -> tuple[bool, tuple[ArcPing, ...]]:
        """Add this ping's detection to the sweep's run (or start a new one): whether the
        run confirms this ping, and its earlier pings given out unconfirmed, which it
        confirms now."""
        cfg = self.cfg
        if cfg.arc_pings == 0:
            return False, ()
        run = self._arc
        if run:
            last = run[-1]
            expected = self._expected_range(pose, last.point, last.range_m)
            step = (key - last.key) % GRAD_PER_TURN  # the sector may straddle the bow (0)
            joined = (
                0 < min(step, GRAD_PER_TURN - step) <= cfg.arc_max_step_grad
                and 0.0 <= stamp - last.stamp <= cfg.arc_max_dt_s
                and abs(range_m - expected) <= cfg.range_tolerance_m
            )
            if not joined:
                run.clear()
        arc_ok = len(run) + 1 >= cfg.arc_pings
        run.append(ArcPing(key, stamp, range_m, bearing, point, confirmed or arc_ok))
        if not arc_ok:
            return False, ()
        earlier = tuple(p for p in run[:-1] if not p.confirmed)
        if earlier:
            run[:-1] = [dataclasses.replace(p, confirmed=True) for p in run[:-1]]
        del run[: -cfg.arc_pings]  # only the last ping is ever looked at again
        return True, earlier

    def _continue(
        self,
        prev: _Track,
        range_m: float,
        offsets: np.ndarray,
        prof: np.ndarray,
        pose: Pose | None,
    ) -> tuple[int, float, float]:
        """(streak, cosine, range error) of a detection at ``range_m`` (m) with intensity
        vector ``prof`` at ``offsets`` following ``prev``: ``prev.streak + 1`` when
        consistent in range and echo shape, else 1."""
        err = range_m - self._expected_range(pose, prev.point, prev.range_m)
        if np.array_equal(prev.offsets, offsets):
            other = prev.profile
        else:
            other = np.interp(offsets, prev.offsets, prev.profile, left=0.0, right=0.0)
        cos = cosine(prof, other)
        ok = abs(err) <= self.cfg.range_tolerance_m and cos > self.cfg.min_cosine
        return (prev.streak + 1 if ok else 1), cos, err
