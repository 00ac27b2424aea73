"""Lateral BIT*: OMPL's BITstar in the curvilinear (p, q) frame of the global path, with
the laterally weighted metric, planning backward from the window's far end to the boat.

Source: Sehn, Collier, Barfoot, "Off the Beaten Track: Laterally Weighted Motion Planning
for Local Obstacle Avoidance" (2023) — the weighted edge cost, backward search, sliding
window; Huang, Dugmag, Barfoot, Shkurti, "Stochastic Planning for ASV Navigation Using
Satellite Images" (ICRA 2023), Sec. "Local Path Tracking and Control" (400 initial samples,
150 per batch, a 40 m × 30 m window); Gammell, Srinivasa, Barfoot, "Batch Informed Trees
(BIT*)" (ICRA 2015) as implemented by OMPL (``ompl.geometric.BITstar``). VT&R 3's
``cbit/utils.cpp`` ``calc_weighted_dist`` gives the metric (read, not copied).

**Metric.** A straight (p, q) motion from (p1, q1) to (p2, q2) costs

    c = (1 + α (q1² + q1 q2 + q2²) / 3) · ‖(Δp, Δq)‖ · (1 + u · f_unknown),

the Euclidean length weighted by the mean of 1 + α q² along the motion (VT&R's
``calc_weighted_dist``), times a penalty for the fraction of the motion through unknown
cells (``CollisionParams.unknown_cost`` u; the fraction of the motion's collision-check
points, ≤ 0.25 m apart, that lie in unknown cells). BIT* needs an admissible estimate of the best
path's cost between two states (its cost-to-come and cost-to-go heuristics); the straight
motion's cost is *not* one (a path that dips towards q = 0 can be cheaper), and OMPL's
``PathLengthOptimizationObjective`` would use exactly that (its ``motionCostHeuristic`` is
``motionCost``). Along any path, (1 + α q²)·√(dp² + dq²) ≥ √(dp² + dF²) with
F(q) = q + α q³ / 3 (monotonic), so the cost is at least the straight distance in (p, F):

    h = √(Δp² + (F(q2) − F(q1))²)  ≥  ‖(Δp, Δq)‖,

admissible and tighter than the Euclidean distance. The objective subclasses
``PathLengthOptimizationObjective`` overriding ``motionCost`` and ``motionCostHeuristic``
with these; its direct informed sampler (the Euclidean prolate hyperspheroid) contains the
informed set of this metric (Euclidean ≤ h ≤ cost), so informed sampling stays correct.
α defaults to 0.05 per m²: VT&R's 0.5 is for a ±2.5 m corridor; at the 30 m window's
edge α = 0.05 weighs travel 12×, at 2 m off the path 1.2×.

**Speed.** Each candidate edge costs OMPL a Python call; the motion check samples the ENU
curve only when the clearance field's disc cover (``collision``'s module doc) cannot clear it
from the free radii at its two ends (about 85 % of the edges a search tries are cleared so).

**Window and direction.** The search space is the box p ∈ [p_boat − 2 m, p_end],
q ∈ [−W/2, W/2] (W = 30 m, 60 m when attempting a stochastic edge), p_end = p_boat + 40 m
or the path's end. BIT* grows its tree from the goal (p_end, 0) and searches for the boat,
so the tree's root does not move with the boat (the paper's reason); the solution is
reversed and mapped to ENU.

**Narrow bottlenecks: the wider way.** When the window is open (the connectivity check
below) but its coarse route (:func:`.guide.coarse_route`: the cheapest route in the lateral
metric over the window's free raster) passes a *narrow bottleneck* — a raster cell in a gap
(its ``guide.narrow_box_m`` square less than ``guide.narrow_share`` free, as the guide's
bottlenecks) whose free radius (``ClearanceField.free_radius``) is below ``narrow_widen_m``,
and farther than the clearance plus ``relax_radius_m`` from the boat — the plan looks for
a way round it first: every narrow bottleneck of the window is closed (the grid cells under
them marked occupied, so the clearance field, the connectivity check, the guide and the
search all see it shut) and the window is widened as for a walled one (30 → 60 → 100 m)
until, so closed, the boat reaches as far along the window as it did through the
bottleneck. The search then runs in that window on that field (its paths keep the
clearance of the true grid too: closing only adds obstacles). When no window up to
``window_width_max_m`` has such a way, the narrow way is searched as before, and without a
narrow bottleneck on the route nothing changes. Off by default (``narrow_widen_m`` 0; see
its doc for the campaign's evidence against it as it stands). Why: in campaign
rock-garden-01019 a line of rocks crossed the path with a 4.7 m opening 5 m off it
(after the mapper's inflation and the 0.99 m clearance on both sides, a corridor of
about 0.25 m) and a 9.4 m one 36 m to the side; BIT* ran out of its 0.5 s on 9 replans
and the boat stalled 180 s in the narrow opening's mouth (the paper's "trap", 3 of its 10
field runs).

**Differences from the paper's implementation** (OMPL 2.0.1's Python bindings, tested):
- *No pre-seeded samples; guided thinning instead.* The bindings expose no hook into BIT*'s
  sampler: the state spaces have no trampoline for ``allocDefaultStateSampler``, and neither
  ``setStateSamplerAllocator`` nor ``InformedSampler`` / ``allocInformedStateSampler`` are
  bound. The q = 0 seeds every 0.5 m are therefore not given to BIT*; the global path is
  published as is when no obstacle touches it in the window (no search). Their purpose — a
  fast first solution — is served by :mod:`.guide`: when uniform batches have found nothing
  after ``guide.after_s`` (0.1 s), the state validity checker also thins BIT*'s candidates
  (rejection sampling) so that its next batches concentrate in tubes along the narrow
  stretches of a coarse route through the window's free raster, until the first solution.
- *The tree is not kept across boat motion.* BITstar ignores a changed goal (a new goal
  state on the same problem, a new problem definition, or a goal region reporting more
  samples are all ignored without ``clear()``), so each replan is a new search on the same
  frame and clearance field; replans happen only when the current path is cut, the global
  path changes, the window slides past the current plan, or on request (``node``).
- *Pruning is off.* OMPL 2.0.1's BITstar crashes (segfault in
  ``bestPathFromGoalToStart``) on a second ``solve`` after it pruned, with this metric;
  without pruning the search is exact but keeps all samples (a window holds ≤ a few
  thousand).
- *Early infeasibility.* Before searching, the window is rasterised at 0.25 m in (p, q)
  and its free cells labelled (``scipy.ndimage.label``, 8-connected): when the boat's cell
  and every cell near the window's end are in different components no search can succeed,
  and the plan is infeasible at once (BIT* alone never proves that). The same labels pick
  the search root when (p_end, 0) itself is blocked: the reachable free cell with the
  largest p, then the smallest |q|.
"""

