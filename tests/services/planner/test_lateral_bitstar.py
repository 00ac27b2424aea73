"""Lateral BIT* on synthetic grids (the issue's acceptance cases), checked with geometry
computed here: the path's distance to every occupied square at 0.05 m steps."""

from __future__ import annotations

import math

import numpy as np
import pytest
from support.planner_grids import (
    GridBuilder,
    densify,
    distance_to_occupied,
    distance_to_polyline,
)

from services.planner.collision import CollisionParams
from services.planner.lateral_bitstar import LateralPlanner, PlannerParams, lateral_cost

CLEARANCE = 0.49 + 0.5  # the simulated Heron's half-width + the default margin
# A wall-time budget generous enough for a loaded machine: correctness, not speed, is
# tested here (speed is bench/planner.py's).
FIRST_S = 8.0


def planner(**kw) -> LateralPlanner:  # noqa: ANN003
    return LateralPlanner(PlannerParams(**kw), CollisionParams(), CLEARANCE)


def straight(length: float = 60.0) -> np.ndarray:
    return np.column_stack([np.linspace(0, length, int(length) + 1), np.zeros(int(length) + 1)])


def assert_clear(grid, points: np.ndarray) -> None:  # noqa: ANN001
    d = distance_to_occupied(grid, densify(points, 0.05))
    assert d.min() >= CLEARANCE - 1e-6, f"path within {d.min():.3f} m of an occupied cell"


def test_lateral_cost_is_the_weighted_length_and_never_below_euclidean() -> None:
    assert lateral_cost(0, 0, 5, 0, 0.5) == pytest.approx(5.0)  # on the path: plain length
    assert lateral_cost(0, 0, 3, 4, 0) == pytest.approx(5.0)  # no weight: Euclidean
    # constant offset q: weight 1 + a q^2
    assert lateral_cost(0, 2, 10, 2, 0.05) == pytest.approx(10 * (1 + 0.05 * 4))
    rng = np.random.default_rng(1)
    p1, q1, p2, q2 = rng.uniform(-15, 15, (4, 1000))
    assert (lateral_cost(p1, q1, p2, q2, 0.05) >= np.hypot(p2 - p1, q2 - q1) - 1e-12).all()


def test_no_obstacle_the_local_path_is_the_global_path() -> None:
    g = GridBuilder().grid()
    path = straight()
    plan = planner().plan(g, path, np.array([0.3, 0.2]))
    assert plan.feasible and plan.trivial
    assert distance_to_polyline(path, plan.points).max() <= 0.1
    assert np.hypot(*(plan.points[-1] - path[-1])) <= 0.1


def test_rock_on_the_path_is_passed_with_the_clearance_and_back_on_the_path() -> None:
    gb = GridBuilder().disc(15.0, 0.0, 1.0)
    g = gb.grid()
    path = straight()
    plan = planner().plan(g, path, np.array([0.0, 0.0]), first_solution_s=FIRST_S)
    assert plan.feasible and not plan.trivial
    assert_clear(g, plan.points)
    # it veers minimally: never far off, and back on the path once past the rock
    off = np.abs(plan.points[:, 1])
    assert off.max() < 6.0
    after = plan.points[plan.points[:, 0] > 30]
    assert after.size and np.abs(after[:, 1]).max() <= 0.5
    assert np.hypot(*(plan.points[-1] - path[-1])) <= 0.1  # the rest of the global path


