"""The mapper's functional core: waterlines and sonar pings → a rolling occupancy grid.

Source: Huang, Dugmag, Barfoot, Shkurti, "Stochastic Planning for ASV Navigation Using
Satellite Images" (ICRA 2023), Sec. "Sensor Fusion with Local Occupancy Grid"; log-odds
occupancy after Thrun, Burgard and Fox, "Probabilistic Robotics" (2005), Ch. 9.

The paper's Sec. "Sensor Fusion with Local Occupancy Grid". Pure numpy (no Zenoh): the
node feeds it poses and decoded messages. :class:`Mapper` holds a
:class:`~.grid.RollingGrid` (40 m × 40 m at 0.5 m, centred on the boat) with two log-odds
layers, ``camera`` and ``sonar``, and does, per input:

* **waterline** (:meth:`Mapper.integrate_waterline`; W columns, states HIT 0 / FREE 1 /
  INVALID 2, points W×3 boat FLU m): rays from the camera's position (``camera_x_m``,
  ``camera_y_m`` FLU of the :class:`SensorGeometry`). A HIT column's bearing and range come
  from its point; its ray is
  free up to the point, and the point's cell plus its ``hit_halo_cells`` neighbours are
  occupied ("at and next to the hit"). A HIT point farther than ``camera.max_range_m``
  from the camera changes nothing (an unreliable far point is no evidence either way;
  perception already turns its far points into FREE columns). A FREE column ("water to
  the horizon") has no point: its bearing comes from the column index and the camera's
  field of view — pinhole with ``fx = (width/2) / tan(hfov/2)``, ``cx = (width − 1)/2``
  (``common.vehicle.Camera``), bearing (FLU, CCW positive) ``−atan((u − cx)/fx)`` with
  ``u = (c + 0.5) · width / W − 0.5`` (= c when the message has ``width`` columns; a
  decimated waterline maps proportionally) — and its ray is free to ``max_range_m``.
  INVALID columns, and HIT columns without a finite point (counted ``bad``), do nothing.
* **sonar ping** (:meth:`Mapper.integrate_sonar`; ``sonar/obstacles``: points n×2 boat FLU
  m, clear_angles rad boat frame CCW with 0 = bow, clear_range_m from the transducer):
  rays from the sonar head (``sonar_x_m``, ``sonar_y_m``). Each clear angle is free on
  ``[blind_range_m,
  min(clear_range_m, max_range_m))`` — the blind zone next to the transducer stays
  unknown (``services/sonar``'s contract) — as ``beam_rays`` rays spread over the beam's
  ``beam_width_deg``; obstacle points (within ``max_range_m`` of the head) are occupied
  with the halo. The sonar service reports a confirmed obstacle's bearing as clear up to
  it, so the ray to a point is cleared through its clear angle.
* each input is one scan: a cell changes at most once per scan, by its layer's ``hit``
  (occupied, wins) or ``miss`` (free), clamped to ``[clamp_min, clamp_max]``.

:meth:`Mapper.decay_to` moves every cell toward unknown exponentially in clock time,
``L ← L · exp(−decay_per_s · Δt)`` with each layer's rate, so the map forgets at the same
rate in clock seconds whatever the time scale; :meth:`Mapper.output` fuses the layers
(:func:`~.fusion.fuse`: sum, uint8, median, depth-dependent dilation).

Geometry: where the rays start and the camera's field of view are a
:class:`SensorGeometry`, built from the vehicle description
(:meth:`SensorGeometry.from_vehicle`: its ``[camera]`` and ``[ping360]``; DESIGN "Files");
the config (:class:`MapParams`) holds no mount positions.

Per-layer inverse models: the camera sees the surface and the sonar what is under it, so
open water seen by the camera must not cancel a rock the sonar confirmed. With the
defaults a confirmed sonar point (+2.0 on its first ping; ``services/sonar`` already
requires two consistent scans) over water the camera holds free (clamped at −1.0) sums to
+1.0 (p 0.73, occupied); two camera frames (+1.7) over water the sonar holds free (−1.0)
give +0.7 (occupied). The sonar layer decays more slowly (0.05 /s vs 0.1 /s) because the
head revisits a bearing only every few seconds (a 120° sector at 1.8° per ping).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from common.geo import body_to_enu
from common.vehicle import Vehicle
from services.mapper.fusion import DilationConfig, dilation_radius_m, encode, fuse, logit
from services.mapper.grid import RollingGrid
from services.mapper.poses import Pose
from services.mapper.raytrace import apply_scan, hit_cells, ray_cells

HIT, FREE, INVALID = 0, 1, 2  # = common.messages.Waterline.HIT / FREE / INVALID
CAMERA, SONAR = 0, 1  # layer indices
LAYERS = ("camera", "sonar")


@dataclass
class LogOdds:
    """One layer's inverse sensor model and decay (log-odds units, ln(p / (1 − p)))."""

    hit: float = 0.85
    """Added to an occupied cell per scan (0.85: p 0.70)."""
    miss: float = -0.4
    """Added to a free cell per scan (p 0.40)."""
    clamp_min: float = -1.0
    """Lower clamp (p 0.27): a free cell turns occupied within one or two scans."""
    clamp_max: float = 3.5
    """Upper clamp (p 0.97)."""
    decay_per_s: float = 0.1
    """Exponential decay rate toward 0 (unknown), 1/s of clock time: a cell at
    ``clamp_max`` (3.5) alone drops below the occupied threshold (logit 0.65 = 0.62)
    after ln(3.5 / 0.62) / 0.1 ≈ 17 s without new evidence."""

    def __post_init__(self) -> None:
        if not (self.hit > 0 > self.miss and self.clamp_min < 0 < self.clamp_max):
            raise ValueError("log_odds: need hit > 0 > miss and clamp_min < 0 < clamp_max")
        if self.decay_per_s < 0:
            raise ValueError(f"log_odds.decay_per_s must be >= 0, got {self.decay_per_s}")