from __future__ import annotations

import math
import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from services.planner import raster
from services.planner.collision import ClearanceField, CollisionParams, Grid
from services.planner.curvilinear import CurvilinearFrame
from services.planner.guide import GuideParams, SamplingGuide, coarse_route

try:  # OMPL is the [atom] extra's; the import error is raised when a planner is built
    import ompl.util as ou
    from ompl import base as ob
    from ompl import geometric as og
except ImportError as _e:  # pragma: no cover - exercised only without the extra
    ob = og = ou = None
    _OMPL_ERROR: ImportError | None = _e
else:
    _OMPL_ERROR = None
    ou.setLogLevel(ou.LogLevel.LOG_WARN)


@dataclass
class PlannerParams:
    """Lateral BIT* settings ([planner] in TOML); the paper's values as defaults."""

    lateral_weight: float = 0.05
    """α of the metric (1/m²): weight 1 + α q² on motion q metres off the path."""
    initial_samples: int = 400
    """Samples in BIT*'s first batch."""
    batch_samples: int = 150
    """Samples per batch after the first solution."""
    window_length_m: float = 40.0
    """Length of the sampling window ahead of the boat (m of arc length)."""
    window_width_m: float = 30.0
    """Width of the window (m, centred on the path)."""
    window_width_stochastic_m: float = 60.0
    """Width while attempting a stochastic or pinch edge (``edge_id`` ≥ 0; the paper's
    rock-garden failure was a wider opening more than 30 m off the path)."""
    window_width_max_m: float = 100.0
    """When no free way crosses the window (its connectivity check: the boat boxed in, or
    walled off from the window's far end) the width is doubled, up to this, before the
    plan fails: a way round 30-40 m to the side of a blocked path (the paper's rock
    garden) is found wherever the path runs. A way inside the first window is planned
    exactly as without it; a window already this wide (or wider) is not widened. The way
    round a narrow bottleneck (``narrow_widen_m``) is looked for up to this width too."""
    narrow_widen_m: float = 0.0
    """When the window's coarse route passes a gap whose free radius (m;
    ``ClearanceField.free_radius``, itself conservative by about 0.35 m) is below this, the
    search takes a wider way round it when one exists: such gaps closed, the window widened
    up to ``window_width_max_m`` (module doc, "Narrow bottlenecks"). 0.3 m: a corridor for
    the boat's centre under about 1 m wide (an opening under about 3.3 m between occupied
    cells at 0.99 m clearance). 0 (the default): off. Off because in the campaign with 0.3
    (d0043aa) 3 of the first 4 rock-garden missions, which had all passed without it, hit
    a submerged rock in the line: their tracks turn along the line at it (rock-garden-01000,
    -01003) or brush the narrow opening's edge (-01002), among rocks the camera cannot see
    and the forward sonar sees late; the likely trigger is the rule closing the narrow
    opening once the boat is at it (the runs kept no planner counters to confirm it)."""
    behind_m: float = 2.0
    """The window starts this far (m) behind the boat's projection."""
    rewire_factor: float = 1.1
    """BIT*'s rewiring radius factor (OMPL's default)."""
    improve_s: float = 0.3
    """Wall time (s) spent improving after the first solution."""
    first_solution_s: float = 1.0
    """Wall time (s) BIT* may take to find a first solution before the plan fails."""
    lattice_m: float = 0.25
    """Spacing (m) of the (p, q) raster of the connectivity check."""
    output_step_m: float = 0.5
    """Largest ENU spacing of the published local path's points (m)."""
    seed: int = 0
    """OMPL's random seed (0: from the clock); set once per process."""
    guide: GuideParams = field(default_factory=GuideParams)
    """Guided sampling for a first solution that is slow to come (:mod:`.guide`;
    ``[planner.guide]`` in TOML)."""

    def __post_init__(self) -> None:
        if self.lateral_weight < 0:
            raise ValueError("lateral_weight must be >= 0")
        if self.initial_samples < 1 or self.batch_samples < 1:
            raise ValueError("initial_samples and batch_samples must be >= 1")
        if self.window_width_max_m < self.window_width_m:
            raise ValueError("window_width_max_m must be >= window_width_m")
        if min(self.window_length_m, self.window_width_m, self.window_width_stochastic_m) <= 0:
            raise ValueError("window sizes must be > 0")
        if self.lattice_m <= 0 or self.output_step_m <= 0:
            raise ValueError("lattice_m and output_step_m must be > 0")
        if self.narrow_widen_m < 0:
            raise ValueError("narrow_widen_m must be >= 0")


