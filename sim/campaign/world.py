"""One randomized simulated mission, drawn from a seed, ready for ``asv mission run``.

Source: issue 25 ("Autonomy campaign: randomized simulated missions and the paper's hard
cases"): each mission draws a synthetic lake (``mission.synth``, 300-800 m across so that
one mission takes minutes), targets, pinch points and windy crossings, plans it, draws the
true edge outcomes from their ``p_block``, scatters unmapped rocks (submerged and breaking
the surface), logs, weed and lily patches, wind and GPS-degraded zones; the run's distance
is compared with the policy's expected cost and with the optimum for the drawn world.
The pipeline and the optimum are those of Huang, Dugmag, Barfoot, Shkurti, "Stochastic
Planning for ASV Navigation Using Satellite Images" (ICRA 2023): satellite water
probability and stochastic graph (Sec. "Estimating Stochastic Graphs From Satellite
Imagery"), the exact PCCTP policy, and the privileged planner that knows every edge's
state (Sec. "Simulations"), here :func:`mission.evaluate.privileged_cost`.

    spec = draw_mission(root, seed)      # everything under root/<scenario_set>-<seed:05d>/
    asv mission run <spec.policy> --sim --scenario <spec.scenario>

Steps of :func:`draw_mission` (one ``numpy`` Generator seeded with ``seed``, every draw in
a fixed order: the same seed and :class:`WorldConfig` give byte-identical files, except
the solver's ``seconds`` in the policy file and ``dir`` in ``mission.json``):

1. **synth**: ``mission.synth.synth_lake(dir/synth, seed, size_px, n_dates, res_m,
   n_targets)`` with ``res_m`` and ``n_targets`` drawn from their ranges: a lake
   ``size_px * res_m`` across (two basins joined by a strait that is open on about two
   thirds of the dates, an island, bays, clouds).
2. **water**: the scenes' water probability GeoTIFF (``asv mission water``:
   ``mission.satellite``) → ``dir/water.tif``.
3. **build**: the stochastic graph (``asv mission build`` with the synth's
   ``targets.geojson`` and ``start.json``: ``mission.lakegraph.build_graph``) →
   ``dir/lake.graph.json`` (its ``raster`` relative: ``water.tif``). The builder's defaults
   are the paper's for 10 m cells; the synthetic lake has the same shape at ``res_m``, so
   the settings measured in cells (closing radius, mending width, smallest body, snapping,
   pinch seed spacing, cluster radius and saving) are scaled by ``res_m / 10``; the path
   clearance from the shore is :attr:`WorldConfig.clearance_m`; the windy distance stays
   absolute (the fetch waves need), see :attr:`WorldConfig.windy_distance_m`.
4. **solve**: the PCCTP exactly (``asv mission solve``: AO*, ``mission.pcctp``) →
   ``dir/mission.policy.json``; not exact within ``solve_time_limit_s`` is an error.
5. **truth**: each stochastic edge blocked ("U") when a uniform draw is below its
   ``p_block``, else traversable ("T"); the optimum (clairvoyant cost) and the number of
   targets reachable in that world.
6. **scatter**: on the policy's action paths (the ``path`` polylines of every graph edge
   some action of the policy drives or attempts), at uniform lateral offsets within
   ``offset_m``: rocks (Poisson, ``rocks_per_km`` of those paths; a ``submerged_fraction``
   with the top under water but above the hull's draft: only the sonar sees them; the
   others breaking the surface), floating logs, weed and lily patches (drag); a wind
   (speed, meteorological direction, gusts) and 0-2 GPS-degraded zones (tree cover) on
   the paths. Each obstacle lies wholly in the true world's water (``sim.world``, 1 m cells,
   a blocked strait's shoal included), nothing nearer than ``min_clear_m`` to the start
   or a target, and no rock or log closes a passage: wherever two graph nodes were joined
   by water an opening of ``min_gap_radii`` clearance radii wide (4: 4 m for the Heron)
   joined them, one still does afterwards (checked on the world's 1 m cells, so an
   opening up to a cell wider may be refused). A candidate that breaks a rule is drawn
   again (``tries`` times, then dropped).
7. **write**: ``dir/scenario.toml`` (``sim.scenario``: ``[lake]`` graph and raster
   relative to the TOML, ``[edges]`` blocked/open = the truth, obstacles, wind, GPS, the
   boat facing along its first path), checked by ``sim.scenario.load_scenario``; then
   ``dir/mission.json`` (:meth:`MissionSpec.to_json`), last. Every file is written
   atomically (``common.fileio``).

Scenario sets (``scenario_set``, :data:`sim.campaign.hardcases.SCENARIO_SETS`; an unknown
one is a WorldError naming the known ones): ``random`` is the steps above. A named hard case
(``rock-garden``, ``log``, ``weeds``, ``canopy``, ``gusts``) draws the same steps from the
same Generator (so ``<set>-N`` has the lake, policy, drawn truth, random scatter and camera
of ``random-N``), with its ``truth_override`` applied at step 5 (before the optimum) and,
after step 6, its generator (step ``<set>``, drawing from the Generator after the camera's
seed) giving the obstacles, GPS zones and wind that the scenario holds instead, and what
it placed, kept in :attr:`MissionSpec.hard_case` (:mod:`sim.campaign.hardcases` describes
each case, its success rule and its early verdict).

A failing step raises :class:`WorldError` naming the seed and the step; ``mission.json``
is removed when a draw starts and written only when every other file is, so a folder
without it is never taken for a mission (:func:`load_mission`).

Units: metres, seconds, m/s; the scenario's ``from_deg`` (meteorological, clockwise from
north) and ``yaw_deg`` (ENU, counter-clockwise from east) in degrees; positions ENU metres
about the graph's origin (the snapped start).
"""