@dataclass(frozen=True)
class SensorGeometry:
    """Where the mapper's rays start (boat FLU m) and the camera's field of view: the
    vehicle description's, never defaults in code (:meth:`from_vehicle`)."""

    camera_x_m: float
    """Forward offset (FLU x, m) of the left camera's optical centre from the boat origin."""
    camera_y_m: float
    """Leftward offset (FLU y, m) of the camera."""
    hfov_deg: float
    """Horizontal field of view (deg) of the full image width."""
    width_px: int
    """Image width (pixels) the HFOV refers to."""
    sonar_x_m: float
    """Forward offset (FLU x, m) of the Ping360 head."""
    sonar_y_m: float
    """Leftward offset (FLU y, m) of the Ping360 head."""

    def __post_init__(self) -> None:
        if not 0.0 < self.hfov_deg < 180.0:
            raise ValueError(f"camera hfov_deg must be in (0, 180), got {self.hfov_deg}")
        if self.width_px < 1:
            raise ValueError(f"camera width must be >= 1 pixel, got {self.width_px}")

    @classmethod
    def from_vehicle(cls, v: Vehicle) -> SensorGeometry:
        """The geometry of a vehicle description: its ``[camera]`` and ``[ping360]``."""
        c, s = v.camera, v.ping360
        return cls(c.forward_m, c.left_m, c.hfov_deg, c.width, s.forward_m, s.left_m)

    def column_bearings(self, w: int) -> np.ndarray:
        """FLU bearing (rad, CCW from the bow, left positive) of each of ``w`` columns."""
        fx = (self.width_px / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)
        cx = (self.width_px - 1) / 2.0
        u = (np.arange(w) + 0.5) * (self.width_px / w) - 0.5
        return -np.arctan((u - cx) / fx)


@dataclass
class CameraModel:
    """The camera layer's settings (TOML ``[map.camera]``); the camera's position and field
    of view are the vehicle description's (:class:`SensorGeometry`)."""

    max_range_m: float = 35.0
    """Rays end here (m from the camera): FREE columns clear to it, farther HITs are
    ignored (perception's projection range)."""
    log_odds: LogOdds = field(default_factory=LogOdds)
    """Camera layer inverse model (TOML ``[map.camera.log_odds]``)."""

    def __post_init__(self) -> None:
        if self.max_range_m <= 0:
            raise ValueError("camera.max_range_m must be > 0")


@dataclass
class SonarLogOdds(LogOdds):
    """The sonar layer's inverse model: a point is already confirmed by the sonar's
    persistence filter (hit 2.0, p 0.88), and a bearing is revisited only every few seconds
    (decay 0.05 /s). Its own class so that a partial TOML section keeps these defaults."""

    hit: float = 2.0
    decay_per_s: float = 0.05


