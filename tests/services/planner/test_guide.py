"""Guided sampling (services/planner/guide.py): the coarse route, its bottleneck tubes, the
thinning rule, and a narrow gap the guided search threads."""

from __future__ import annotations

import math

import numpy as np
import pytest
from support.planner_grids import GridBuilder, densify, distance_to_occupied

from services.planner.collision import CollisionParams
from services.planner.guide import GuideParams, SamplingGuide, coarse_route
from services.planner.lateral_bitstar import LateralPlanner, PlannerParams

CLEARANCE = 0.99
STEP = 0.25


def raster(wall_gap: tuple[float, float] | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A 40 m × 30 m (p, q) raster at 0.25 m, free but for a wall across p = 20 with an
    opening between the two q values; 3 m thick, as a 1 m wall is on the planner's raster once
    the clearance is taken off both sides."""
    ps = np.arange(0.0, 40.0 + 1e-9, STEP)
    qs = np.arange(-15.0, 15.0 + 1e-9, STEP)
    free = np.ones((len(ps), len(qs)), dtype=bool)
    if wall_gap is not None:
        wall = (ps >= 18.5) & (ps <= 21.5)
        shut = (qs < wall_gap[0]) | (qs > wall_gap[1])
        free[np.ix_(wall, shut)] = False
    return free, ps, qs


def cell(ps: np.ndarray, qs: np.ndarray, p: float, q: float) -> tuple[int, int]:
    return int(np.argmin(np.abs(ps - p))), int(np.argmin(np.abs(qs - q)))


def test_coarse_route_goes_through_the_opening_and_costs_the_lateral_metric() -> None:
    free, ps, qs = raster((5.0, 5.5))
    route = coarse_route(free, ps, qs, cell(ps, qs, 0, 0), cell(ps, qs, 40, 0), 0.05)
    assert np.allclose(route[0], (0, 0)) and np.allclose(route[-1], (40, 0))
    at_wall = route[np.abs(route[:, 0] - 20) <= 1.5]
    assert len(at_wall) and ((at_wall[:, 1] >= 5.0) & (at_wall[:, 1] <= 5.5)).all()
    steps = np.hypot(*np.diff(route, axis=0).T)
    assert np.all(steps <= STEP * math.sqrt(5) + 1e-9)  # 8 neighbours and knight moves
    # with no lateral weight the route is still through the opening; no route when closed
    assert len(coarse_route(free, ps, qs, cell(ps, qs, 0, 0), cell(ps, qs, 40, 0), 0.0))
    shut, ps, qs = raster((50.0, 51.0))
    assert len(coarse_route(shut, ps, qs, cell(ps, qs, 0, 0), cell(ps, qs, 40, 0), 0.05)) == 0


def test_tubes_cover_the_narrow_opening_only() -> None:
    free, ps, qs = raster((5.0, 5.5))
    cells = (cell(ps, qs, 0, 0), cell(ps, qs, 40, 0))
    guide = SamplingGuide.build(free, ps, qs, None, cells, 0.05, GuideParams(), 400, seed=1)
    assert guide is not None
    pp, qq = np.meshgrid(ps, qs, indexing="ij")
    in_tube_p = pp[guide.tubes]
    # the opening and its approaches (extend_m either side, plus the tube's width)
    assert in_tube_p.min() > 20 - 5 and in_tube_p.max() < 20 + 5
    assert guide.tubes[cell(ps, qs, 20, 5.25)]
    assert 0 < guide.tubes.mean() < 0.02
    # about `samples` kept per guided batch: tube cells + thinned outside
    kept = guide.candidates * (guide.tubes.mean() + (1 - guide.tubes.mean()) * guide.outside_accept)
    assert abs(kept - 400) < 5
    # open water: nothing narrow, no guide
    open_, ps, qs = raster(None)
    assert SamplingGuide.build(open_, ps, qs, None, cells, 0.05, GuideParams(), 400) is None


def test_guide_settings_come_from_the_planner_table_and_bad_ones_are_refused() -> None:
    from common.config import ConfigError, from_dict
    from services.planner.node import PlannerConfig

    cfg = from_dict(PlannerConfig, {"planner": {"guide": {"after_s": 0.25, "tube_m": 0.3}}})
    assert cfg.planner.guide.after_s == 0.25 and cfg.planner.guide.tube_m == 0.3
    assert cfg.planner.guide.candidates == GuideParams().candidates  # the rest default
    for bad in ({"narrow_share": 1.5}, {"after_s": -1.0}, {"tube_m": 0.0}, {"nope": 1}):
        with pytest.raises((ConfigError, ValueError)):
            from_dict(PlannerConfig, {"planner": {"guide": bad}})


def test_keep_thins_outside_the_tubes_at_the_configured_rate_and_stops_when_inactive() -> None:
    free, ps, qs = raster((5.0, 5.5))
    cells = (cell(ps, qs, 0, 0), cell(ps, qs, 40, 0))
    guide = SamplingGuide.build(free, ps, qs, None, cells, 0.05, GuideParams(), 400, seed=2)
    assert guide is not None
    assert all(guide.keep(20.0, 5.25) for _ in range(200))  # in the tube: always
    n = 20000
    rate = sum(guide.keep(5.0, -10.0) for _ in range(n)) / n
    sd = math.sqrt(guide.outside_accept * (1 - guide.outside_accept) / n)
    assert abs(rate - guide.outside_accept) < 5 * sd
    guide.active = False
    assert all(guide.keep(5.0, -10.0) for _ in range(200))


def test_guided_search_threads_a_narrow_gap_and_keeps_the_clearance() -> None:
    # a wall across the path with one opening 2.6 m wide beside it: after the clearance on
    # both sides, a corridor of about 0.6 m; the wall spans a grid wider than the widest
    # window (100 m), so there is no way round the narrow opening and it is searched
    gb = GridBuilder(size_m=120.0, origin=(-20.0, -60.0))
    gb.box(19.5, -60, 20.5, 3.0).box(19.5, 5.6, 20.5, 60)
    g = gb.grid()
    path = np.column_stack([np.linspace(0, 60, 61), np.zeros(61)])
    params = PlannerParams(seed=11, guide=GuideParams(after_s=0.0))
    pl = LateralPlanner(params, CollisionParams(), CLEARANCE)
    plan = pl.plan(g, path, np.array([0.0, 0.0]), first_solution_s=20.0, improve_s=0.0)
    assert plan.feasible, plan.reason
    assert not plan.wider_way
    assert plan.search is not None and plan.search.guide is not None  # the guide ran
    assert not plan.search.guide.active  # and stopped thinning at the first solution
    d = distance_to_occupied(g, densify(plan.points, 0.05))
    assert d.min() >= CLEARANCE - 1e-6
    at_wall = plan.points[np.abs(plan.points[:, 0] - 20) < 0.5]
    assert ((at_wall[:, 1] > 3.0) & (at_wall[:, 1] < 5.6)).all()
