"""The simulator's true lake: shore, depth, the state of every stochastic edge, obstacles,
wind and GPS conditions, on an ENU grid about the mission graph's origin.

Built from a water-probability raster, its mission graph and a :class:`~sim.scenario.Scenario`:

- **Shore**: the raster (10 m cells) is resampled bilinearly onto an ENU grid of
  ``res_m`` (1 m) cells; water is ``p > 0.5`` there (so shores are smooth at 1 m).
- **Edges**: each stochastic edge is blocked as forced by the scenario, else sampled
  with its ``p_block`` (seeded). A blocked *pinch* is physical: a shoal (land cells)
  across the middle of its path, as wide as the channel there plus a margin. A blocked
  *windy* edge is a wave zone around the middle of its path (a capsule of half-width
  ``wave_half_width_m``) whose force pushes the boat back towards the end it came from,
  stronger than full thrust: the boat cannot make progress through it.
- **Bathymetry**: depth = min(max_depth_m, slope x distance to shore) (metres).
- **Obstacles** (unmapped): rocks (cylinders; ``top_m`` above or below the surface),
  floating logs (segments), weed and lily patches (drag multipliers).
- **Wind**: mean velocity from the scenario plus a first-order Gauss-Markov gust on its
  speed (std ``gust_std_mps``, time constant ``gust_tau_s``). Force on the boat (world
  frame, N): ``F = 0.5 rho_air CdA |w - u| (w - u)``, rho_air = 1.225 kg/m3,
  CdA = ``WIND_CDA`` = 0.4 m2 (Heron's hull and payload above water), w the wind and u
  the boat's velocity.
- **GPS**: per-axis error sigma and HDOP, worse inside tree-cover zones.

All coordinates are ENU metres about the graph's origin; angles radians (ENU, CCW).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import ndimage

from common.config import ConfigError
from common.geo import Origin, enu_to_geodetic
from mission.graph import GraphError, MissionGraph
from mission.raster import ProbRaster, RasterError
from sim.scenario import Scenario

RHO_AIR = 1.225
WIND_CDA = 0.4
EXAMPLE_GRAPH = (
    Path(__file__).resolve().parents[1] / "mission" / "examples" / "lake" / "lake.graph.json"
)


@dataclass(frozen=True)
class Rock:
    """A vertical cylinder: centre (x, y) m, radius m, top m relative to the water surface."""

    x: float
    y: float
    radius: float
    top: float


@dataclass(frozen=True)
class Log:
    """A floating log: segment from (x0, y0) to (x1, y1) m, radius m (it floats: top ~ +radius)."""

    x0: float
    y0: float
    x1: float
    y1: float
    radius: float


@dataclass(frozen=True)
class Patch:
    """Weed or lily pads: a disc (x, y, radius m) that multiplies the boat's drag by ``drag``."""

    kind: str
    x: float
    y: float
    radius: float
    drag: float


@dataclass(frozen=True)
class WaveZone:
    """A blocked windy edge: capsule around segment a→b (m) of half-width ``half_width``.

    ``push`` (N) acts along the segment away from its middle: towards a on a's half, towards
    b on b's half.
    """

    edge_id: int
    ax: float
    ay: float
    bx: float
    by: float
    half_width: float
    push: float


