"""The wider way round a narrow bottleneck (services/planner/lateral_bitstar.py, module doc
"Narrow bottlenecks"), from campaign mission rock-garden-01019: a line of rocks across the
path with a 4.7 m opening 5 m off it and a 9.4 m one 36 m to the other side. The narrow
opening is connected, so the walled-window widening never started; BIT* ran out of its
0.5 s on 9 replans and the boat stalled 180 s in the narrow opening's mouth."""

from __future__ import annotations

import numpy as np
import pytest
from support.planner_grids import GridBuilder, densify, distance_to_occupied
from support.rock_line import CLEARANCE, LINE_P, NARROW, PATH, WIDE, rock_line

from services.planner.collision import CollisionParams, Grid
from services.planner.curvilinear import CurvilinearFrame
from services.planner.lateral_bitstar import LateralPlanner, PlannerParams, plugged
from services.planner.session import GlobalPathIn, PlannerSession

FIRST_S = 8.0  # for the searches whose speed is not what is tested (a loaded machine)


def planner(**kw) -> LateralPlanner:  # noqa: ANN003
    """The planner with the wider-way rule on (0.3 m; off by default) unless ``kw`` says."""
    return LateralPlanner(
        PlannerParams(**{"narrow_widen_m": 0.3, **kw}), CollisionParams(), CLEARANCE
    )


def assert_clear(grid: Grid, points: np.ndarray) -> None:
    d = distance_to_occupied(grid, densify(points, 0.05))
    assert d.min() >= CLEARANCE - 1e-6, f"path within {d.min():.3f} m of an occupied cell"


def q_at_line(points: np.ndarray) -> np.ndarray:
    """The path's q (m) where it crosses the line (its points within 1 m of it)."""
    pts = densify(points, 0.05)
    return pts[np.abs(pts[:, 0] - LINE_P) < 1.0, 1]


def test_the_narrow_opening_leaves_a_corridor_of_a_few_decimetres() -> None:
    # the geometry the other tests rely on, measured on the grid's exact squares: across
    # the line's middle, where the boat's centre keeps the clearance
    g = rock_line()
    q = np.arange(-60.0, 60.0, 0.01)
    ok = distance_to_occupied(g, np.column_stack([np.full_like(q, LINE_P), q])) >= CLEARANCE
    narrow = ok & (q > NARROW[0]) & (q < NARROW[1])
    wide = ok & (q > WIDE[0]) & (q < WIDE[1])
    assert 0.1 < 0.01 * narrow.sum() < 0.8  # open, but a few decimetres
    assert 0.01 * wide.sum() > 4.0
    assert 0.01 * ok.sum() == pytest.approx(0.01 * (narrow.sum() + wide.sum()))  # no other


@pytest.mark.parametrize(
    "boat", [(0.0, 0.0), (29.0, -5.2)], ids=["from the edge's start", "in the narrow mouth"]
)
def test_rock_garden_01019_goes_round_by_the_wide_opening(boat: tuple[float, float]) -> None:
    g = rock_line()
    # the rule on, with a budget a loaded machine meets
    # (which way it takes is the point here, not how fast: bench/planner.py times it)
    plan = planner().plan(g, PATH, np.array(boat), first_solution_s=FIRST_S)
    assert plan.feasible, plan.reason
    q = q_at_line(plan.points)
    assert len(q) and ((q > WIDE[0]) & (q < WIDE[1])).all(), f"crossed the line at {q}"
    assert_clear(g, plan.points)
    assert plan.wider_way and plan.window is not None and plan.window.q_max >= WIDE[1]


def test_without_the_rule_the_narrow_opening_is_searched() -> None:
    # narrow_widen_m = 0: as before the rule, BIT* threads the narrow corridor (given time)
    g = rock_line()
    plan = planner(narrow_widen_m=0.0).plan(g, PATH, np.zeros(2), first_solution_s=FIRST_S)
    assert plan.feasible and not plan.wider_way
    q = q_at_line(plan.points)
    assert len(q) and ((q > NARROW[0]) & (q < NARROW[1])).all()


def test_a_narrow_opening_with_no_way_round_is_still_searched() -> None:
    g = rock_line(wide_open=False)
    plan = planner().plan(g, PATH, np.zeros(2), first_solution_s=FIRST_S)
    assert plan.feasible, plan.reason
    assert not plan.wider_way
    q = q_at_line(plan.points)
    assert len(q) and ((q > NARROW[0]) & (q < NARROW[1])).all()
    assert_clear(g, plan.points)
    assert plan.window is not None and plan.window.q_max - plan.window.q_min == 30.0


def test_no_narrow_bottleneck_no_change() -> None:
    # a rock on the path: no bottleneck on the route, nothing closed, the 30 m window
    g = GridBuilder().disc(15.0, 0.0, 1.0).grid()
    pl = planner()
    frame = CurvilinearFrame(PATH)
    boat = np.zeros(2)
    w = pl.window(frame, boat, False, None)
    c = pl.reach(frame, pl.search_field(g, frame, w, boat), w)
    assert not pl.narrow(frame, c, boat).any()
    assert pl.wider_way(g, frame, boat, c, lambda width: pytest.fail("widened")) is None
    plan = pl.plan(g, PATH, boat, first_solution_s=FIRST_S)
    assert plan.feasible and not plan.wider_way
    assert plan.window is not None and plan.window.q_max - plan.window.q_min == 30.0


def test_the_session_counts_the_plans_that_took_the_wider_way() -> None:
    session = PlannerSession(planner())
    session.set_global_path(GlobalPathIn("0->3", PATH))
    res = session.step(100.0, np.zeros(2), rock_line(), grid_seq=1)
    assert res.plan is not None and res.plan.feasible and res.plan.wider_way
    assert session.counters["wider_way"] == 1 and session.counters["searches"] == 1
    out = session.publishable()
    assert out is not None and out.feasible
    q = q_at_line(out.points)
    assert len(q) and ((q > WIDE[0]) & (q < WIDE[1])).all()


def test_plugged_closes_cells_and_grows_the_grid_with_unknown_cells() -> None:
    g = Grid(0.0, 0.0, 0.5, np.zeros((4, 4), dtype=np.uint8))  # x, y in [0, 2] m
    out = plugged(g, np.array([[0.6, 0.6], [-0.7, 2.2]]))  # the second beyond the grid
    assert (out.origin_x, out.origin_y, out.prob.shape) == (-1.0, 0.0, (5, 6))
    assert out.prob[1, 3] == 255 and out.prob[4, 0] == 255  # row = y, column = x
    grown = np.ones(out.prob.shape, dtype=bool)
    grown[:4, 2:] = False
    assert (out.prob[grown] == 128).sum() == grown.sum() - 1  # unknown, but for the plug
    assert (out.prob[:4, 2:] == 255).sum() == 1
    assert not g.prob.any()  # the input grid is left as it was


def test_narrow_widen_m_comes_from_the_planner_table_and_a_negative_one_is_refused() -> None:
    from common.config import ConfigError, from_dict
    from services.planner.node import PlannerConfig

    cfg = from_dict(PlannerConfig, {"planner": {"narrow_widen_m": 0.2}})
    assert cfg.planner.narrow_widen_m == 0.2
    assert from_dict(PlannerConfig, {}).planner.narrow_widen_m == PlannerParams().narrow_widen_m
    with pytest.raises((ConfigError, ValueError), match="narrow_widen_m"):
        from_dict(PlannerConfig, {"planner": {"narrow_widen_m": -0.1}})