@dataclass
class SonarModel:
    """The Ping360 as the mapper sees it (TOML ``[map.sonar]``); the head's position is the
    vehicle description's (:class:`SensorGeometry`)."""

    blind_range_m: float = 2.5
    """Clear rays start this far from the head (m; ``services/sonar`` detect.min_range_m):
    the blind zone is unknown, never free."""
    max_range_m: float = 30.0
    """Clear rays end at most here; obstacle points farther (m from the head) are ignored."""
    beam_width_deg: float = 2.0
    """Horizontal beam width (deg) a clear angle covers."""
    beam_rays: int = 3
    """Rays spread evenly across the beam width per clear angle (1 = the axis only)."""
    shadow_fill_m: float = 0.0
    """An obstacle point also occupies its beam this far (m) behind it, at half-cell steps:
    the Ping360 hears a rock's near face and then its acoustic shadow (``services/sonar``
    detect), so the rock's body lies behind the echo, unseen. 0 (the default): the echo's
    cell alone. Why it exists: in the campaign's rock gardens the hull clipped submerged
    rocks (up to 1.5 m in radius) bounding a narrow opening, mapped from their near-face
    echoes only and so smaller than they are on the opening's side (rock-garden-01000,
    -01002, -01004, -01010). Cells filled so and seen clear from elsewhere are cleared as
    any others. Off because with 1.0 m (9a2536c) the first four garden seeds all failed
    (two passed on the same code without it): the filled cells reached the boat ("boat in
    an obstacle") and closed ways along the line."""
    log_odds: SonarLogOdds = field(default_factory=SonarLogOdds)
    """Sonar layer inverse model (TOML ``[map.sonar.log_odds]``)."""

    def __post_init__(self) -> None:
        if self.max_range_m <= 0 or self.beam_rays < 1 or self.beam_width_deg < 0:
            raise ValueError("sonar: max_range_m > 0, beam_rays >= 1, beam_width_deg >= 0")
        if self.blind_range_m < 0:
            raise ValueError(f"sonar.blind_range_m must be >= 0, got {self.blind_range_m}")
        if self.shadow_fill_m < 0:
            raise ValueError(f"sonar.shadow_fill_m must be >= 0, got {self.shadow_fill_m}")


@dataclass
class MapParams:
    """The mapper's algorithm settings (TOML section ``[map]`` of the service config)."""

    resolution_m: float = 0.5
    """Cell size (m)."""
    size_m: float = 40.0
    """Side of the square grid (m), centred on the boat; a multiple of the resolution."""
    occupied_prob: float = 0.65
    """Cells at or above this probability are obstacles (dilated; the snapshot's black)."""
    hit_halo_cells: int = 1
    """A hit occupies its cell and the neighbours within this many cells (1: 3 × 3), so
    that a thin shore line or an isolated hit survives the median filter."""
    median_size: int = 3
    """Median filter window (cells, odd; 1 = off)."""
    ray_step_cells: float = 0.5
    """Ray sampling step in cells (0.5: every 0.25 m)."""
    camera: CameraModel = field(default_factory=CameraModel)
    sonar: SonarModel = field(default_factory=SonarModel)
    dilation: DilationConfig = field(default_factory=DilationConfig)

    def __post_init__(self) -> None:
        if not self.resolution_m > 0:
            raise ValueError(f"resolution_m must be > 0, got {self.resolution_m}")
        n = round(self.size_m / self.resolution_m)
        if n < 3 or abs(n * self.resolution_m - self.size_m) > 1e-6 * self.size_m:
            raise ValueError(
                f"size_m ({self.size_m}) must be a multiple (>= 3 cells) of resolution_m "
                f"({self.resolution_m})"
            )
        if not 0.5 < self.occupied_prob < 1.0 or self.hit_halo_cells < 0:
            raise ValueError("occupied_prob must be in (0.5, 1) and hit_halo_cells >= 0")
        if self.median_size < 1 or self.median_size % 2 == 0:
            raise ValueError(f"median_size must be odd and >= 1, got {self.median_size}")
        if not 0 < self.ray_step_cells <= 1:
            raise ValueError(f"ray_step_cells must be in (0, 1], got {self.ray_step_cells}")