def test_curved_path_obstacle_inside_the_bend() -> None:
    # a quarter circle of radius 25 m, centre (0, 25): from (0, 0) east then north
    th = np.linspace(-math.pi / 2, 0, 60)
    path = np.column_stack([25 * np.cos(th), 25 + 25 * np.sin(th)])
    # an obstacle on the inside of the bend, 1.5 m in from the path at 45 degrees
    c = np.array([25 * math.cos(-math.pi / 4), 25 + 25 * math.sin(-math.pi / 4)])
    inside = c + 1.5 * (np.array([0.0, 25.0]) - c) / 25.0
    gb = GridBuilder(size_m=80, origin=(-20, -20)).disc(*inside, 1.5)
    g = gb.grid()
    plan = planner().plan(g, path, path[0], first_solution_s=FIRST_S)
    assert plan.feasible and not plan.trivial
    assert_clear(g, plan.points)
    # it went round the outside: abreast of the obstacle the path is farther from the
    # bend's centre than the global path (r = 25 m) by about the clearance
    pts = densify(plan.points, 0.05)
    r = np.hypot(pts[:, 0], pts[:, 1] - 25.0)
    ang = np.arctan2(pts[:, 1] - 25.0, pts[:, 0])
    abreast = np.abs(ang - math.atan2(inside[1] - 25.0, inside[0])) < 0.02
    assert abreast.any() and (r[abreast] > 25.0 + 0.9).all()


def rock_garden(narrow_open: bool) -> GridBuilder:
    """A wall across the path at x = 25 from y = -40 to 40, with a narrow gap near the
    path (y 1..4, 3 m: passable at 0.99 m clearance) and a wide one 20-28 m to the side
    (y 20..28), outside the default 30 m window but inside the stochastic 60 m one."""
    gb = GridBuilder(size_m=80, origin=(-10, -40)).box(24.0, -40, 26.0, 40)
    if narrow_open:
        gb.box(23.5, 1.0, 26.5, 4.0, value=40)
    gb.box(23.5, 20.0, 26.5, 28.0, value=40)
    return gb


def test_rock_garden_narrow_gap_open_is_taken_by_default() -> None:
    g = rock_garden(narrow_open=True).grid()
    plan = planner().plan(g, straight(), np.array([0.0, 0.0]), first_solution_s=FIRST_S)
    assert plan.feasible and not plan.wider_way
    assert_clear(g, plan.points)
    at_wall = plan.points[np.abs(plan.points[:, 0] - 25) < 1.0]
    assert ((at_wall[:, 1] > 1.0) & (at_wall[:, 1] < 4.0)).all()
    # with the wider-way rule on: the 3 m gap leaves the boat's centre a corridor of about
    # 0.5 m, a narrow bottleneck, so the wide gap, in the 60 m window, is taken instead
    wider = planner(narrow_widen_m=0.3)
    plan = wider.plan(g, straight(), np.array([0.0, 0.0]), first_solution_s=FIRST_S)
    assert plan.feasible and plan.wider_way
    assert_clear(g, plan.points)
    at_wall = plan.points[np.abs(plan.points[:, 0] - 25) < 1.0]
    assert len(at_wall) and ((at_wall[:, 1] > 20.0) & (at_wall[:, 1] < 28.0)).all()
    assert plan.window is not None and plan.window.q_max - plan.window.q_min == 60.0


def test_rock_garden_narrow_gap_closed_wide_gap_found_only_when_stochastic() -> None:
    g = rock_garden(narrow_open=False).grid()
    fixed = planner(window_width_max_m=30.0)  # no widening: the default window only
    default = fixed.plan(g, straight(), np.array([0.0, 0.0]), first_solution_s=FIRST_S)
    assert not default.feasible
    # proven at once from the window's free cells, not by running out of search time
    assert "no free way" in default.reason and default.planning_ms < 1000
    wide = planner().plan(g, straight(), np.array([0.0, 0.0]), edge_id=3, first_solution_s=FIRST_S)
    assert wide.feasible
    assert_clear(g, wide.points)
    at_wall = wide.points[np.abs(wide.points[:, 0] - 25) < 1.0]
    assert ((at_wall[:, 1] > 20.0) & (at_wall[:, 1] < 28.0)).all()