def motion_samples(bound_m: float, step_m: float) -> int:
    """Number of evenly spaced points (ends included) that check a motion of ENU length at
    most ``bound_m`` at ≤ ``step_m`` spacing."""
    return max(2, math.ceil(bound_m / step_m) + 1)


def lateral_cost(
    p1: np.ndarray | float,
    q1: np.ndarray | float,
    p2: np.ndarray | float,
    q2: np.ndarray | float,
    alpha: float,
) -> np.ndarray | float:
    """Cost of straight (p, q) motions (metres of weighted length; module doc)."""
    q1a, q2a = np.asarray(q1, float), np.asarray(q2, float)
    w = 1.0 + alpha * (q1a * q1a + q1a * q2a + q2a * q2a) / 3.0
    return w * np.hypot(np.asarray(p2, float) - p1, q2a - q1a)


@dataclass(frozen=True)
class Window:
    """The sampling box in (p, q) metres and the boat's and root's (p, q)."""

    p_min: float
    p_max: float
    q_min: float
    q_max: float
    boat: tuple[float, float]
    root: tuple[float, float]
    p_end: float
    """The window's nominal far end (the root is (p_end, 0) unless that is blocked)."""


@dataclass(frozen=True)
class Reach:
    """The connectivity check of one window (:meth:`LateralPlanner.reach`)."""

    window: Window
    field: ClearanceField
    """The clearance field searched (relaxed near the boat)."""
    reach: np.ndarray
    """n_p × n_q bool: the (p, q) raster's free cells the boat's cell is connected to."""
    ps: np.ndarray
    qs: np.ndarray
    boat_label: int
    """The boat's component label (0: the boat's cell is not free: boxed in)."""
    p_reach: float
    """The largest p (m) of a reachable raster cell (-inf when none)."""

    @property
    def width(self) -> float:
        """The window's width (m)."""
        return self.window.q_max - self.window.q_min


@dataclass
class Plan:
    """One planning result. ``points`` n×2 ENU from the boat on (empty when infeasible);
    ``cost`` in the lateral metric (inf when infeasible); ``trivial``: the global path
    itself, no search; times in wall milliseconds."""

    feasible: bool
    points: np.ndarray
    cost: float
    trivial: bool = False
    reason: str = ""
    first_solution_ms: float | None = None
    planning_ms: float = 0.0
    improvements: int = 0
    window: Window | None = None
    wider_way: bool = False
    """The window's best route was through a narrow bottleneck and the search ran with such
    bottlenecks closed, in a window wide enough for the way round (module doc)."""
    search: Search | None = field(default=None, repr=False)


_SEEDED = False
_CLEAR = (True, 0.0)


def _seed_ompl(seed: int) -> None:
    global _SEEDED
    if seed and not _SEEDED:
        ou.RNG.setSeed(int(seed))
        _SEEDED = True