from __future__ import annotations

import contextlib
import io
import itertools
import json
import math
import re
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np

from common.fileio import atomic_write_json, atomic_write_text
from mission.anytime import anytime_policy
from mission.evaluate import privileged_cost
from mission.graph import MissionGraph
from mission.lakegraph import LakeGraphConfig, build_graph, read_targets
from mission.pcctp import SolverConfig, solve
from mission.policy import policy_document
from mission.raster import ProbRaster
from mission.satellite import water_probability, write_probability
from mission.synth import synth_lake
from sim.boat import sim_vehicle
from sim.campaign.passage import WorldError, _Space
from sim.scenario import EdgesSection, LakeSection, Scenario, load_scenario
from sim.world import World, _point_at, _seg_dist, build_world

SYNTH_DIR = "synth"
RASTER_FILE = "water.tif"
GRAPH_FILE = "lake.graph.json"
POLICY_FILE = "mission.policy.json"
SCENARIO_FILE = "scenario.toml"
MISSION_FILE = "mission.json"
SPEC_VERSION = 1
_SET_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")

Range = tuple[float, float]


@dataclass(frozen=True)
class WorldConfig:
    """How missions are drawn (metres, seconds, m/s; a pair is an inclusive range drawn
    uniformly per mission). Campaign-TOML-overridable (``common.config``); a value out of
    its domain is refused at construction with a ValueError naming the field."""

    size_px: int = 120
    """Raster cells across the synthetic lake (even, >= 120)."""
    res_m: Range = (2.5, 6.5)
    """Cell size: the lake is ``size_px * res_m`` across (300-780 m by default)."""
    n_targets: tuple[int, int] = (2, 3)
    """Targets (inclusive range). At least 2: the synth puts its targets by farthest-point
    sampling, so the second is in the other basin and every mission needs the strait
    (one target shares the start's basin about half the time: no stochastic edge)."""
    n_dates: int = 12
    """Satellite dates of the synthetic stack."""
    clearance_m: float = 10.0
    """The graph's paths keep this far from the shore where the lake allows (the
    builder's 20 m default leaves little water in a 300 m lake)."""
    windy_distance_m: float = 200.0
    """Open water this far from any shore is windy (the paper's 200 m): the basins of a
    300-780 m lake are 120-320 m across, so by default there are no windy edges. Lower
    values make the most interior target (the synth's first) reachable only by windy
    edges, since it lies inside the windy area itself."""
    max_stochastic_edges: int = 6
    """At most this many stochastic edges (the exact solver is exponential in them)."""
    solve_time_limit_s: float = 60.0
    """The exact solve must finish within this (else the draw fails)."""
    rocks_per_km: float = 8.0
    """Unmapped rocks per km of the policy's paths (Poisson)."""
    submerged_fraction: float = 0.5
    """Share of the rocks whose top is under water (only the sonar sees them)."""
    rock_radius_m: Range = (0.5, 1.5)
    rock_top_submerged_m: Range = (-0.25, -0.05)
    """Top of a submerged rock (< 0, above the sim boat's 0.3 m draft: it would hit)."""
    rock_top_surface_m: Range = (0.1, 0.6)
    """Top of a rock breaking the surface (> 0)."""
    logs_per_km: float = 1.0
    log_length_m: Range = (3.0, 8.0)
    log_radius_m: Range = (0.15, 0.3)
    weed_per_km: float = 1.0
    lily_per_km: float = 1.0
    patch_radius_m: Range = (5.0, 15.0)
    weed_drag: Range = (2.0, 3.5)
    """Drag multiplier inside a weed patch (>= 1)."""
    lily_drag: Range = (1.3, 2.0)
    offset_m: float = 6.0
    """Obstacles sit within this lateral distance of the path they are scattered on."""
    wind_speed_mps: Range = (0.0, 5.0)
    gust_std_mps: Range = (0.0, 1.5)
    gust_tau_s: Range = (4.0, 12.0)
    gps_sigma_m: float = 0.7
    """Open-sky receiver error (per axis; Gauss-Markov)."""
    gps_zones: tuple[int, int] = (0, 2)
    """GPS-degraded zones (tree cover) on the paths (inclusive range)."""
    gps_zone_radius_m: Range = (20.0, 40.0)
    gps_zone_sigma_m: Range = (2.0, 4.0)
    gps_zone_hdop: Range = (2.5, 5.0)
    min_clear_m: float = 15.0
    """No obstacle nearer than this to the start or a target (surface distance)."""
    channel_depth_m: float = 2.5
    """Depth (m) the simulated lake has along the middle of every open stochastic edge
    (the synth's strait is a dredged channel with steep banks): the bathymetry's slope
    (``sim.scenario`` ``[bathymetry]``, depth = slope x distance to shore) is raised from
    ``bathymetry_slope`` until the channel's centre line is this deep. With the gentle
    default slope a 5-10 m strait is 0.2-0.4 m deep - at the sim boat's 0.3 m draft - and
    the mapper's shallow-water dilation (2 m) closes it for the planner."""
    bathymetry_slope: float = 0.08
    """The lake's depth gradient (m per m from the shore) where no channel needs more."""
    min_gap_radii: float = 4.0
    """No rock or log closes a passage: an opening of this many clearance radii of the
    vehicle (4: twice its clearance diameter) stays between any two graph nodes that had
    one."""
    vehicle: str = "heron-sim"
    """The vehicle description whose clearance radius the gap rule uses."""
    tries: int = 25
    """Draws per obstacle before it is dropped."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, tuple):
                ok = len(v) == 2 and all(_finite(x) for x in v) and v[0] <= v[1]
                if not ok:
                    raise ValueError(f"{f.name} {v!r} must be a pair (lo, hi) with lo <= hi")
            elif f.name != "vehicle" and not _finite(v):
                raise ValueError(f"{f.name} {v!r} must be a finite number")
        positive = ("res_m", "clearance_m", "windy_distance_m", "solve_time_limit_s")
        positive += ("rock_radius_m", "log_length_m", "log_radius_m", "patch_radius_m")
        positive += ("gust_tau_s", "gps_zone_radius_m", "min_gap_radii", "bathymetry_slope")
        for name in positive:
            if not min(_pair(getattr(self, name))) > 0:
                raise ValueError(f"{name} {getattr(self, name)!r} must be > 0")
        at_least_zero = ("rocks_per_km", "logs_per_km", "weed_per_km", "lily_per_km")
        at_least_zero += ("offset_m", "wind_speed_mps", "gust_std_mps", "gps_sigma_m")
        at_least_zero += ("gps_zone_sigma_m", "gps_zone_hdop", "min_clear_m", "gps_zones")
        at_least_zero += ("channel_depth_m",)
        for name in at_least_zero:
            if not min(_pair(getattr(self, name))) >= 0:
                raise ValueError(f"{name} {getattr(self, name)!r} must be >= 0")
        for name in ("n_targets", "gps_zones"):
            if not all(isinstance(x, int) and not isinstance(x, bool) for x in getattr(self, name)):
                raise ValueError(f"{name} {getattr(self, name)!r} must be integers")
        if self.n_targets[0] < 1:
            raise ValueError(f"n_targets {self.n_targets!r} must be >= 1")
        if not 0.0 <= self.submerged_fraction <= 1.0:
            raise ValueError(f"submerged_fraction {self.submerged_fraction!r} must be in [0, 1]")
        if not self.rock_top_submerged_m[1] < 0 < self.rock_top_surface_m[0]:
            raise ValueError("rock_top_submerged_m must be < 0 and rock_top_surface_m > 0")
        if min(self.weed_drag + self.lily_drag) < 1.0:
            raise ValueError("weed_drag and lily_drag must be >= 1")
        for name in ("size_px", "n_dates", "max_stochastic_edges", "tries"):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
                raise ValueError(f"{name} {v!r} must be an integer >= 1")


def _finite(x: object) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _pair(v: float | tuple) -> tuple:
    return v if isinstance(v, tuple) else (v,)


@dataclass
class MissionSpec:
    """One drawn mission: its files (under ``dir``), the truth and the reference costs.

    Attributes:
        mission_id: ``f"{scenario_set}-{seed:05d}"`` (the folder's name).
        expected_cost_m: the policy's expected distance (metres).
        optimum_m: the clairvoyant optimum for the drawn truth (edges known): the shortest
            closed walk from the start through every target reachable in the true world.
        truth: stochastic edge id -> "T" (traversable) or "U" (blocked).
        targets_reachable: targets reachable from the start in the true world.
        lake_extent_m: ``size_px * res_m``, the synthetic raster's width.
        obstacles: the scenario's ``[[obstacle]]`` tables (kind, x, y, ...), as written.
        res_m, n_targets: the drawn cell size and number of targets.
        wind: the scenario's ``[wind]``; gps_zones: its ``[[gps_zone]]`` tables.
        hard_case: what a hard case placed (:mod:`sim.campaign.hardcases`; ``{}`` for
            ``random``, and then left out of the JSON).
    """

    mission_id: str
    seed: int
    scenario_set: str
    dir: Path
    graph: Path
    policy: Path
    scenario: Path
    raster: Path
    expected_cost_m: float
    optimum_m: float
    truth: dict[int, str]
    targets_reachable: int
    lake_extent_m: float
    obstacles: list[dict[str, Any]]
    res_m: float = 0.0
    n_targets: int = 0
    wind: dict[str, float] = field(default_factory=dict)
    gps_zones: list[dict[str, float]] = field(default_factory=list)
    hard_case: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """A JSON object; file paths relative to ``dir`` when they are inside it."""

        def rel(p: Path) -> str:
            try:
                return str(Path(p).relative_to(self.dir))
            except ValueError:
                return str(p)

        out = {
            "version": SPEC_VERSION,
            "mission_id": self.mission_id,
            "seed": self.seed,
            "scenario_set": self.scenario_set,
            "dir": str(self.dir),
            "graph": rel(self.graph),
            "policy": rel(self.policy),
            "scenario": rel(self.scenario),
            "raster": rel(self.raster),
            "expected_cost_m": self.expected_cost_m,
            "optimum_m": self.optimum_m,
            "truth": {str(k): v for k, v in sorted(self.truth.items())},
            "targets_reachable": self.targets_reachable,
            "lake_extent_m": self.lake_extent_m,
            "res_m": self.res_m,
            "n_targets": self.n_targets,
            "obstacles": [dict(o) for o in self.obstacles],
            "wind": dict(self.wind),
            "gps_zones": [dict(z) for z in self.gps_zones],
        }
        if self.hard_case:
            out["hard_case"] = json.loads(json.dumps(self.hard_case))
        return out

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> MissionSpec:
        """The spec of :meth:`to_json`'s object (relative paths resolved against ``dir``);
        ValueError naming what is missing or wrong."""
        try:
            if d.get("version") != SPEC_VERSION:
                raise ValueError(f"version {d.get('version')!r} is not {SPEC_VERSION}")
            base = Path(d["dir"])

            def path(key: str) -> Path:
                p = Path(d[key])
                return p if p.is_absolute() else base / p

            truth = {int(k): str(v) for k, v in d["truth"].items()}
            if not set(truth.values()) <= {"T", "U"}:
                raise ValueError(f"truth {d['truth']!r}: each value must be T or U")
            return cls(
                mission_id=str(d["mission_id"]),
                seed=int(d["seed"]),
                scenario_set=str(d["scenario_set"]),
                dir=base,
                graph=path("graph"),
                policy=path("policy"),
                scenario=path("scenario"),
                raster=path("raster"),
                expected_cost_m=float(d["expected_cost_m"]),
                optimum_m=float(d["optimum_m"]),
                truth=truth,
                targets_reachable=int(d["targets_reachable"]),
                lake_extent_m=float(d["lake_extent_m"]),
                obstacles=[dict(o) for o in d["obstacles"]],
                res_m=float(d.get("res_m", 0.0)),
                n_targets=int(d.get("n_targets", 0)),
                wind=dict(d.get("wind", {})),
                gps_zones=[dict(z) for z in d.get("gps_zones", [])],
                hard_case=dict(d.get("hard_case", {})),
            )
        except (KeyError, TypeError, AttributeError) as e:
            raise ValueError(f"not a mission spec: {type(e).__name__} {e}") from e


def load_mission(folder: str | Path) -> MissionSpec | None:
    """The spec of a completely drawn mission folder, else ``None`` (no ``mission.json``,
    one that does not load, or a file it names missing). Paths are resolved against
    ``folder`` itself, so a mission folder may be moved."""
    folder = Path(folder)
    try:
        d = json.loads((folder / MISSION_FILE).read_text(encoding="utf-8"))
        spec = MissionSpec.from_json({**d, "dir": str(folder)})
    except (OSError, ValueError, TypeError):
        return None
    if not all(p.is_file() for p in (spec.graph, spec.policy, spec.scenario, spec.raster)):
        return None
    return spec


# ------------------------------------------------------------------------------- steps


@contextlib.contextmanager
def _step(seed: int, name: str, progress: bool) -> Iterator[None]:
    """Run a step: its exceptions become WorldError naming the seed and the step; its
    stderr (progress bars, warnings) shown only with ``progress``."""
    t0 = time.perf_counter()
    sink = sys.stderr if progress else io.StringIO()
    try:
        with contextlib.redirect_stderr(sink):
            yield
    except WorldError:
        raise
    except Exception as e:  # every failure of a step, named
        raise WorldError(seed, name, f"{type(e).__name__}: {e}") from e
    if progress:
        print(f"  {name}: {time.perf_counter() - t0:.2f} s", file=sys.stderr, flush=True)


def build_config(cfg: WorldConfig, res_m: float, seed: int) -> LakeGraphConfig:
    """The graph builder's settings for a synthetic lake of ``res_m`` cells (step 3 of the
    module docstring: cell-measured defaults scaled by ``res_m / 10``)."""
    d, s = LakeGraphConfig(), res_m / 10.0
    return LakeGraphConfig(
        det_close_m=d.det_close_m * s,
        mend_min_width_m=d.mend_min_width_m * s,
        min_body_m2=d.min_body_m2 * s * s,
        max_snap_m=d.max_snap_m * s,
        clearance_m=cfg.clearance_m,
        pinch_min_saving_m=d.pinch_min_saving_m * s,
        pinch_seed_spacing_m=d.pinch_seed_spacing_m * s,
        pinch_cluster_m=d.pinch_cluster_m * s,
        windy_distance_m=cfg.windy_distance_m,
        max_stochastic_edges=cfg.max_stochastic_edges,
        seed=seed,
    )


def _line(graph: MissionGraph, e: Any) -> np.ndarray:
    """An edge's polyline (ENU m) from ``e.u`` to ``e.v``."""
    if e.path is not None:
        return np.asarray(e.path, float)
    assert graph.xy is not None
    return np.asarray([graph.xy[e.u], graph.xy[e.v]], float)