@dataclass
class Grid:
    """An ENU raster: cell [0, 0]'s outer corner at (x0, y0); row = +y (north), col = +x."""

    x0: float
    y0: float
    res: float
    water: np.ndarray  # bool (H, W)
    depth: np.ndarray  # float32 (H, W) metres, 0 on land

    def index(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Row, col of points (clipped) and whether they were inside the grid."""
        c = np.floor((np.asarray(x, float) - self.x0) / self.res).astype(np.int64)
        r = np.floor((np.asarray(y, float) - self.y0) / self.res).astype(np.int64)
        h, w = self.water.shape
        inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
        return np.clip(r, 0, h - 1), np.clip(c, 0, w - 1), inside


@dataclass
class World:
    """The true world (see the module docstring). Methods are vectorised over points."""

    graph: MissionGraph
    origin: Origin
    grid: Grid
    blocked: dict[int, bool]
    rocks: list[Rock] = field(default_factory=list)
    logs: list[Log] = field(default_factory=list)
    patches: list[Patch] = field(default_factory=list)
    waves: list[WaveZone] = field(default_factory=list)
    scenario: Scenario = field(default_factory=Scenario)

    # ------------------------------------------------------------------ queries

    def is_water(self, x, y) -> np.ndarray:
        """True where (x, y) is open water (outside the grid counts as land)."""
        r, c, inside = self.grid.index(x, y)
        return self.grid.water[r, c] & inside

    def depth(self, x, y) -> np.ndarray:
        """Water depth (m) at (x, y); 0 on land."""
        r, c, inside = self.grid.index(x, y)
        return np.where(inside, self.grid.depth[r, c], 0.0)

    def solid(self, x, y, draft: float = 0.0) -> np.ndarray:
        """True where a hull of ``draft`` (m) at the surface would touch land, a rock whose top
        is above ``-draft``, or a log."""
        x = np.asarray(x, float)
        y = np.asarray(y, float)
        hit = ~self.is_water(x, y)
        for rk in self.rocks:
            if rk.top > -draft:
                hit |= np.hypot(x - rk.x, y - rk.y) <= rk.radius
        for lg in self.logs:
            hit |= _seg_dist(x, y, lg.x0, lg.y0, lg.x1, lg.y1) <= lg.radius
        return hit

    def drag_factor(self, x: float, y: float) -> float:
        """Multiplier (>= 1) of the boat's hydrodynamic drag at (x, y) (weed, lily pads)."""
        f = 1.0
        for p in self.patches:
            if math.hypot(x - p.x, y - p.y) <= p.radius:
                f = max(f, p.drag)
        return f

    def wave_force(self, x: float, y: float) -> tuple[float, float]:
        """World-frame force (N) of blocked windy edges' wave zones at (x, y)."""
        fx = fy = 0.0
        for z in self.waves:
            dx, dy = z.bx - z.ax, z.by - z.ay
            L = math.hypot(dx, dy)
            if L <= 0:
                continue
            ux, uy = dx / L, dy / L
            s = (x - z.ax) * ux + (y - z.ay) * uy
            d = abs(-(x - z.ax) * uy + (y - z.ay) * ux)
            if 0.0 <= s <= L and d <= z.half_width:
                sign = -1.0 if s < 0.5 * L else 1.0
                fx += sign * z.push * ux
                fy += sign * z.push * uy
        return fx, fy

    def ray(
        self, x: float, y: float, angle: float, max_range: float, step: float = 0.25, z: float = 0.0
    ) -> float:
        """Range (m) along a horizontal ray at height ``z`` (m, water = 0) to the first solid
        thing: land (at z >= 0 the shore; below the surface the bottom where depth < -z), a
        rock reaching ``z``, or a log (z <= its radius). ``inf`` when nothing within range."""
        n = int(max_range / step) + 1
        t = np.arange(1, n + 1) * step
        px, py = x + t * math.cos(angle), y + t * math.sin(angle)
        if z >= 0:
            hit = ~self.is_water(px, py)
        else:
            hit = self.depth(px, py) <= -z
        for rk in self.rocks:
            if rk.top >= z:
                hit |= np.hypot(px - rk.x, py - rk.y) <= rk.radius
        if z <= 0.3:
            for lg in self.logs:
                hit |= _seg_dist(px, py, lg.x0, lg.y0, lg.x1, lg.y1) <= lg.radius
        idx = np.flatnonzero(hit)
        return float(t[idx[0]]) if len(idx) else math.inf

    def gps_conditions(self, x: float, y: float) -> tuple[float, float]:
        """(sigma_m per axis, hdop) of GPS at (x, y): tree cover zones make it worse."""
        g = self.scenario.gps
        sigma, hdop = g.sigma_m, g.hdop
        for zn in self.scenario.gps_zone:
            if math.hypot(x - zn.x, y - zn.y) <= zn.radius_m:
                sigma, hdop = max(sigma, zn.sigma_m), max(hdop, zn.hdop)
        return sigma, hdop

    def latlon(self, x: float, y: float) -> tuple[float, float]:
        """ENU (m) → WGS84 (lat, lon) degrees."""
        lat, lon, _ = enu_to_geodetic(x, y, 0.0, self.origin)
        return float(lat), float(lon)

    def start_pose(self) -> tuple[float, float, float]:
        """(x, y, yaw) of the boat at the start: the scenario's, else the graph's start node."""
        b = self.scenario.boat
        if b.x is not None and b.y is not None:
            return b.x, b.y, math.radians(b.yaw_deg)
        sx, sy = (
            (0.0, 0.0) if self.graph.xy is None else map(float, self.graph.xy[self.graph.start])
        )
        return sx, sy, math.radians(b.yaw_deg)


class Wind:
    """Mean wind plus a Gauss-Markov gust on its speed; ``step(dt)`` advances it."""

    def __init__(
        self,
        speed: float,
        from_deg: float,
        gust_std: float,
        gust_tau: float,
        rng: np.random.Generator,
    ) -> None:
        # Meteorological "from" (clockwise from north) → ENU direction the air moves to.
        to = math.radians(90.0 - from_deg) + math.pi
        self.ux, self.uy = math.cos(to), math.sin(to)
        self.mean, self.std, self.tau = speed, gust_std, gust_tau
        self.gust = 0.0
        self.rng = rng

    def step(self, dt: float) -> None:
        a = math.exp(-dt / self.tau)
        self.gust = a * self.gust + self.std * math.sqrt(1 - a * a) * self.rng.standard_normal()

    def velocity(self) -> tuple[float, float]:
        s = max(0.0, self.mean + self.gust)
        return s * self.ux, s * self.uy

    def force(self, u: float, v: float) -> tuple[float, float]:
        """Drag force (N, world frame) on a boat moving at (u, v) m/s."""
        wx, wy = self.velocity()
        rx, ry = wx - u, wy - v
        m = math.hypot(rx, ry)
        k = 0.5 * RHO_AIR * WIND_CDA * m
        return k * rx, k * ry


# ---------------------------------------------------------------------------------- building


def _seg_dist(px, py, ax: float, ay: float, bx: float, by: float) -> np.ndarray:
    """Distance (m) from points to segment a-b."""
    px = np.asarray(px, float)
    py = np.asarray(py, float)
    dx, dy = bx - ax, by - ay
    L2 = dx * dx + dy * dy
    t = np.zeros_like(px) if L2 == 0 else np.clip(((px - ax) * dx + (py - ay) * dy) / L2, 0, 1)
    return np.hypot(px - (ax + t * dx), py - (ay + t * dy))


def _enu_grid(raster: ProbRaster, origin: Origin, res: float, margin: float = 50.0):
    """Resample the probability raster onto an ENU grid (bilinear); returns (x0, y0, prob)."""
    from common.geo import geodetic_to_enu

    h, w = raster.prob.shape
    corners = np.array([[0, 0], [0, w - 1], [h - 1, 0], [h - 1, w - 1]], float)
    lat, lon = raster.rc_to_latlon(corners)
    ex, ny, _ = geodetic_to_enu(lat, lon, np.zeros(4), origin)
    x0, x1 = float(ex.min()) - margin, float(ex.max()) + margin
    y0, y1 = float(ny.min()) - margin, float(ny.max()) + margin
    nx_, ny_ = int(math.ceil((x1 - x0) / res)), int(math.ceil((y1 - y0) / res))
    # ENU → raster (row, col) is affine to well under a centimetre over a lake: fit it on a
    # 5 x 5 lattice of exact conversions, then apply it to every cell centre.
    gx, gy = np.meshgrid(np.linspace(x0, x1, 5), np.linspace(y0, y1, 5))
    lat_s, lon_s, _ = enu_to_geodetic(gx.ravel(), gy.ravel(), np.zeros(25), origin)
    rc = raster.latlon_to_rc(lat_s, lon_s)
    A = np.column_stack([gx.ravel(), gy.ravel(), np.ones(25)])
    coef, *_ = np.linalg.lstsq(A, rc, rcond=None)
    xs = x0 + (np.arange(nx_) + 0.5) * res
    ys = y0 + (np.arange(ny_) + 0.5) * res
    X, Y = np.meshgrid(xs, ys)
    rows = coef[0, 0] * X + coef[1, 0] * Y + coef[2, 0]
    cols = coef[0, 1] * X + coef[1, 1] * Y + coef[2, 1]
    prob = ndimage.map_coordinates(raster.prob, [rows, cols], order=1, mode="constant", cval=0.0)
    return x0, y0, prob.astype(np.float32)


def _polyline(graph: MissionGraph, e) -> np.ndarray:
    if e.path is not None:
        return np.asarray(e.path, float)
    assert graph.xy is not None
    return np.asarray([graph.xy[e.u], graph.xy[e.v]], float)


def _point_at(line: np.ndarray, frac: float) -> tuple[np.ndarray, np.ndarray]:
    """Point at fraction ``frac`` of a polyline's length and the unit tangent there."""
    seg = np.diff(line, axis=0)
    L = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.concatenate([[0.0], np.cumsum(L)])
    s = frac * cum[-1]
    i = int(np.clip(np.searchsorted(cum, s) - 1, 0, len(seg) - 1))
    t = (s - cum[i]) / L[i] if L[i] > 0 else 0.0
    tangent = seg[i] / L[i] if L[i] > 0 else np.array([1.0, 0.0])
    return line[i] + t * seg[i], tangent


def check_edge_ids(graph: MissionGraph, scenario: Scenario) -> None:
    """Refuse (``ConfigError``, naming the key and the ids allowed) an ``[edges] blocked`` or
    ``open`` id that is not one of the graph's stochastic edges."""
    n = len(graph.stochastic_edges)
    for key in ("blocked", "open"):
        bad = [i for i in getattr(scenario.edges, key) if not 0 <= i < n]
        if bad:
            allowed = f"0..{n - 1}" if n else "none: the graph has no stochastic edges"
            raise ConfigError(
                f"scenario [edges] {key} = {bad}: not stochastic edge ids of the graph "
                f"(allowed: {allowed})"
            )


def sample_edge_states(graph: MissionGraph, scenario: Scenario) -> dict[int, bool]:
    """True state (blocked?) of every stochastic edge: forced, else drawn with its p_block."""
    check_edge_ids(graph, scenario)
    n = len(graph.stochastic_edges)
    rng = np.random.default_rng(scenario.edges.seed)
    draws = rng.random(n)
    out = {}
    for i, e in enumerate(graph.stochastic_edges):
        out[i] = bool(draws[i] < e.p_block)
        if i in scenario.edges.blocked:
            out[i] = True
        if i in scenario.edges.open:
            out[i] = False
    return out


def lake_of(
    scenario: Scenario, graph: MissionGraph | None = None, raster: ProbRaster | None = None
) -> tuple[MissionGraph, ProbRaster]:
    """The mission graph and probability raster of ``scenario``'s ``[lake]`` (each read
    unless given), checked for building its world: ``ConfigError`` naming the key for an
    unreadable or invalid ``[lake] graph``, a graph with no ``origin``, ``[edges]`` ids that
    are not the graph's stochastic edges, no raster or an unreadable one. Cheap (no grid is
    built): what a command checks before it starts anything."""
    g = scenario.lake.graph
    gpath = EXAMPLE_GRAPH if g == "example" else scenario.resolve(g)
    if graph is None:
        try:
            graph = MissionGraph.load(gpath)
        except GraphError as e:
            raise ConfigError(f"scenario [lake] graph = {g!r}: {e}") from e
    if not graph.origin:
        raise ConfigError(
            f"scenario [lake] graph = {g!r}: the graph has no 'origin'; the simulator needs "
            "its geodetic anchor"
        )
    check_edge_ids(graph, scenario)
    if raster is None:
        if scenario.lake.raster:
            p = scenario.resolve(scenario.lake.raster)
        elif graph.raster:
            p = Path(graph.raster)  # a graph's relative raster is relative to the graph file
            p = p if p.is_absolute() else gpath.parent / p
        else:
            raise ConfigError("scenario [lake] raster is not set and the graph has no 'raster'")
        try:
            raster = ProbRaster.read(p)
        except RasterError as e:
            raise ConfigError(f"scenario [lake] raster: {e}") from e
    return graph, raster


def build_world(
    scenario: Scenario,
    graph: MissionGraph | None = None,
    raster: ProbRaster | None = None,
    res_m: float = 1.0,
    wave_half_width_m: float = 40.0,
    wave_push_n: float = 150.0,
) -> World:
    """The true world of ``scenario`` (graph and raster read from its ``[lake]`` if not
    given; a lake that cannot be built is refused by :func:`lake_of`, ``ConfigError``)."""
    graph, raster = lake_of(scenario, graph, raster)
    origin = Origin(float(graph.origin["lat0"]), float(graph.origin["lon0"]))
    x0, y0, prob = _enu_grid(raster, origin, res_m)
    water = prob > 0.5
    blocked = sample_edge_states(graph, scenario)
    waves: list[WaveZone] = []
    for i, e in enumerate(graph.stochastic_edges):
        if not blocked[i]:
            continue
        line = _polyline(graph, e)
        mid, tan = _point_at(line, 0.5)
        if e.kind == "pinch":
            # A shoal across the channel: find the channel's centre at the path's middle
            # (the water cell farthest from land on the cross-section through it, within
            # 30 m, in the water run nearest the path), then every water cell within
            # 1.5 x its half-width + 3 m of it becomes land. (The farthest water within a
            # 30 m disc could lie in the basin beside a short strait: its disc then bit
            # the basin and buried the strait's end nodes.)
            c0 = int((mid[0] - x0) / res_m)
            r0 = int((mid[1] - y0) / res_m)
            m = int(150.0 / res_m)
            rs = slice(max(0, r0 - m), min(water.shape[0], r0 + m))
            cs = slice(max(0, c0 - m), min(water.shape[1], c0 + m))
            win = water[rs, cs]
            dist = ndimage.distance_transform_edt(win) * res_m
            o = np.arange(-30.0, 30.0 + 1e-9, 0.5 * res_m)
            qr = np.floor((mid[1] + o * tan[0] - y0) / res_m).astype(int) - rs.start
            qc = np.floor((mid[0] - o * tan[1] - x0) / res_m).astype(int) - cs.start
            ok = (qr >= 0) & (qr < win.shape[0]) & (qc >= 0) & (qc < win.shape[1])
            d_q = np.where(ok, dist[np.clip(qr, 0, win.shape[0] - 1),
                                    np.clip(qc, 0, win.shape[1] - 1)], 0.0)  # fmt: skip
            runs, n_runs = ndimage.label(d_q > 0)
            if n_runs:  # the water run on the cross-section nearest the path's middle
                wet = np.nonzero(runs)[0]
                run = runs[wet[np.argmin(np.abs(o[wet]))]]
                j = int(np.argmax(np.where(runs == run, d_q, -1.0)))
                kr, kc = int(qr[j]), int(qc[j])
            else:
                kr = min(max(r0 - rs.start, 0), win.shape[0] - 1)
                kc = min(max(c0 - cs.start, 0), win.shape[1] - 1)
            half = float(dist[kr, kc])
            rad = 1.5 * max(half, res_m) + 3.0
            yy, xx = np.mgrid[rs, cs]
            cx = (xx + 0.5) * res_m + x0
            cy = (yy + 0.5) * res_m + y0
            kx, ky = float(cx[kr, kc]), float(cy[kr, kc])
            win &= ~(np.hypot(cx - kx, cy - ky) <= rad)
        else:
            a, _ = _point_at(line, 0.3)
            b, _ = _point_at(line, 0.7)
            waves.append(
                WaveZone(
                    i,
                    float(a[0]),
                    float(a[1]),
                    float(b[0]),
                    float(b[1]),
                    wave_half_width_m,
                    wave_push_n,
                )
            )
    b = scenario.bathymetry
    depth = np.minimum(b.max_depth_m, b.slope * ndimage.distance_transform_edt(water) * res_m)
    grid = Grid(x0, y0, res_m, water, depth.astype(np.float32))
    rocks, logs, patches = [], [], []
    for o in scenario.obstacle:
        if o.kind == "rock":
            rocks.append(Rock(o.x, o.y, o.radius_m, o.top_m))
        elif o.kind == "log":
            h = 0.5 * o.length_m
            c, s = math.cos(math.radians(o.yaw_deg)), math.sin(math.radians(o.yaw_deg))
            logs.append(Log(o.x - h * c, o.y - h * s, o.x + h * c, o.y + h * s, o.radius_m))
        else:
            patches.append(Patch(o.kind, o.x, o.y, o.radius_m, o.drag))
    return World(graph, origin, grid, blocked, rocks, logs, patches, waves, scenario)