class Search:
    """One BIT* search over ``window`` (OMPL objects and the Python callbacks)."""

    def __init__(
        self,
        frame: CurvilinearFrame,
        field_: ClearanceField,
        window: Window,
        params: PlannerParams,
        unknown_cost: float,
    ) -> None:
        if _OMPL_ERROR is not None:
            raise RuntimeError(f"the planner needs OMPL (pip install ompl): {_OMPL_ERROR}")
        _seed_ompl(params.seed)
        self.frame, self.field, self.window, self.params = frame, field_, window, params
        self.alpha, self.unknown_cost = params.lateral_weight, unknown_cost
        self.guide: SamplingGuide | None = None
        self._ends = {tuple(map(float, window.root)), tuple(map(float, window.boat))}
        self._cache: dict[tuple[float, float, float, float], tuple[bool, float]] = {}
        self.step = field_.params.check_step_m
        self.checks = 0
        space = ob.RealVectorStateSpace(2)
        bounds = ob.RealVectorBounds(2)
        bounds.setLow(0, window.p_min)
        bounds.setHigh(0, window.p_max)
        bounds.setLow(1, window.q_min)
        bounds.setHigh(1, window.q_max)
        space.setBounds(bounds)
        si = ob.SpaceInformation(space)
        si.setStateValidityChecker(_weak_method(self._state_valid))
        self._validator = _MotionValidator(si, self)
        si.setMotionValidator(self._validator)
        si.setup()
        pdef = ob.ProblemDefinition(si)
        root, boat = space.allocState(), space.allocState()
        root[0], root[1] = window.root
        boat[0], boat[1] = window.boat
        pdef.setStartAndGoalStates(root, boat, 1e-6)
        self._objective = _LateralObjective(si, self)
        pdef.setOptimizationObjective(self._objective)
        planner = og.BITstar(si)
        planner.setProblemDefinition(pdef)
        planner.setSamplesPerBatch(params.initial_samples)
        planner.setRewireFactor(params.rewire_factor)
        planner.setPruning(False)
        planner.setStopOnSolnImprovement(True)
        planner.setup()
        self.space, self.si, self.pdef, self.planner = space, si, pdef, planner
        self._states = (root, boat)
        self.best_cost = math.inf

    # -- callbacks (from OMPL's C++) ----------------------------------------------------
    def _state_valid(self, s: object) -> bool:
        p, q = s[0], s[1]  # type: ignore[index]
        if not self.field.free_point(*self.frame.point(p, q)):
            return False
        # the root and the boat are never thinned (BIT* refuses an invalid start or goal)
        return self.guide is None or (p, q) in self._ends or self.guide.keep(p, q)

    def edge(self, p1: float, q1: float, p2: float, q2: float) -> tuple[bool, float]:
        """(free, fraction of its points in unknown cells) of the straight (p, q) motion:
        clear at once when the field's disc cover holds, else from its ENU points at most
        ``check_step_m`` apart (cached per motion)."""
        key = (p1, q1, p2, q2) if (p1, q1) <= (p2, q2) else (p2, q2, p1, q1)
        hit = self._cache.get(key)
        if hit is None:
            bound = self.frame.enu_length_bound(p2 - p1, q2 - q1, max(abs(q1), abs(q2)))
            if self.field.covers(self.frame.point(p1, q1), self.frame.point(p2, q2), bound):
                hit = _CLEAR
            else:
                self.checks += 1
                pts = self.frame.motion(p1, q1, p2, q2, motion_samples(bound, self.step))
                hit = self.field.check(pts)
            if len(self._cache) > 200_000:
                self._cache.clear()
            self._cache[key] = hit
        return hit

    def motion_cost(self, p1: float, q1: float, p2: float, q2: float) -> float:
        """The lateral metric of the motion times the unknown-cell penalty."""
        w = 1.0 + self.alpha * (q1 * q1 + q1 * q2 + q2 * q2) / 3.0
        base = w * math.hypot(p2 - p1, q2 - q1)
        if self.unknown_cost <= 0 or not self.field.any_unknown:
            return base
        return base * (1.0 + self.unknown_cost * self.edge(p1, q1, p2, q2)[1])

    # -- search -------------------------------------------------------------------------
    def start_guide(self, guide: SamplingGuide) -> None:
        """Thin BIT*'s next batches towards ``guide``'s tubes until the first solution
        (:mod:`.guide`); more candidates per batch keep about ``initial_samples``."""
        self.guide = guide
        self.planner.setSamplesPerBatch(guide.candidates)

    def improve(self, budget_s: float) -> bool:
        """Search up to ``budget_s`` wall seconds or until the solution improves; True
        when it did."""
        if budget_s <= 0:
            return False
        self.planner.solve(budget_s)
        if not self.pdef.hasExactSolution():
            return False
        cost = float(self.planner.bestCost().value())
        if cost < self.best_cost - 1e-9:
            if not math.isfinite(self.best_cost):
                self.planner.setSamplesPerBatch(self.params.batch_samples)
                if self.guide is not None:
                    self.guide.active = False  # BIT*'s informed sampling from here on
            self.best_cost = cost
            return True
        return False

    def solution_pq(self) -> np.ndarray:
        """The best path as (p, q) vertices from the boat to the root (m×2)."""
        path = self.pdef.getSolutionPath()
        pts = [(path.getState(i)[0], path.getState(i)[1]) for i in range(path.getStateCount())]
        return np.asarray(pts[::-1], dtype=np.float64)

    def solution_enu(self, step_m: float) -> np.ndarray:
        """The best path in ENU from the boat, points at most ``step_m`` apart."""
        pq = self.solution_pq()
        parts = []
        for (p1, q1), (p2, q2) in zip(pq[:-1], pq[1:], strict=True):
            n = max(2, math.ceil(math.hypot(p2 - p1, q2 - q1) / step_m) + 1)
            t = np.linspace(0.0, 1.0, n)[:-1]
            parts.append(self.frame.to_enu(p1 + t * (p2 - p1), q1 + t * (q2 - q1)))
        parts.append(self.frame.to_enu(pq[-1:, 0], pq[-1:, 1]))
        return np.vstack(parts)

    def tree(self) -> tuple[np.ndarray, np.ndarray]:
        """The search graph for drawing: vertices (m×2 ENU) and edges (k×2 indices)."""
        # OMPL 2.0.1's bindings then keep this search's space information and motion
        # validator alive until exit (nanobind reports them then): for one-shot tools only
        data = ob.PlannerData(self.si)
        self.planner.getPlannerData(data)
        n = data.numVertices()
        pq = np.array(
            [(data.getVertex(i).getState()[0], data.getVertex(i).getState()[1]) for i in range(n)]
        ).reshape(-1, 2)
        edges = [(i, j) for i in range(n) for j in data.getEdges(i)]
        data.clear()
        xy = self.frame.to_enu(pq[:, 0], pq[:, 1]) if n else np.zeros((0, 2))
        return xy, np.asarray(edges, dtype=np.int64).reshape(-1, 2)


