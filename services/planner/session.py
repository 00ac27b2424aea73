"""When to plan and what to publish: the planner service's decisions over time, with the
clock passed in (no Zenoh; ``node`` wires it).

Source: Huang, Dugmag, Barfoot, Shkurti, "Stochastic Planning for ASV Navigation Using
Satellite Images" (ICRA 2023), Sec. "Local Path Tracking and Control" (follow the global
path, veer around obstacles in the occupancy grid, replan as the window slides); the
replanning triggers are this project's (docs/architecture.md, "planner").

A :class:`PlannerSession` holds the current global path (as a
:class:`~.curvilinear.CurvilinearFrame`), the boat's progress along it and the current
plan. A global path of exactly one point is the executor's *hold* (sampling at a target,
paused, done): the session enters hold mode, with no frame and no search, and the path to
publish is that one point (``feasible``, cost 0), which the controller holds station at;
:meth:`PlannerSession.step` then plans nothing until a global path of two or more points
ends the hold. A global path the planner cannot use (no point at all, every point the
same) raises ``ValueError`` in :meth:`PlannerSession.set_global_path` and changes nothing:
the previous path or hold stands. :meth:`PlannerSession.step` is called at the planning
rate with the newest inputs and, unless holding, plans when

* the global path changed (another ``action_id`` or other points),
* ``planner/replan`` was asked (the controller's evasive manoeuvre, the executor),
* newly occupied cells cut the current path inside the window ahead (checked on every new
  grid at the planner's clearance),
* the boat came within ``slide_margin_m`` of the end of the searched window (the window
  slides; a plan that is the global path itself needs no sliding),
* the current plan veers but the global path in the window became free (back on it), or
* the last attempt found no path (retried every step).

**A cut path is cut short first.** When new occupied cells cut the current path, the part
of it before the cut (ending ``cut_stop_m``, 2 m, short of the first blocked point; the
boat's position alone, a hold, when less is left) is published at once, before the
search: the controller brakes to its end instead of following the old path into the
obstacle while BIT* searches (up to ``retry_max_factor`` × 1 clock s after failed ones).

**Longer searches after failed ones.** A search that runs out of its first-solution time
(BIT* found nothing: not a boxed-in boat or a walled window, which no time would change)
doubles the next search's time, up to ``retry_max_factor`` times the first (1 clock s →
2 → 4), until a search finds a path or the global path changes — but only while the boat
has no path to follow (none, infeasible, or a cut path's prefix): a search blocks the
checks of new grids, and a boat moving along a path must not go unchecked longer. Why:
on a rock line with only a narrow opening and a way round 35 m to the side (campaign
rock-garden-01007, -01009, -01011, -01019) BIT*'s first solution takes 0.1-2.3 s of wall
time on an idle machine (median about 0.5 s), and every retry at a 0.5 s wall budget
(1 clock s at 2x) started afresh: 22-30 searches in a row found nothing and the boat
stalled in front of the line for 180 s. While searching, the controller holds.
Off by default (``retry_max_factor`` 1): with 4 (ab0fa32) 5 of the first 14 garden seeds
passed (11 of 20 without it on 955f9c6); the traps became collisions — the paths the
longer searches find are the narrow corridors through openings bounded by submerged rocks
that BIT* is slow to find, and the hull clipped those rocks (rock-garden-01007, -01011).

Since OMPL's BITstar cannot keep its tree across a moved goal (see
:mod:`.lateral_bitstar`), each of these is a new search; a path that is still free is kept
as it is. Every search decides afresh whether to take the wider way round a narrow
bottleneck (:mod:`.lateral_bitstar`, "Narrow bottlenecks"), so successive replans near a
narrow opening with a wide one in reach keep choosing the wide one; the ``wider_way``
counter counts the plans that did. While no collision-free path exists, nothing is published for
``infeasible_after_s`` (clock s; the controller holds on a stale path after 1 s anyway),
then a path with ``feasible = false`` is, on every step, until a path is found.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from services.planner.collision import ClearanceField, Grid
from services.planner.curvilinear import CurvilinearFrame
from services.planner.lateral_bitstar import LateralPlanner, Plan


@dataclass(frozen=True)
class GlobalPathIn:
    """The executor's current action: ``points`` n×2 ENU m; ``edge_id`` ≥ 0 while
    attempting a stochastic edge."""

    action_id: str
    points: np.ndarray
    edge_id: int = -1

    def same_as(self, other: GlobalPathIn | None) -> bool:
        return (
            other is not None
            and other.action_id == self.action_id
            and other.edge_id == self.edge_id
            and other.points.shape == self.points.shape
            and bool(np.allclose(other.points, self.points, atol=1e-6))
        )


@dataclass(frozen=True)
class PathOut:
    """What to publish on ``planner/local_path``: points n×2 ENU, feasible, cost."""

    points: np.ndarray
    feasible: bool
    cost: float


@dataclass
class StepResult:
    """The outcome of one step: ``status`` ok/degraded with ``message``; ``planned`` the
    reason a plan ran ("" when none); ``plan`` the plan that ran."""

    status: str
    message: str
    planned: str = ""
    plan: Plan | None = None


def polyline_length(xy: np.ndarray) -> np.ndarray:
    """Cumulative ENU length (m) along the polyline ``xy`` (n×2)."""
    if len(xy) == 0:
        return np.zeros(0)
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])


class PlannerSession:
    """The planner service's state over time (module doc)."""

    def __init__(
        self,
        planner: LateralPlanner,
        infeasible_after_s: float = 1.0,
        slide_margin_m: float = 10.0,
        retry_max_factor: float = 1.0,
        cut_stop_m: float = 2.0,
    ) -> None:
        if retry_max_factor < 1:
            raise ValueError("retry_max_factor must be >= 1")
        if cut_stop_m < 0:
            raise ValueError("cut_stop_m must be >= 0")
        self.cut_stop_m = float(cut_stop_m)
        self.planner = planner
        self.infeasible_after_s = float(infeasible_after_s)
        self.slide_margin_m = float(slide_margin_m)
        self.retry_max_factor = float(retry_max_factor)
        self.failed_searches = 0
        """Searches in a row that found no path in their time (module doc)."""
        self.cut: PathOut | None = None
        """The prefix of a cut path published while it is replanned (module doc)."""
        self._prefix = np.zeros((0, 2))
        """The free prefix :meth:`reason_to_plan` found when it saw the path cut."""
        self.global_path: GlobalPathIn | None = None
        self.frame: CurvilinearFrame | None = None
        self.progress: float | None = None
        self.plan: Plan | None = None
        self.current: PathOut | None = None
        """The path to publish now (None: nothing)."""
        self.infeasible_since: float | None = None
        self.infeasible_reason = ""
        self.hold: np.ndarray | None = None
        """The point (ENU m, shape (2,)) held while the global path is one point (None:
        not holding)."""
        self._grid_checked: int = -1
        self._rejected: GlobalPathIn | None = None
        self.counters: dict[str, int] = {}

    def _count(self, key: str) -> None:
        self.counters[key] = self.counters.get(key, 0) + 1

    @property
    def holding(self) -> bool:
        """True in hold mode (the global path is one point)."""
        return self.hold is not None

    def set_global_path(self, gp: GlobalPathIn) -> bool:
        """Take a new global path; True when it differs from the current one. One point:
        hold there (the path to publish is that point); two or more: follow it (planned
        at the next :meth:`step`). ``ValueError`` for a path that cannot be used (no
        point, no two distinct points, not finite), which leaves everything as it was and
        is not raised again for the same path."""
        if gp.same_as(self.global_path) or gp.same_as(self._rejected):
            return False
        pts = np.asarray(gp.points, float)
        try:
            if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) == 0:
                raise ValueError("a global path needs at least one ENU point (n×2)")
            if len(pts) == 1:
                if not np.isfinite(pts).all():
                    raise ValueError("a hold point must be finite ENU metres")
                frame = None
            else:
                frame = CurvilinearFrame(pts)
        except ValueError:
            self._rejected = gp
            raise
        self._rejected = None
        self.global_path = gp
        self.frame = frame
        self.progress = None
        self.plan = None
        self.failed_searches = 0
        if frame is None:
            self.hold = pts[0].copy()
            self.current = PathOut(pts[:1].copy(), True, 0.0)
            self.infeasible_since = None  # holding is not waiting for a path
            self.counters["no_path_ms"] = 0
            self._count("holds")
        else:
            self.hold = None
            self.current = None
        return True

    def _window_ahead(self, xy: np.ndarray, boat: np.ndarray) -> np.ndarray:
        """The part of polyline ``xy`` from its point nearest the boat to one window length
        further (m of length along it)."""
        if len(xy) < 2:
            return xy
        i = int(np.argmin(np.hypot(*(xy - boat).T)))
        s = polyline_length(xy[i:])
        keep = s <= self.planner.params.window_length_m
        return xy[i:][keep] if keep.sum() >= 2 else xy[i : i + 2]

    def _field(self, grid: Grid, xy: np.ndarray, boat: np.ndarray) -> ClearanceField:
        pad = self.planner.clearance + 1.0
        box = (*(xy.min(axis=0) - pad), *(xy.max(axis=0) + pad))
        fld = ClearanceField(grid, self.planner.clearance, self.planner.collision, box)  # type: ignore[arg-type]
        fld.relax_near(float(boat[0]), float(boat[1]), self.planner.collision.relax_radius_m)
        return fld

    def _free(self, grid: Grid, xy: np.ndarray, boat: np.ndarray) -> bool:
        if len(xy) < 2:
            return True
        return self._field(grid, xy, boat).path_free(xy)

    def free_prefix(self, grid: Grid, xy: np.ndarray, boat: np.ndarray) -> np.ndarray:
        """The part of the path ``xy`` (n×2 ENU m, from the boat on) that is free in
        ``grid``, ending ``cut_stop_m`` short of its first blocked point; the boat's own
        position alone (a hold) when less than that is left. The path the controller
        follows (and brakes to the end of) while a cut path is replanned (module doc)."""
        boat = np.asarray(boat, float)
        if len(xy) < 2:
            return boat[None].copy()
        fld = self._field(grid, xy, boat)
        dense = fld.densify(xy)
        blocked = ~fld.free(dense)
        if not blocked.any():
            return xy
        s = polyline_length(dense)
        stop = s[int(np.argmax(blocked))] - self.cut_stop_m
        if stop <= 0.5:
            return boat[None].copy()
        keep = dense[s <= stop]
        return keep if len(keep) >= 2 else boat[None].copy()

    def search_factor(self) -> float:
        """How many times the first search's time the next search gets (module doc): 1
        while the boat has a path to follow (a search blocks the checks of new grids)."""
        cur = self.current
        if cur is not None and cur.feasible and cur is not self.cut and len(cur.points) > 1:
            return 1.0
        return min(2.0 ** min(self.failed_searches, 30), self.retry_max_factor)

    def reason_to_plan(
        self, boat: np.ndarray, grid: Grid | None, grid_seq: int, replan: str | None
    ) -> str:
        """Why a plan should run now ("" when the current path stands)."""
        plan = self.plan
        if plan is None:
            return "new global path"
        if replan:
            return f"requested: {replan}"
        if not plan.feasible:
            return "retry: no path yet"
        if grid is None or grid_seq == self._grid_checked:
            return ""
        self._grid_checked = grid_seq
        if self.current is not None:
            ahead = self._window_ahead(self.current.points, boat)
            if len(ahead) >= 2:
                prefix = self.free_prefix(grid, ahead, boat)
                if prefix is not ahead:  # the free part only: cut
                    self._prefix = prefix
                    return "path cut by new obstacles"
        if plan.trivial or plan.window is None:
            return ""
        if self.progress is not None and self.progress > plan.window.p_end - self.slide_margin_m:
            if plan.window.p_end < self.frame.length - 1e-6:  # type: ignore[union-attr]
                return "window slid"
        assert self.frame is not None and self.progress is not None
        ahead = self.frame.resample(
            self.progress, self.progress + self.planner.params.window_length_m, 0.5
        )
        if self._free(grid, ahead, boat):
            return "global path free again"
        return ""

    def step(
        self,
        now: float,
        boat_xy: np.ndarray | None,
        grid: Grid | None,
        grid_seq: int = 0,
        replan: str | None = None,
        on_solution: Callable[[PathOut], None] | None = None,
        first_solution_s: float | None = None,
    ) -> StepResult:
        """One planning step at clock time ``now`` (s) with the newest boat position
        (ENU m), grid (``grid_seq`` numbers grids so that each is checked once) and
        replan request; ``on_solution`` receives each new path as soon as it exists.
        Holding (a one-point global path), nothing is planned: the hold point stands."""
        if self.hold is not None:
            x, y = self.hold
            return StepResult("ok", f"holding station at ({x:.1f}, {y:.1f}): the executor's hold")
        if self.global_path is None or self.frame is None:
            self.current = None
            return StepResult("ok", "idle: no global path")
        if boat_xy is None:
            return StepResult("degraded", "no odometry")
        boat = np.asarray(boat_xy, float)
        p, _q = self.frame.from_enu(boat, self.progress)
        self.progress = float(p)
        why = self.reason_to_plan(boat, grid, grid_seq, replan)
        if not why:
            return self._result(now, grid)
        self._count("plans")
        if why.startswith("requested"):
            self._count("replans_requested")
        elif why == "path cut by new obstacles":
            self._count("path_cut")
            prefix = self._prefix
            self.current = self.cut = PathOut(prefix, True, float(polyline_length(prefix)[-1]))
            if on_solution is not None:
                on_solution(self.cut)
        elif why == "window slid":
            self._count("window_slides")

        if first_solution_s is None:
            first_solution_s = self.planner.params.first_solution_s
        factor = self.search_factor()
        if factor > 1:
            self._count("longer_searches")
        first_solution_s *= factor

        def solved(pl: Plan) -> None:
            out = PathOut(pl.points.copy(), True, float(pl.cost))
            self.current = out
            if on_solution is not None:
                on_solution(out)

        plan = self.planner.plan(
            grid,
            self.frame,
            boat,
            edge_id=self.global_path.edge_id,
            p_hint=self.progress,
            on_solution=solved,
            first_solution_s=first_solution_s,
        )
        self._grid_checked = grid_seq
        timed_out = not plan.feasible and plan.search is not None
        self.failed_searches = self.failed_searches + 1 if timed_out else 0
        if plan.feasible:
            self.plan = plan
            self.infeasible_since = None
            self.counters["no_path_ms"] = 0
            self._count("trivial" if plan.trivial else "searches")
            if plan.wider_way:
                self._count("wider_way")
            if plan.trivial:
                solved(plan)
        else:
            self._count("no_path")
            still_ok = (
                self.current is not self.cut  # a cut path's prefix is no way on
                and self.plan is not None
                and self.plan.feasible
                and self.current is not None
                and grid is not None
                and self._free(grid, self._window_ahead(self.current.points, boat), boat)
            )
            if not still_ok:
                if self.infeasible_since is None:
                    self.counters["no_path_ms"] = 0
                self.plan = plan
                # the prefix is braked along until infeasible_after_s, then feasible = false
                self.current = self.cut if self.current is self.cut else None
                if self.infeasible_since is None:
                    self.infeasible_since = now
                self.infeasible_reason = plan.reason
        res = self._result(now, grid)
        res.planned, res.plan = why, plan
        return res

    def _result(self, now: float, grid: Grid | None) -> StepResult:
        if self.infeasible_since is not None:
            waited = now - self.infeasible_since
            self.counters["no_path_ms"] = int(round(1e3 * waited))
            if waited >= self.infeasible_after_s:
                self.current = PathOut(np.zeros((0, 2)), False, math.inf)
            # a stable message (the duration is the no_path_ms counter): logged once
            return StepResult("degraded", f"no collision-free path: {self.infeasible_reason}")
        plan = self.plan
        if grid is None:
            return StepResult("degraded", "no map: following the global path unchecked")
        if plan is not None and plan.trivial:
            return StepResult("ok", "on the global path (no obstacle in the window)")
        return StepResult("ok", "veering around obstacles")

    def publishable(self) -> PathOut | None:
        """The path to (re)publish now, or None."""
        return self.current