def policy_lines(graph: MissionGraph, doc: dict[str, Any]) -> tuple[list[np.ndarray], float]:
    """The polylines (ENU m) of every graph edge some action of the policy ``doc`` drives
    (each hop of a move over the shortest known-open edge, as the executor does) or
    attempts, in a fixed order; and the boat's first heading (ENU radians, along the
    root action's first path)."""
    used: dict[tuple[int, int], None] = {}  # (0 deterministic | 1 stochastic, index)
    first: list[tuple[tuple[int, int], int]] = []

    def hop(info: str, a: int, b: int) -> tuple[int, int]:
        best: tuple[float, tuple[int, int]] | None = None
        for i, e in enumerate(graph.edges):
            if {e.u, e.v} == {a, b} and (best is None or e.length < best[0]):
                best = (e.length, (0, i))
        for i, e in enumerate(graph.stochastic_edges):
            if info[i] == "T" and {e.u, e.v} == {a, b} and (best is None or e.length < best[0]):
                best = (e.length, (1, i))
        if best is None:
            raise ValueError(f"policy hop {a} -> {b}: no known-open edge (info {info})")
        return best[1]

    for node in doc["nodes"]:
        if node["kind"] != "or":
            continue
        st, act = node["state"], node["action"]
        walk = [int(st["at"]), *map(int, act.get("via") or []), int(act["to"])]
        keys = [(hop(st["info"], a, b), a) for a, b in itertools.pairwise(walk) if a != b]
        if act["kind"] == "attempt":
            keys.append(((1, int(act["edge_id"])), int(act["to"])))
        for k, _ in keys:
            used[k] = None
        if node["id"] == doc["root"]:
            first = keys
    edges = (graph.edges, graph.stochastic_edges)
    lines = [_line(graph, edges[kind][i]) for kind, i in sorted(used)]
    yaw = math.pi / 2
    if first:
        (kind, i), frm = first[0]
        e = edges[kind][i]
        pts = _line(graph, e)
        pts = pts if frm == e.u else pts[::-1]
        d = np.hypot(*(pts - pts[0]).T)
        ahead = pts[min(int(np.searchsorted(d, 10.0)), len(pts) - 1)]
        if float(np.hypot(*(ahead - pts[0]))) > 0:
            yaw = math.atan2(float(ahead[1] - pts[0][1]), float(ahead[0] - pts[0][0]))
    return lines, yaw