if ob is not None:
    _Cost, _hypot = ob.Cost, math.hypot

    class _LateralObjective(ob.PathLengthOptimizationObjective):
        """PathLength (Euclidean heuristic, direct informed sampling) with the lateral
        metric as the true motion cost."""

        def __init__(self, si: object, search: Search) -> None:
            super().__init__(si)
            self._search = weakref.proxy(search)  # no cycle through OMPL's C++ (it leaks)
            self._a3 = search.alpha / 3.0
            self._unknown = search.unknown_cost > 0 and search.field.any_unknown

        def motionCost(self, a: object, b: object) -> object:  # noqa: N802 - OMPL's name
            p1, q1, p2, q2 = a[0], a[1], b[0], b[1]  # type: ignore[index]
            if self._unknown:
                return ob.Cost(self._search.motion_cost(p1, q1, p2, q2))
            # Search.motion_cost without unknown cells, inlined
            w = 1.0 + self._a3 * (q1 * q1 + q1 * q2 + q2 * q2)
            return ob.Cost(w * _hypot(p2 - p1, q2 - q1))

        def motionCostHeuristic(self, a: object, b: object) -> object:  # noqa: N802
            # the module doc's h = hypot(Δp, F(q2) − F(q1)); BIT* asks ~30 000 times a search
            q1 = a[1]  # type: ignore[index]
            q2 = b[1]  # type: ignore[index]
            return _Cost(_hypot(b[0] - a[0], q2 - q1 + self._a3 * (q2 * q2 * q2 - q1 * q1 * q1)))  # type: ignore[index]

    class _MotionValidator(ob.MotionValidator):
        """Checks (p, q) motions as ENU points ≤ ``check_step_m`` apart (vectorised)."""

        def __init__(self, si: object, search: Search) -> None:
            super().__init__(si)
            self._search = weakref.proxy(search)

        def checkMotion(self, a: object, b: object, *_: object) -> bool:  # noqa: N802
            return self._search.edge(a[0], a[1], b[0], b[1])[0]  # type: ignore[index]


def _weak_method(method: Callable[[object], bool]) -> Callable[[object], bool]:
    """A callable for OMPL that does not keep its object alive (OMPL's C++ holding a
    strong reference to the search would make every search immortal)."""
    ref = weakref.WeakMethod(method)  # type: ignore[arg-type]

    def call(state: object) -> bool:
        m = ref()
        return bool(m(state)) if m is not None else False

    return call


def plugged(grid: Grid, xy: np.ndarray) -> Grid:
    """``grid`` with the cells under the ENU points ``xy`` (k×2, m) occupied (255): the
    narrow bottlenecks closed (module doc). Grown with unknown cells (128, as outside a
    grid) where a point lies beyond it; ``grid`` itself is not changed."""
    res = grid.resolution
    cols = np.floor((xy[:, 0] - grid.origin_x) / res).astype(np.int64)
    rows = np.floor((xy[:, 1] - grid.origin_y) / res).astype(np.int64)
    h, w = grid.prob.shape
    r0, c0 = min(0, int(rows.min())), min(0, int(cols.min()))
    r1, c1 = max(h, int(rows.max()) + 1), max(w, int(cols.max()) + 1)
    prob = np.full((r1 - r0, c1 - c0), 128, dtype=np.uint8)
    prob[-r0 : h - r0, -c0 : w - c0] = grid.prob
    prob[rows - r0, cols - c0] = 255
    return Grid(grid.origin_x + c0 * res, grid.origin_y + r0 * res, res, prob)


def clearance_of_hull(width_m: float, margin_m: float) -> float:
    """The planner's clearance (m): the hull's half-width plus the margin."""
    return 0.5 * float(width_m) + float(margin_m)


