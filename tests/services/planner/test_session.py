"""PlannerSession (services/planner/session.py) directly, clock passed in: the explicit
hold (a one-point global path) and leaving it for a path to follow again."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from support.planner_grids import GridBuilder, densify, distance_to_occupied
from support.rock_line import PATH, rock_line

from services.planner.collision import CollisionParams
from services.planner.lateral_bitstar import LateralPlanner, Plan, PlannerParams
from services.planner.session import GlobalPathIn, PathOut, PlannerSession

CLEARANCE = 0.99
ROCK = GridBuilder().disc(15.0, 0.0, 1.0).grid()  # on the straight path east: a search
EAST = np.column_stack([np.linspace(0, 60, 61), np.zeros(61)])
BOAT = np.array([0.0, 0.0])
FREE = GridBuilder().grid()


class SpyPlanner(LateralPlanner):
    """The real planner, counting its ``plan`` calls."""

    def __init__(self) -> None:
        super().__init__(PlannerParams(improve_s=0.1), CollisionParams(), CLEARANCE)
        self.calls = 0

    def plan(self, *a: Any, **kw: Any):  # noqa: ANN201
        self.calls += 1
        return super().plan(*a, **kw)


@pytest.fixture
def session() -> PlannerSession:
    return PlannerSession(SpyPlanner())


def test_one_point_is_a_hold_at_that_point_without_a_search(session: PlannerSession) -> None:
    spy: SpyPlanner = session.planner  # type: ignore[assignment]
    assert session.set_global_path(GlobalPathIn("sample t3", np.array([[12.5, -3.0]])))
    assert session.holding and session.frame is None
    out = session.publishable()
    assert out is not None and out.feasible and out.cost == 0.0
    assert out.points.shape == (1, 2) and np.array_equal(out.points, [[12.5, -3.0]])
    # Steps plan nothing, with a map that would make a path search, and a replan request.
    for k, replan in enumerate([None, "stuck", None]):
        res = session.step(100.0 + 0.2 * k, BOAT, ROCK, grid_seq=k + 1, replan=replan)
        assert (res.status, res.planned, res.plan) == ("ok", "", None)
        assert res.message == "holding station at (12.5, -3.0): the executor's hold"
        assert session.publishable() is out
    assert spy.calls == 0 and "plans" not in session.counters
    assert session.counters["holds"] == 1
    # The executor republishes the same hold: not a new one.
    assert not session.set_global_path(GlobalPathIn("sample t3", np.array([[12.5, -3.0]])))
    assert session.counters["holds"] == 1
    # Holding needs no odometry either: the point is where to be, not where the boat is.
    assert session.step(101.0, None, ROCK).status == "ok"


def test_a_two_point_path_after_a_hold_is_planned_again(session: PlannerSession) -> None:
    spy: SpyPlanner = session.planner  # type: ignore[assignment]
    session.set_global_path(GlobalPathIn("sample t3", np.array([[0.0, 0.0]])))
    session.step(100.0, BOAT, ROCK, grid_seq=1)
    assert session.set_global_path(GlobalPathIn("t3->t4", EAST))
    assert not session.holding and session.frame is not None
    assert session.publishable() is None  # the hold is gone until the plan has a path
    res = session.step(100.2, BOAT, ROCK, grid_seq=1)
    assert res.planned == "new global path" and res.plan is not None and res.plan.feasible
    assert spy.calls == 1 and session.counters["searches"] == 1
    out = session.publishable()
    assert out is not None and out.feasible and len(out.points) > 2
    assert distance_to_occupied(ROCK, densify(out.points)).min() >= CLEARANCE - 1e-6
    assert res.message == "veering around obstacles"
    # And back to a hold at another point: a second hold, no more searching.
    assert session.set_global_path(GlobalPathIn("sample t4", np.array([[60.0, 0.0]])))
    session.step(100.4, BOAT, ROCK, grid_seq=2)
    assert spy.calls == 1 and session.counters["holds"] == 2
    assert np.array_equal(session.publishable().points, [[60.0, 0.0]])  # type: ignore[union-attr]


@pytest.mark.parametrize(
    "points", [np.zeros((0, 2)), np.array([[1.0, 1.0], [1.0, 1.0]])], ids=["none", "repeated"]
)
def test_an_unusable_path_changes_nothing_and_is_refused_once(
    session: PlannerSession, points: np.ndarray
) -> None:
    session.set_global_path(GlobalPathIn("hold", np.array([[5.0, 5.0]])))
    with pytest.raises(ValueError):
        session.set_global_path(GlobalPathIn("bad", points))
    assert session.holding and np.array_equal(session.publishable().points, [[5.0, 5.0]])  # type: ignore[union-attr]
    assert not session.set_global_path(GlobalPathIn("bad", points))  # the same again: ignored
    assert session.counters["holds"] == 1


class ScriptedPlanner(LateralPlanner):
    """The real planner's class with ``plan`` scripted: it records the first-solution time
    each search is given and answers with the next scripted outcome ("timeout": BIT* found
    nothing in its time; "boxed": no search could help; "path": a path)."""

    def __init__(self, outcomes: list[str]) -> None:
        super().__init__(PlannerParams(), CollisionParams(), CLEARANCE)
        self.outcomes = list(outcomes)
        self.budgets: list[float] = []

    def plan(self, grid: Any, frame: Any, boat_xy: Any, **kw: Any) -> Plan:  # noqa: ANN401
        self.budgets.append(kw["first_solution_s"])
        what = self.outcomes.pop(0)
        if what == "path":
            return Plan(True, np.array([boat_xy, [60.0, 0.0]]), 60.0)
        search = object() if what == "timeout" else None  # a search ran, or none did
        return Plan(False, np.zeros((0, 2)), math.inf, reason=what, search=search)  # type: ignore[arg-type]


def budgets(outcomes: list[str], retry_max_factor: float = 4.0, new_path_at: int = -1) -> list:
    """The first-solution times the searches of ``outcomes`` are given (0.5 s first)."""
    planner = ScriptedPlanner(outcomes)
    session = PlannerSession(planner, retry_max_factor=retry_max_factor)
    session.set_global_path(GlobalPathIn("0->1", EAST))
    for k in range(len(outcomes)):
        if k == new_path_at:
            session.set_global_path(GlobalPathIn("1->2", EAST[::-1].copy()))
        session.step(100.0 + 0.2 * k, BOAT, ROCK, grid_seq=1, replan="again", first_solution_s=0.5)
    return planner.budgets


def test_each_search_that_found_nothing_doubles_the_next_ones_time_up_to_the_cap() -> None:
    assert budgets(["timeout"] * 5 + ["path", "timeout"]) == [0.5, 1.0, 2.0, 2.0, 2.0, 2.0, 0.5]
    assert budgets(["timeout"] * 3, retry_max_factor=1.0) == [0.5, 0.5, 0.5]  # off
    assert PlannerSession(ScriptedPlanner([])).retry_max_factor == 1.0  # off by default


def test_no_longer_search_while_the_boat_has_a_path_to_follow() -> None:
    # a replan whose search fails leaves the current (free) path: the boat moves on it, so
    # the next search is not made longer (it would leave new grids unchecked for longer)
    planner = ScriptedPlanner(["timeout"] * 3)
    session = PlannerSession(planner, retry_max_factor=4.0)
    session.set_global_path(GlobalPathIn("0->1", EAST))
    session.plan = Plan(True, EAST.copy(), 60.0)
    session.current = PathOut(EAST.copy(), True, 60.0)
    for k in range(3):
        session.step(100.0 + 0.2 * k, BOAT, FREE, grid_seq=1, replan="again", first_solution_s=0.5)
    assert planner.budgets == [0.5, 0.5, 0.5] and session.failed_searches == 3
    assert session.publishable() is session.current and session.current.feasible


def test_no_longer_search_where_time_cannot_help_or_for_a_new_global_path() -> None:
    # a boxed-in boat (no search ran) resets the doubling; so does another global path
    assert budgets(["timeout", "timeout", "boxed", "timeout"]) == [0.5, 1.0, 2.0, 0.5]
    assert budgets(["timeout", "timeout", "timeout"], new_path_at=2) == [0.5, 1.0, 0.5]


def test_a_cap_below_one_is_refused_and_the_node_takes_it_from_its_config() -> None:
    from common.config import ConfigError, from_dict
    from services.planner.node import PlannerConfig

    with pytest.raises(ValueError, match="retry_max_factor"):
        PlannerSession(ScriptedPlanner([]), retry_max_factor=0.5)
    with pytest.raises((ConfigError, ValueError), match="retry_max_factor"):
        from_dict(PlannerConfig, {"retry_max_factor": 0.5})
    assert from_dict(PlannerConfig, {"retry_max_factor": 8}).retry_max_factor == 8.0


def test_rock_garden_01019_a_too_short_search_gets_longer_until_it_finds_the_way() -> None:
    # The line of campaign rock-garden-01019 (tests/support/rock_line.py) with
    # its wide opening shut: only the narrow one (a corridor of a few decimetres) is left,
    # where BIT*'s first solution takes 0.1-2.3 s of wall time here. A first budget of
    # 0.02 s is too short on any machine; doubling (cap 2**10: up to 20 s, a loaded
    # machine's margin) finds the way, where retries at 0.02 s each never do.
    def run(cap: float) -> tuple[bool, PlannerSession]:
        planner = LateralPlanner(PlannerParams(improve_s=0.0), CollisionParams(), 0.49 + 0.5)
        session = PlannerSession(planner, retry_max_factor=cap)
        session.set_global_path(GlobalPathIn("0->3", PATH))
        grid = rock_line(wide_open=False)
        for k in range(12):
            res = session.step(100.0 + k, np.array([28.0, 0.0]), grid, 1, first_solution_s=0.02)
            if res.plan is not None and res.plan.feasible:
                return True, session
        return False, session

    found, session = run(2.0**10)
    assert found and session.counters["longer_searches"] >= 1
    out = session.publishable()
    assert out is not None and out.feasible
    found_flat, flat = run(1.0)
    assert not found_flat and flat.counters["no_path"] == 12
    assert "longer_searches" not in flat.counters


def cut_session(planner: LateralPlanner) -> tuple[PlannerSession, list]:
    """A session on the clear EAST path (the global path itself published), and the list
    the paths it publishes from then on go to."""
    session = PlannerSession(planner)
    session.set_global_path(GlobalPathIn("0->1", EAST))
    session.step(100.0, BOAT, FREE, grid_seq=1)
    assert session.plan is not None and session.plan.trivial
    return session, []


def test_a_cut_path_is_cut_short_before_the_cut_then_replanned() -> None:
    session, out = cut_session(SpyPlanner())
    res = session.step(100.2, BOAT, ROCK, grid_seq=2, on_solution=out.append)
    assert res.planned == "path cut by new obstacles" and res.plan is not None
    assert res.plan.feasible and len(out) >= 2
    prefix = out[0].points
    # on the old path (y = 0), from the boat, free, ending 2 m before the first blocked point
    assert np.allclose(prefix[:, 1], 0.0) and np.allclose(prefix[0], BOAT)
    blocked_at = 15.0 - 1.0 - CLEARANCE  # the rock's disc (r 1 m at x 15) + the clearance
    assert blocked_at - 2.0 - 0.5 <= prefix[-1, 0] <= blocked_at - 2.0 + 0.3
    assert distance_to_occupied(ROCK, densify(prefix)).min() >= CLEARANCE
    assert session.publishable() is out[-1] and out[-1].points[-1, 0] == pytest.approx(60.0)


def test_a_cut_close_ahead_is_a_hold_where_the_boat_is() -> None:
    session, out = cut_session(SpyPlanner())
    near = GridBuilder().disc(3.5, 0.0, 1.0).grid()  # blocked from 1.5 m: less than 2 m left
    session.step(100.2, BOAT, near, grid_seq=2, on_solution=out.append)
    assert out[0].points.shape == (1, 2) and np.allclose(out[0].points, BOAT)


def test_a_cut_path_without_a_new_one_is_braked_along_then_infeasible() -> None:
    planner = ScriptedPlanner(["timeout", "timeout", "timeout"])
    session = PlannerSession(planner)
    session.set_global_path(GlobalPathIn("0->1", EAST))
    session.plan = Plan(True, EAST.copy(), 60.0, trivial=True)  # following the global path
    session.current = PathOut(EAST.copy(), True, 60.0)
    session._grid_checked = 1
    out: list = []
    res = session.step(100.0, BOAT, ROCK, grid_seq=2, on_solution=out.append)
    assert res.planned == "path cut by new obstacles" and res.status == "degraded"
    assert session.publishable() is out[0] and out[0].feasible  # the prefix, still published
    assert session.step(100.5, BOAT, ROCK, grid_seq=2).planned == "retry: no path yet"
    assert session.publishable() is out[0]
    session.step(101.1, BOAT, ROCK, grid_seq=2)  # 1 clock s without a path
    now = session.publishable()
    assert now is not None and not now.feasible and len(now.points) == 0