# ------------------------------------------------------------------------------- scatter


def channel_slope(cfg: WorldConfig, world: World, channels: Sequence[np.ndarray]) -> float:
    """The bathymetry slope (m/m) that makes the middle of every channel the polylines
    ``channels`` (ENU m: the open stochastic edges' paths) run through at least
    ``cfg.channel_depth_m`` deep; at least ``cfg.bathymetry_slope``.

    The true world's depth is slope x distance to the shore (``sim.world``). At every
    0.5 m of a path the water is measured across it (perpendicular, out to ``R =
    channel_depth_m / bathymetry_slope`` each side, beyond which the default slope is deep
    enough anyway): the channel's middle lies half its width from either bank, so a path
    hugging one bank of a strait still measures the strait's half-width."""
    reach = cfg.channel_depth_m / cfg.bathymetry_slope
    offsets = np.arange(0.5, reach + 1e-9, 0.5)
    slope = cfg.bathymetry_slope
    for p in channels:
        seg = np.hypot(*np.diff(p, axis=0).T)
        keep = np.r_[True, seg > 1e-9]
        p, seg = p[keep], seg[seg > 1e-9]
        if len(p) < 2:
            continue
        cum = np.r_[0.0, np.cumsum(seg)]
        s = np.arange(0.0, float(cum[-1]) + 1e-9, 0.5)
        x, y = np.interp(s, cum, p[:, 0]), np.interp(s, cum, p[:, 1])
        k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
        tx, ty = (p[k + 1, 0] - p[k, 0]) / seg[k], (p[k + 1, 1] - p[k, 1]) / seg[k]
        width = np.zeros(len(s))
        for side in (-1.0, 1.0):  # metres of water from the path to the first land
            wx = x[:, None] - side * ty[:, None] * offsets
            wy = y[:, None] + side * tx[:, None] * offsets
            wet = world.is_water(wx, wy)
            run = np.where(wet.all(axis=1), len(offsets), np.argmin(wet, axis=1))
            width += 0.5 * run
        on = world.is_water(x, y)  # the blocked part of a closed strait is land
        if on.any():
            half = 0.5 * float(width[on].min())
            slope = max(slope, cfg.channel_depth_m / max(half, 0.5))
    return round(slope, 3)