class ScanStats(NamedTuple):
    """What one integrated input did: rays by kind and cells changed."""

    hits: int
    """Hit rays / obstacle points used."""
    frees: int
    """Free rays (FREE columns / clear angles, before beam spreading)."""
    ignored: int
    """INVALID columns."""
    bad: int
    """HIT columns without a finite point."""
    far: int
    """Hits beyond the max range (ignored)."""
    cells_free: int
    cells_occupied: int


def shadow_filled(
    points: np.ndarray, head: tuple[float, float], fill_m: float, step_m: float
) -> np.ndarray:
    """Obstacle ``points`` (n×2, boat FLU m) followed by, for each, the points of its beam
    behind it (away from the sonar ``head``) every ``step_m`` up to ``fill_m``
    (:attr:`SonarModel.shadow_fill_m`): (n·(1 + k))×2."""
    pts = np.asarray(points, np.float64).reshape(-1, 2)
    k = int(math.floor(fill_m / step_m + 1e-9)) if fill_m > 0 and step_m > 0 else 0
    if k == 0 or pts.shape[0] == 0:
        return pts
    d = pts - np.asarray(head, np.float64)
    r = np.hypot(d[:, 0], d[:, 1])
    u = np.divide(d, r[:, None], out=np.zeros_like(d), where=r[:, None] > 0)
    t = step_m * np.arange(1, k + 1, dtype=np.float64)
    behind = pts[:, None, :] + u[:, None, :] * t[None, :, None]
    return np.vstack((pts, behind[r > 0].reshape(-1, 2)))


def _to_enu(pose: Pose, flu: np.ndarray) -> np.ndarray:
    """Boat-frame points (n×2 FLU m) → ENU (n×2 m) at ``pose``."""
    return body_to_enu(np.reshape(flu, (-1, 2)), pose.x, pose.y, pose.yaw)


