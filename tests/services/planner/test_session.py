"""PlannerSession (services/planner/session.py) directly, clock passed in: the explicit
hold (a one-point global path) and leaving it for a path to follow again."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from support.planner_grids import GridBuilder, densify, distance_to_occupied

from services.planner.collision import CollisionParams
from services.planner.lateral_bitstar import LateralPlanner, PlannerParams
from services.planner.session import GlobalPathIn, PlannerSession

CLEARANCE = 0.99
ROCK = GridBuilder().disc(15.0, 0.0, 1.0).grid()  # on the straight path east: a search
EAST = np.column_stack([np.linspace(0, 60, 61), np.zeros(61)])
BOAT = np.array([0.0, 0.0])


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