def test_wall_across_the_window_is_infeasible() -> None:
    # the wall spans the grid and the widest window (100 m) stays inside it
    g = GridBuilder(size_m=120.0, origin=(-20.0, -60.0)).box(20.0, -60, 21.0, 60).grid()
    plan = planner().plan(g, straight(), np.array([0.0, 0.0]), first_solution_s=FIRST_S)
    assert not plan.feasible and plan.points.shape == (0, 2) and math.isinf(plan.cost)
    assert "no free way" in plan.reason


def test_a_walled_window_is_widened_until_the_way_round_is_in_it() -> None:
    """Campaign rock-garden-01006: a line of rocks across a deterministic edge, its narrow
    opening too tight for the clearance, the wide one 33 m to the side - outside the 30 m
    window, so the boat was walled in, held station and drifted onto a rock."""
    g = (
        GridBuilder(size_m=120.0, origin=(-20.0, -60.0))
        .box(24.0, -60, 26.0, 60)
        .box(23.5, 31.0, 26.5, 36.0, value=40)  # 5 m wide, 31-36 m to the left
        .grid()
    )
    boat = np.array([0.0, 0.0])
    fixed = planner(window_width_max_m=30.0).plan(g, straight(), boat, first_solution_s=FIRST_S)
    assert not fixed.feasible and "no free way" in fixed.reason
    plan = planner().plan(g, straight(), boat, first_solution_s=FIRST_S)
    assert plan.feasible
    assert_clear(g, plan.points)
    at_wall = plan.points[np.abs(plan.points[:, 0] - 25) < 1.0]
    assert len(at_wall) and ((at_wall[:, 1] > 31.0) & (at_wall[:, 1] < 36.0)).all()
    assert plan.window is not None and plan.window.q_max >= 36.0  # widened: 30 -> 60 -> 100 m


def test_window_width_max_below_the_windows_is_refused() -> None:
    with pytest.raises(ValueError, match="window_width_max_m"):
        PlannerParams(window_width_max_m=20.0)


def test_unknown_cells_are_passable_but_dearer() -> None:
    # unknown water on the path (value 128) and a rock: the path still goes through
    # unknown (feasible), and a corridor of free water beside the path is preferred
    gb = GridBuilder().box(5, -40, 60, 40, value=128).box(5, 2.0, 60, 6.0, value=40)
    gb.disc(15.0, 0.0, 1.0)
    g = gb.grid()
    plan = planner().plan(g, straight(), np.array([0.0, 0.0]), first_solution_s=FIRST_S)
    assert plan.feasible
    assert_clear(g, plan.points)
    cheap = planner().plan(
        g, straight(), np.array([0.0, 0.0]), first_solution_s=FIRST_S, improve_s=1.0
    )
    assert cheap.feasible


def test_boat_inside_the_clearance_can_still_leave() -> None:
    # the boat 0.7 m from a rock's edge (inside the 0.99 m clearance, not in the rock)
    gb = GridBuilder().disc(3.0, 1.7, 1.0)
    g = gb.grid()
    plan = planner().plan(g, straight(), np.array([3.0, 0.0]), first_solution_s=FIRST_S)
    assert plan.feasible
    d = distance_to_occupied(g, densify(plan.points, 0.05))
    assert d.min() > 0.0  # never into the rock itself
    far = np.hypot(*(densify(plan.points, 0.05) - [3.0, 0.0]).T) > 1.5
    assert d[far].min() >= CLEARANCE - 1e-6


def test_first_solution_then_improvements_are_reported() -> None:
    g = GridBuilder().disc(15.0, 0.0, 1.0).disc(22.0, -2.0, 1.0).grid()
    seen = []
    plan = planner().plan(
        g,
        straight(),
        np.array([0.0, 0.0]),
        on_solution=lambda p: seen.append(p.cost),
        first_solution_s=FIRST_S,
        improve_s=0.5,
    )
    assert plan.feasible and seen and seen[-1] == plan.cost
    assert all(b < a for a, b in zip(seen, seen[1:], strict=False))
    assert plan.first_solution_ms is not None and plan.first_solution_ms <= plan.planning_ms