class Mapper:
    """The rolling two-layer occupancy grid and its updates (see the module docstring)."""

    def __init__(self, params: MapParams | None, geometry: SensorGeometry) -> None:
        """``params``: the settings (None = defaults); ``geometry``: the sensors' mounts and
        the camera's field of view, from the vehicle description."""
        self.params = p = params or MapParams()
        self.geometry = geometry
        self.grid = RollingGrid(p.resolution_m, p.size_m, n_layers=len(LAYERS))
        self.models = (p.camera.log_odds, p.sonar.log_odds)  # by layer index
        self.step_m = p.ray_step_cells * p.resolution_m
        self.occupied_u8 = int(encode(np.float32(logit(p.occupied_prob))))
        self._t: float | None = None
        self._bearings: dict[int, np.ndarray] = {}

    # -- pose / time ----------------------------------------------------------------
    def recenter(self, x: float, y: float) -> tuple[int, int]:
        """Roll the grid (whole cells) to centre it on ENU (x, y); the shift in cells."""
        return self.grid.recenter(x, y)

    def decay_to(self, t: float) -> None:
        """Decay each layer to clock time ``t`` (s) at its rate; the first call (and a ``t``
        not later than the last one) only sets the time."""
        if self._t is not None and t > self._t:
            dt = t - self._t
            self.grid.decay([math.exp(-m.decay_per_s * dt) for m in self.models])
        if self._t is None or t > self._t:
            self._t = t

    # -- inputs -------------------------------------------------------------------------
    def _scan(
        self,
        layer: int,
        origin: tuple[float, float],
        ends: np.ndarray,
        hits: np.ndarray,
        t_min: float = 0.0,
    ) -> tuple[int, int]:
        g, lo = self.grid, self.models[layer]
        ox, oy = g.origin
        free_idx = ray_cells(origin, ends, ox, oy, g.resolution, g.n, self.step_m, t_min=t_min)
        occ_idx = hit_cells(hits, ox, oy, g.resolution, g.n, self.params.hit_halo_cells)
        return apply_scan(
            g.layers[layer], free_idx, occ_idx, lo.hit, lo.miss, lo.clamp_min, lo.clamp_max
        )

    def bearings(self, w: int) -> np.ndarray:
        """FLU bearings (rad) of the ``w`` columns of a waterline (cached per width)."""
        b = self._bearings.get(w)
        if b is None:
            b = self._bearings[w] = self.geometry.column_bearings(w)
        return b

    def integrate_waterline(self, state: np.ndarray, points: np.ndarray, pose: Pose) -> ScanStats:
        """One waterline (``state`` (W,) uint8, ``points`` (W, 3) boat FLU m) seen from
        ``pose`` into the camera layer."""
        cam, g = self.params.camera, self.geometry
        state = np.asarray(state)
        pts = np.asarray(points, np.float64).reshape(-1, 3)[:, :2]
        if pts.shape[0] != state.shape[0]:
            raise ValueError(f"points has {pts.shape[0]} rows for {state.shape[0]} columns")
        hit = state == HIT
        finite = np.isfinite(pts).all(axis=1)
        bad = hit & ~finite
        hit &= finite
        dx = np.where(hit, pts[:, 0] - g.camera_x_m, 0.0)
        dy = np.where(hit, pts[:, 1] - g.camera_y_m, 0.0)
        far = hit & (np.hypot(dx, dy) > cam.max_range_m)
        hit &= ~far
        free = state == FREE
        b = self.bearings(state.shape[0])[free]
        ex = np.concatenate((pts[hit, 0], g.camera_x_m + cam.max_range_m * np.cos(b)))
        ey = np.concatenate((pts[hit, 1], g.camera_y_m + cam.max_range_m * np.sin(b)))
        ends = _to_enu(pose, np.column_stack((ex, ey)))
        ox, oy = _to_enu(pose, (g.camera_x_m, g.camera_y_m))[0]
        nh = int(np.count_nonzero(hit))
        cf, co = self._scan(CAMERA, (float(ox), float(oy)), ends, ends[:nh])
        return ScanStats(
            hits=nh,
            frees=int(free.sum()),
            ignored=int(np.count_nonzero(state == INVALID)),
            bad=int(bad.sum()),
            far=int(far.sum()),
            cells_free=cf,
            cells_occupied=co,
        )

    def integrate_sonar(
        self,
        points: np.ndarray,
        clear_angles: np.ndarray,
        clear_range_m: float,
        pose: Pose,
    ) -> ScanStats:
        """One ``sonar/obstacles`` message (points n×2 boat FLU m, clear_angles rad boat
        frame CCW, clear_range_m from the head) seen from ``pose`` into the sonar layer."""
        son, hx, hy = self.params.sonar, self.geometry.sonar_x_m, self.geometry.sonar_y_m
        pts = np.asarray(points, np.float64).reshape(-1, 2)
        finite = np.isfinite(pts).all(axis=1)
        rng = np.hypot(pts[:, 0] - hx, pts[:, 1] - hy)
        use = finite & (rng <= son.max_range_m)
        n_hits = int(np.count_nonzero(use))
        hits = _to_enu(
            pose, shadow_filled(pts[use], (hx, hy), son.shadow_fill_m, self.grid.resolution / 2)
        )
        ang = np.asarray(clear_angles, np.float64).ravel()
        ang = ang[np.isfinite(ang)]
        r = min(float(clear_range_m), son.max_range_m)
        n_clear = int(ang.size) if r > son.blind_range_m else 0
        if n_clear:
            half = math.radians(son.beam_width_deg) / 2.0
            spread = np.linspace(-half, half, son.beam_rays) if son.beam_rays > 1 else [0.0]
            a = (ang[:, None] + np.asarray(spread)[None, :]).ravel()
            flu = np.column_stack((hx + r * np.cos(a), hy + r * np.sin(a)))
            ends = _to_enu(pose, flu)
        else:
            ends = np.zeros((0, 2))
        sx, sy = _to_enu(pose, (hx, hy))[0]
        cf, co = self._scan(SONAR, (float(sx), float(sy)), ends, hits, son.blind_range_m)
        return ScanStats(
            hits=n_hits,
            frees=n_clear,
            ignored=0,
            bad=int(np.count_nonzero(~finite)),
            far=int(np.count_nonzero(finite & ~use)),
            cells_free=cf,
            cells_occupied=co,
        )

    # -- output -----------------------------------------------------------------------
    def dilation_radius_cells(self, depth_m: float | None) -> int:
        """The obstacle dilation radius (cells) for an echosounder depth (m) or None."""
        r = dilation_radius_m(depth_m, self.params.dilation)
        return int(round(r / self.params.resolution_m))

    def output(self, depth_m: float | None = None) -> np.ndarray:
        """The fused grid (n × n uint8; row = +y north, col = +x east; 0 free, 128 unknown,
        255 occupied) for an echosounder depth (m; None = unknown → base dilation)."""
        p = self.params
        return fuse(
            self.grid.layers, p.median_size, self.occupied_u8, self.dilation_radius_cells(depth_m)
        )