def _r2(x: float) -> float:
    return round(float(x), 2)


def scatter(
    rng: np.random.Generator,
    cfg: WorldConfig,
    world: World,
    lines: Sequence[np.ndarray],
    clear_of: np.ndarray,
) -> tuple[list[dict[str, Any]], list[dict[str, float]]]:
    """Obstacles (``[[obstacle]]`` tables) and GPS zones (``[[gps_zone]]``) along
    ``lines`` (step 6 of the module docstring); ``clear_of``: (n, 2) ENU m, the start and
    the targets."""
    lengths = np.array([float(np.hypot(*np.diff(p, axis=0).T).sum()) for p in lines])
    total_km = float(lengths.sum()) / 1000.0
    weights = lengths / lengths.sum() if len(lines) and lengths.sum() > 0 else None
    radius = sim_vehicle(cfg.vehicle).hull.clearance_radius_m
    space = _Space(world, 0.5 * cfg.min_gap_radii * radius, np.asarray(world.graph.xy, float))

    def on_path(offset: float) -> tuple[float, float, float]:
        """A point at a uniform lateral offset of a uniform point of the paths; its yaw."""
        k = int(rng.choice(len(lines), p=weights))
        p, t = _point_at(lines[k], float(rng.uniform()))
        off = rng.uniform(-offset, offset)
        return float(p[0] - off * t[1]), float(p[1] + off * t[0]), math.atan2(t[1], t[0])

    def clear(dist_to: np.ndarray) -> bool:
        return bool(dist_to.min() >= cfg.min_clear_m) if len(dist_to) else True

    def rock() -> dict[str, Any] | None:
        x, y, _ = on_path(cfg.offset_m)
        r = _r2(rng.uniform(*cfg.rock_radius_m))
        sub = rng.uniform() < cfg.submerged_fraction
        top = _r2(rng.uniform(*(cfg.rock_top_submerged_m if sub else cfg.rock_top_surface_m)))
        x, y = _r2(x), _r2(y)
        a = np.linspace(0, 2 * math.pi, 16, endpoint=False)
        if not world.is_water(x + r * np.cos(a), y + r * np.sin(a)).all():
            return None
        if not clear(np.hypot(clear_of[:, 0] - x, clear_of[:, 1] - y) - r):
            return None
        if not space.add(lambda X, Y: np.hypot(X - x, Y - y) - r, (x - r, y - r, x + r, y + r)):
            return None
        return {"kind": "rock", "x": x, "y": y, "radius_m": r, "top_m": top}

    def log() -> dict[str, Any] | None:
        x, y, _ = on_path(cfg.offset_m)
        x, y = _r2(x), _r2(y)
        length = _r2(rng.uniform(*cfg.log_length_m))
        r = _r2(rng.uniform(*cfg.log_radius_m))
        yaw = round(float(rng.uniform(0.0, 180.0)), 1)
        c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
        hx, hy = 0.5 * length * c, 0.5 * length * s
        ax, ay, bx, by = x - hx, y - hy, x + hx, y + hy
        t = np.linspace(0.0, 1.0, max(2, int(length / 0.5) + 1))
        px, py = ax + t * (bx - ax), ay + t * (by - ay)
        if not all(world.is_water(px + o * s, py - o * c).all() for o in (-r, 0.0, r)):
            return None
        if not clear(_seg_dist(clear_of[:, 0], clear_of[:, 1], ax, ay, bx, by) - r):
            return None
        box = (min(ax, bx) - r, min(ay, by) - r, max(ax, bx) + r, max(ay, by) + r)
        if not space.add(lambda X, Y: _seg_dist(X, Y, ax, ay, bx, by) - r, box):
            return None
        return {"kind": "log", "x": x, "y": y, "radius_m": r, "length_m": length, "yaw_deg": yaw}

    def patch(kind: str) -> dict[str, Any] | None:
        x, y, _ = on_path(cfg.offset_m)
        x, y = _r2(x), _r2(y)
        r = _r2(rng.uniform(*cfg.patch_radius_m))
        drag = _r2(rng.uniform(*(cfg.weed_drag if kind == "weed" else cfg.lily_drag)))
        if not bool(world.is_water(np.array([x]), np.array([y]))[0]):
            return None
        if not clear(np.hypot(clear_of[:, 0] - x, clear_of[:, 1] - y) - r):
            return None
        return {"kind": kind, "x": x, "y": y, "radius_m": r, "drag": drag}

    makers = (
        (cfg.rocks_per_km, rock),
        (cfg.logs_per_km, log),
        (cfg.weed_per_km, lambda: patch("weed")),
        (cfg.lily_per_km, lambda: patch("lily")),
    )
    obstacles: list[dict[str, Any]] = []
    zones: list[dict[str, float]] = []
    if weights is None:
        return obstacles, zones
    for rate, make in makers:
        for _ in range(int(rng.poisson(rate * total_km))):
            for _ in range(cfg.tries):
                o = make()
                if o is not None:
                    obstacles.append(o)
                    break
    for _ in range(int(rng.integers(cfg.gps_zones[0], cfg.gps_zones[1] + 1))):
        r = _r2(rng.uniform(*cfg.gps_zone_radius_m))
        x, y, _ = on_path(0.5 * r)
        zones.append(
            {
                "x": _r2(x),
                "y": _r2(y),
                "radius_m": r,
                "sigma_m": _r2(rng.uniform(*cfg.gps_zone_sigma_m)),
                "hdop": _r2(rng.uniform(*cfg.gps_zone_hdop)),
            }
        )
    return obstacles, zones