class LateralPlanner:
    """Plans local paths along a global path through an occupancy grid (module doc)."""

    def __init__(
        self, params: PlannerParams, collision: CollisionParams, clearance_m: float
    ) -> None:
        self.params, self.collision, self.clearance = params, collision, float(clearance_m)

    def window(
        self,
        frame: CurvilinearFrame,
        boat_xy: np.ndarray,
        stochastic: bool,
        p_hint: float | None,
        width_m: float | None = None,
    ) -> Window:
        """The sampling window for the boat at ``boat_xy`` (root not yet checked);
        ``width_m`` overrides the width (m) the edge kind gives."""
        P = self.params
        pb, qb = frame.from_enu(np.asarray(boat_xy, float), p_hint)
        pb, qb = float(pb), float(qb)
        if width_m is None:
            width_m = P.window_width_stochastic_m if stochastic else P.window_width_m
        half = 0.5 * width_m
        p_end = min(pb + P.window_length_m, frame.length)
        p_end = max(p_end, pb)
        return Window(
            p_min=min(pb, p_end) - P.behind_m,
            p_max=max(p_end, pb) + 1e-6,
            q_min=min(-half, qb - 1.0),
            q_max=max(half, qb + 1.0),
            boat=(pb, qb),
            root=(p_end, 0.0),
            p_end=p_end,
        )

    def field_for(self, grid: Grid, frame: CurvilinearFrame, w: Window) -> ClearanceField:
        """The clearance field over the ENU box that holds the window."""
        ps = np.linspace(w.p_min, w.p_max, max(2, math.ceil((w.p_max - w.p_min) / 2) + 1))
        qs = np.linspace(w.q_min, w.q_max, max(2, math.ceil((w.q_max - w.q_min) / 2) + 1))
        pp, qq = np.meshgrid(ps, qs)
        xy = frame.to_enu(pp.ravel(), qq.ravel())
        box = (*xy.min(axis=0), *xy.max(axis=0))
        return ClearanceField(grid, self.clearance, self.collision, box)  # type: ignore[arg-type]

    def search_field(
        self, grid: Grid, frame: CurvilinearFrame, w: Window, boat_xy: np.ndarray
    ) -> ClearanceField:
        """:meth:`field_for` relaxed within ``relax_radius_m`` of the boat: the field
        :meth:`plan` searches (and :mod:`.lattice`'s reference solves on)."""
        fld = self.field_for(grid, frame, w)
        fld.relax_near(float(boat_xy[0]), float(boat_xy[1]), self.collision.relax_radius_m)
        return fld

    def connectivity(
        self, frame: CurvilinearFrame, fld: ClearanceField, w: Window, knight: bool = False
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """Free-cell labels of the (p, q) raster of ``w``: (labels, ps, qs, boat label;
        0 when the boat's own cell is not free). 8-connected; with ``knight`` also joined by
        knight moves whose midpoint is free — the lattice's moves: the raster's free test
        is conservative by up to a fine-cell diagonal, and a gap can be open to a knight
        move between two free cells while the cells in between are not."""
        step = self.params.lattice_m
        ps = np.arange(w.p_min, w.p_max + 1e-9, step)
        qs = np.arange(w.q_min, w.q_max + 1e-9, step)
        pp, qq = np.meshgrid(ps, qs, indexing="ij")
        free = fld.free(frame.to_enu(pp, qq))
        if not knight:
            labels, _ = ndimage.label(free, structure=np.ones((3, 3), dtype=bool))
        else:
            rows, cols = zip(*(raster.pairs(free, di, dj) for di, dj in raster.KING), strict=True)
            rows, cols = list(rows), list(cols)
            for di, dj in raster.KNIGHT:
                a, b = raster.pairs(free, di, dj)
                ia, ja = np.divmod(a, len(qs))
                mid = fld.free(frame.to_enu(ps[ia] + 0.5 * di * step, qs[ja] + 0.5 * dj * step))
                rows.append(a[mid])
                cols.append(b[mid])
            n = free.size
            graph = coo_matrix(
                (np.ones(sum(map(len, rows))), (np.concatenate(rows), np.concatenate(cols))),
                shape=(n, n),
            )
            _, comp = connected_components(graph, directed=False)
            labels = np.where(free.ravel(), comp + 1, 0).reshape(free.shape)
        ib = int(np.clip(np.rint((w.boat[0] - w.p_min) / step), 0, len(ps) - 1))
        jb = int(np.clip(np.rint((w.boat[1] - w.q_min) / step), 0, len(qs) - 1))
        boat_label = int(labels[ib, jb])
        if boat_label == 0:  # the nearest raster point may sit in the obstacle's clearance
            near = labels[max(0, ib - 2) : ib + 3, max(0, jb - 2) : jb + 3]
            cand = near[near > 0]
            boat_label = int(np.bincount(cand).argmax()) if cand.size else 0
        return labels, ps, qs, boat_label

    def reach(
        self, frame: CurvilinearFrame, fld: ClearanceField, w: Window, knight: bool = True
    ) -> Reach:
        """The connectivity check of window ``w`` in ``fld`` (:meth:`connectivity`, with the
        knight moves only when the 8 neighbours do not reach near the window's end, and
        only with ``knight``)."""
        for kn in (False, True)[: 1 + knight]:
            labels, ps, qs, lb = self.connectivity(frame, fld, w, kn)
            reach = labels == lb if lb else np.zeros(labels.shape, dtype=bool)
            rows = np.nonzero(reach.any(axis=1))[0]
            p_reach = float(ps[rows.max()]) if rows.size else -math.inf
            if p_reach >= self._min_end(w):
                break
        return Reach(w, fld, reach, ps, qs, lb, p_reach)

    def _min_end(self, w: Window) -> float:
        """How far (p, m) the boat must reach for ``w`` to count as open (not walled)."""
        return w.p_end - max(self.params.window_length_m / 4, 2)

    def _widened(
        self, start: Reach, at: Callable[[float], Reach], through: Callable[[Reach], bool]
    ) -> Reach:
        """``start``, or, while not ``through``, the check ``at`` the width (m) doubled up
        to ``window_width_max_m``: the last one checked."""
        c = start
        while not through(c) and c.width < self.params.window_width_max_m - 1e-9:
            c = at(min(2.0 * c.width, self.params.window_width_max_m))
        return c

    def _root(self, frame: CurvilinearFrame, c: Reach) -> tuple[float, float]:
        """The search root: (p_end, 0), or when that is blocked or walled off from the boat,
        the reachable free cell with the largest p, then the smallest |q|."""
        w, ps, qs = c.window, c.ps, c.qs
        i_end = int(np.clip(np.rint((w.p_end - w.p_min) / self.params.lattice_m), 0, len(ps) - 1))
        j0 = int(np.argmin(np.abs(qs)))
        root_free = bool(c.field.free(frame.to_enu(np.array([w.p_end]), np.zeros(1)))[0])
        if root_free and c.reach[i_end, j0]:
            return (w.p_end, 0.0)
        i = int(np.nonzero(c.reach.any(axis=1))[0].max())
        j = int(np.argmin(np.where(c.reach[i], np.abs(qs), np.inf)))
        return (float(ps[i]), float(qs[j]))

    @staticmethod
    def _cell(c: Reach, p: float, q: float) -> tuple[int, int]:
        """The reachable raster cell nearest (p, q) (m)."""
        cells = np.argwhere(c.reach)
        k = np.argmin(np.hypot(c.ps[cells[:, 0]] - p, c.qs[cells[:, 1]] - q))
        return int(cells[k, 0]), int(cells[k, 1])

    def narrow(self, frame: CurvilinearFrame, c: Reach, boat_xy: np.ndarray) -> np.ndarray:
        """The narrow bottlenecks of ``c`` (n_p × n_q bool; module doc): reachable cells
        whose ``guide.narrow_box_m`` square is less than ``guide.narrow_share`` free (beyond
        the window's edges counted as mirrored, not as blocked) and whose free radius is
        below ``narrow_widen_m``, farther than the clearance plus ``relax_radius_m`` (m)
        from the boat (its own neighbourhood is never closed)."""
        G, step = self.params.guide, self.params.lattice_m
        size = 2 * int(round(G.narrow_box_m / (2 * step))) + 1
        share = ndimage.uniform_filter(c.reach.astype(float), size=size, mode="reflect")
        tight = c.reach & (share < G.narrow_share)
        i, j = np.nonzero(tight)
        xy = frame.to_enu(c.ps[i], c.qs[j])
        far = np.hypot(*(xy - np.asarray(boat_xy, float)).T) > (
            self.clearance + self.collision.relax_radius_m
        )
        tight[i, j] = far & (c.field.free_radius(xy) < self.params.narrow_widen_m)
        return tight

    def wider_way(
        self,
        grid: Grid,
        frame: CurvilinearFrame,
        boat_xy: np.ndarray,
        c: Reach,
        at: Callable[[float], Reach],
    ) -> Reach | None:
        """The check of a window in which the boat gets round the narrow bottlenecks its
        coarse route in ``c`` passes (module doc, "Narrow bottlenecks"): the bottlenecks
        closed, ``c``'s window or one widened (``at`` a width, on ``grid``) until the boat
        reaches as far as in ``c``. None when the route passes none, or there is no such
        way up to ``window_width_max_m``."""
        if self.params.narrow_widen_m <= 0 or c.boat_label == 0:
            return None
        tight = self.narrow(frame, c, boat_xy)
        if not tight.any():
            return None
        route = coarse_route(
            c.reach,
            c.ps,
            c.qs,
            self._cell(c, *c.window.boat),
            self._cell(c, *self._root(frame, c)),
            self.params.lateral_weight,
        )
        ij = np.rint((route - (c.ps[0], c.qs[0])) / self.params.lattice_m).astype(int)
        if not len(route) or not tight[ij[:, 0], ij[:, 1]].any():
            return None

        def closed(o: Reach, tight: np.ndarray | None = None) -> Reach:
            """``o``'s window checked again with its narrow bottlenecks closed."""
            tight = self.narrow(frame, o, boat_xy) if tight is None else tight
            if not tight.any():
                return o
            i, j = np.nonzero(tight)
            shut = plugged(grid, frame.to_enu(o.ps[i], o.qs[j]))
            fld = self.search_field(shut, frame, o.window, boat_xy)
            return self.reach(frame, fld, o.window, knight=False)  # a wide way: 8-connected

        need = c.p_reach - 2.0 * self.params.lattice_m  # as far as through the bottleneck

        def through(o: Reach) -> bool:
            return o.boat_label > 0 and o.p_reach >= need

        wide = self._widened(closed(c, tight), lambda width: closed(at(width)), through)
        return wide if through(wide) else None

    def _guide(self, frame: CurvilinearFrame, c: Reach) -> SamplingGuide | None:
        """The sampling guide from the boat's to the root's raster cell (:mod:`.guide`)."""
        P, fld, w = self.params, c.field, c.window
        return SamplingGuide.build(
            c.reach,
            c.ps,
            c.qs,
            lambda p, q: fld.free_radius(frame.to_enu(p, q)),
            (self._cell(c, *w.boat), self._cell(c, *w.root)),
            P.lateral_weight,
            P.guide,
            P.initial_samples,
            P.seed,
        )

    def plan(
        self,
        grid: Grid | None,
        global_path: np.ndarray | CurvilinearFrame,
        boat_xy: np.ndarray,
        edge_id: int = -1,
        p_hint: float | None = None,
        on_solution: Callable[[Plan], None] | None = None,
        improve_s: float | None = None,
        first_solution_s: float | None = None,
    ) -> Plan:
        """Plan from ``boat_xy`` (ENU m) along ``global_path`` (n×2 ENU or a frame) through
        ``grid`` (None: no map, the global path unchecked). ``on_solution`` is called with
        the first solution and with every better one (the node publishes them)."""
        t0 = time.perf_counter()
        frame = (
            global_path
            if isinstance(global_path, CurvilinearFrame)
            else CurvilinearFrame(global_path)
        )
        stochastic = edge_id >= 0
        w = self.window(frame, boat_xy, stochastic, p_hint)

        def ms() -> float:
            return (time.perf_counter() - t0) * 1e3

        def done(plan: Plan) -> Plan:
            plan.planning_ms, plan.window = ms(), w
            return plan

        rest = frame.resample(w.boat[0], frame.length, self.params.output_step_m)
        if grid is None:
            return done(Plan(True, rest, frame.length - w.boat[0], trivial=True, reason="no map"))
        fld = self.search_field(grid, frame, w, boat_xy)
        ahead = frame.resample(w.p_min + self.params.behind_m, w.p_end, 0.5)
        joined = np.vstack([np.asarray(boat_xy, float)[None], ahead[1:]]) if len(ahead) else ahead
        if fld.path_free(ahead) and fld.path_free(joined[:2]):
            return done(Plan(True, rest, frame.length - w.boat[0], trivial=True))
        if not fld.free(np.asarray(boat_xy, float)[None])[0]:
            return done(Plan(False, np.zeros((0, 2)), math.inf, reason="boat in an obstacle"))

        def at(width: float) -> Reach:
            """The connectivity check of the window ``width`` (m) wide."""
            wider = self.window(frame, boat_xy, stochastic, p_hint, width)
            return self.reach(frame, self.search_field(grid, frame, wider, boat_xy), wider)

        def through(c: Reach) -> bool:
            return c.boat_label > 0 and c.p_reach >= self._min_end(c.window)

        # look wider while no free way crosses the window
        c = self._widened(self.reach(frame, fld, w), at, through)
        w = c.window
        if c.boat_label == 0:
            return done(Plan(False, np.zeros((0, 2)), math.inf, reason="boat boxed in"))
        if not through(c):
            return done(
                Plan(False, np.zeros((0, 2)), math.inf, reason="no free way through the window")
            )
        wide = self.wider_way(grid, frame, boat_xy, c, at)
        if wide is not None:
            c = wide
        root = self._root(frame, c)
        w = replace(c.window, root=root)
        c, fld = replace(c, window=w), c.field
        search = Search(frame, fld, w, self.params, self.collision.unknown_cost)
        tail = (
            frame.resample(w.p_end, frame.length, self.params.output_step_m)[1:]
            if root == (w.p_end, 0.0)
            else np.zeros((0, 2))
        )
        plan = Plan(
            False,
            np.zeros((0, 2)),
            math.inf,
            reason="no solution yet",
            search=search,
            wider_way=wide is not None,
        )
        first_s = self.params.first_solution_s if first_solution_s is None else first_solution_s
        deadline = t0 + first_s
        G = self.params.guide
        guide_at = t0 + G.after_s if G.enabled else math.inf
        while (now := time.perf_counter()) < deadline:
            if search.guide is None and now >= guide_at:
                guide = self._guide(frame, c)
                if guide is not None:
                    search.start_guide(guide)
                guide_at = math.inf
            if search.improve(min(deadline, guide_at) - now):
                break
        if not math.isfinite(search.best_cost):
            plan.reason = f"no path found in {first_s:g} s of search"
            return done(plan)
        plan.first_solution_ms = ms()

        def publish() -> None:
            plan.feasible, plan.reason = True, ""
            plan.points = np.vstack([search.solution_enu(self.params.output_step_m), tail])
            plan.cost = search.best_cost
            plan.improvements += 1
            if on_solution is not None:
                on_solution(done(plan))

        publish()
        end = time.perf_counter() + (self.params.improve_s if improve_s is None else improve_s)
        while (left := end - time.perf_counter()) > 0:
            if search.improve(left):
                publish()
        return done(plan)