# ------------------------------------------------------------------------------- TOML


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"{v!r} has no TOML form here")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"{type(v).__name__} {v!r} has no TOML form here")


def to_toml(doc: dict[str, Any], header: str = "") -> str:
    """A TOML text of ``doc``: top-level values, then tables, then arrays of tables."""
    lines = [f"# {h}" if h else "#" for h in header.splitlines()]
    scalars = {k: v for k, v in doc.items() if not isinstance(v, dict | list)}
    scalars |= {k: v for k, v in doc.items() if isinstance(v, list) and not _is_tables(v)}
    lines += [f"{k} = {_toml_value(v)}" for k, v in scalars.items()]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]"] + [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
    for k, v in doc.items():
        if isinstance(v, list) and _is_tables(v):
            for t in v:
                lines += ["", f"[[{k}]]"] + [f"{kk} = {_toml_value(vv)}" for kk, vv in t.items()]
    return "\n".join(lines) + "\n"


def _is_tables(v: list) -> bool:
    return bool(v) and all(isinstance(x, dict) for x in v)


# ------------------------------------------------------------------------------- draw


def mission_name(scenario_set: str, seed: int) -> str:
    """A mission's id and folder name: ``<scenario_set>-<seed:05d>``."""
    return f"{scenario_set}-{seed:05d}"


def draw_mission(
    root: str | Path,
    seed: int,
    scenario_set: str = "random",
    cfg: WorldConfig | None = None,
    progress: bool = False,
) -> MissionSpec:
    """Draw mission ``seed`` of ``scenario_set`` into ``root/<scenario_set>-<seed:05d>/``
    (the module docstring's steps); its spec. WorldError names the seed and the step that
    failed (``mission.json`` is then absent). ``progress``: the steps' progress bars and
    timings on stderr."""
    cfg = cfg or WorldConfig()
    if not (isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0):
        raise WorldError(seed, "seed", "must be an integer >= 0")
    if not _SET_NAME.match(scenario_set):
        raise WorldError(seed, "scenario_set", f"{scenario_set!r} is not a folder-safe name")
    from sim.campaign import hardcases

    case = hardcases.SCENARIO_SETS.get(scenario_set)
    if case is None:
        known = ", ".join(hardcases.SCENARIO_SETS)
        raise WorldError(seed, "scenario_set", f"{scenario_set!r} is not one of {known}")
    mission_id = mission_name(scenario_set, seed)
    d = Path(root) / mission_id
    with _step(seed, "folder", progress):
        d.mkdir(parents=True, exist_ok=True)
        (d / MISSION_FILE).unlink(missing_ok=True)
    if progress:
        print(f"mission {mission_id} -> {d}", file=sys.stderr, flush=True)
    rng = np.random.default_rng(seed)
    res_m = round(float(rng.uniform(*cfg.res_m)), 3)
    n_targets = int(rng.integers(cfg.n_targets[0], cfg.n_targets[1] + 1))
    build_seed = int(rng.integers(2**31 - 1))

    with _step(seed, "synth", progress):
        lake = synth_lake(d / SYNTH_DIR, seed, cfg.size_px, cfg.n_dates, res_m, n_targets)
    with _step(seed, "water", progress):
        prob, n_valid, transform, crs = water_probability(lake.scene_dirs)
        write_probability(d / RASTER_FILE, prob, n_valid, transform, crs)
    with _step(seed, "build", progress):
        raster = ProbRaster.read(d / RASTER_FILE)
        start = json.loads((lake.out_dir / "start.json").read_text(encoding="utf-8"))
        graph, report = build_graph(
            raster,
            read_targets(lake.out_dir / "targets.geojson"),
            (float(start["lat"]), float(start["lon"])),
            build_config(cfg, res_m, build_seed),
            name=mission_id,
        )
        graph = replace(graph, raster=RASTER_FILE)  # relative to the graph file
        graph.save(d / GRAPH_FILE)
        for w in report.warnings:
            print(f"warning: {w}", file=sys.stderr)
    with _step(seed, "solve", progress):
        sol = solve(graph, config=SolverConfig(time_limit_s=cfg.solve_time_limit_s))
        if sol.status != "ok":
            raise RuntimeError(f"not solved exactly within {cfg.solve_time_limit_s:g} s")
        doc = policy_document(graph, sol, anytime_policy(graph, sol).policy)
        atomic_write_json(d / POLICY_FILE, doc)
    with _step(seed, "truth", progress):
        draws = rng.random(graph.k)
        truth = {
            i: "U" if draws[i] < e.p_block else "T" for i, e in enumerate(graph.stochastic_edges)
        }
        drawn_truth = dict(truth)
        if case.truth_override is not None:
            truth = case.truth_override(graph, doc, truth)
        world_open = tuple(truth[i] == "T" for i in range(graph.k))
        optimum = float(privileged_cost(graph, world_open))
        opened = [i for i, s in truth.items() if s == "T"]
        reach = nx.node_connected_component(graph.to_networkx(opened), graph.start)
        targets_reachable = sum(t in reach for t in graph.targets)
    with _step(seed, "scatter", progress):
        lines, yaw = policy_lines(graph, doc)
        edges = EdgesSection(
            seed=seed,
            blocked=[i for i, s in truth.items() if s == "U"],
            open=[i for i, s in truth.items() if s == "T"],
        )
        bare = Scenario(
            name=mission_id,
            lake=LakeSection(graph=GRAPH_FILE, raster=RASTER_FILE),
            edges=edges,
            base_dir=str(d.resolve()),
        )
        world = build_world(bare, graph=graph, raster=raster)
        assert graph.xy is not None
        clear_of = np.asarray(graph.xy, float)[[graph.start, *graph.targets]]
        obstacles, zones = scatter(rng, cfg, world, lines, clear_of)
        wind = {
            "speed_mps": _r2(rng.uniform(*cfg.wind_speed_mps)),
            "from_deg": round(float(rng.uniform(0.0, 360.0)), 1),
            "gust_std_mps": _r2(rng.uniform(*cfg.gust_std_mps)),
            "gust_tau_s": _r2(rng.uniform(*cfg.gust_tau_s)),
        }
        camera_seed = int(rng.integers(2**31 - 1))
        open_lines = [
            _line(graph, e) for i, e in enumerate(graph.stochastic_edges) if truth[i] == "T"
        ]
        slope = channel_slope(cfg, world, open_lines)
    hard_case: dict[str, Any] = {}
    if case.generate is not None:
        with _step(seed, scenario_set, progress):
            placed = case.generate(
                hardcases.Base(seed, rng, cfg, world, graph, doc, lines, yaw, clear_of, truth,
                               drawn_truth, obstacles, zones, wind,
                               sim_vehicle(cfg.vehicle).hull.clearance_radius_m)
            )  # fmt: skip
            obstacles, zones, wind = placed.obstacles, placed.gps_zones, placed.wind
            hard_case = placed.hard_case
    with _step(seed, "write", progress):
        scenario = {
            "name": mission_id,
            "lake": {"graph": GRAPH_FILE, "raster": RASTER_FILE},
            "edges": {"seed": seed, "blocked": edges.blocked, "open": edges.open},
            "wind": wind,
            "gps": {"sigma_m": cfg.gps_sigma_m},
            "bathymetry": {"slope": slope},
            "boat": {"yaw_deg": round(math.degrees(yaw), 1)},
            "camera": {"seed": camera_seed},
            "gps_zone": zones,
            "obstacle": obstacles,
        }
        header = (
            f"Mission {mission_id}: drawn by sim.campaign.world (seed {seed}).\n"
            f"Lake {cfg.size_px} x {cfg.size_px} cells of {res_m:g} m, {n_targets} target(s); "
            f"policy expected cost {doc['expected_cost']:.1f} m, optimum {optimum:.1f} m.\n"
            "Truth: [edges] blocked (U) / open (T); obstacles are unmapped."
        )
        if hard_case:
            header += f"\nHard case {scenario_set} (sim.campaign.hardcases)."
        atomic_write_text(d / SCENARIO_FILE, to_toml(scenario, header))
        load_scenario(d / SCENARIO_FILE)  # what asv mission run will read
        spec = MissionSpec(
            mission_id=mission_id,
            seed=seed,
            scenario_set=scenario_set,
            dir=d,
            graph=d / GRAPH_FILE,
            policy=d / POLICY_FILE,
            scenario=d / SCENARIO_FILE,
            raster=d / RASTER_FILE,
            expected_cost_m=float(doc["expected_cost"]),
            optimum_m=optimum,
            truth=truth,
            targets_reachable=targets_reachable,
            lake_extent_m=round(cfg.size_px * res_m, 3),
            obstacles=obstacles,
            res_m=res_m,
            n_targets=n_targets,
            wind=wind,
            gps_zones=zones,
            hard_case=hard_case,
        )
        atomic_write_json(d / MISSION_FILE, spec.to_json())
    return spec
