"""The grid-Dijkstra reference (services/planner/lattice.py) on hand-made cases whose answer
is known from geometry: no obstacle (the straight run along the path), a wall with no
opening (unsolvable), one opening off the path (the path goes through it), a blocked root."""

from __future__ import annotations

import math

import numpy as np

from services.planner.collision import CollisionParams, Grid
from services.planner.curvilinear import CurvilinearFrame
from services.planner.lateral_bitstar import LateralPlanner, PlannerParams, lateral_cost
from services.planner.lattice import lattice_plan

RES = 0.5
ORIGIN = -5.0  # the grid covers ENU [-5, 45]² m: the whole window, no unknown cell in it
PATH = np.array([[0.0, 20.0], [30.0, 20.0]])  # 30 m east along y = 20: p = x, q = y - 20
CLEARANCE = 1.0
ALPHA = PlannerParams().lateral_weight


def _planner() -> LateralPlanner:
    return LateralPlanner(PlannerParams(), CollisionParams(), CLEARANCE)


def _free() -> np.ndarray:
    return np.zeros((100, 100), np.uint8)


def _grid(prob: np.ndarray) -> Grid:
    return Grid(ORIGIN, ORIGIN, RES, prob)


def _col(x: float) -> int:
    return int(round((x - ORIGIN) / RES))


def _wall(prob: np.ndarray, x: float) -> np.ndarray:
    """A 1 m thick wall of occupied cells across the whole grid, from x to x + 1 m."""
    out = prob.copy()
    out[:, _col(x) : _col(x + 1.0)] = 255
    return out


def test_no_obstacle_costs_the_straight_length_along_the_path() -> None:
    for x_boat in (2.0, 2.1, 7.33):  # on the raster and off it
        ok, cost, pq = lattice_plan(_planner(), _grid(_free()), PATH, np.array([x_boat, 20.0]))
        assert ok
        assert math.isclose(cost, 30.0 - x_boat, rel_tol=0, abs_tol=1e-9), (x_boat, cost)
        assert np.allclose(pq[:, 1], 0.0)
        assert np.allclose(pq[0], [x_boat, 0.0]) and np.allclose(pq[-1], [30.0, 0.0])
        assert np.all(np.diff(pq[:, 0]) > 0)


def test_a_wall_with_no_opening_is_unsolvable() -> None:
    ok, cost, pq = lattice_plan(_planner(), _grid(_wall(_free(), 15.0)), PATH, np.array([2, 20.0]))
    assert not ok
    assert cost == math.inf
    assert pq.shape == (0, 2)


def test_an_opening_off_the_path_is_where_the_path_goes_through() -> None:
    lo, hi = 10.0, 14.0  # a 4 m opening 6–10 m right of the path (q ∈ [-10, -6])
    prob = _wall(_free(), 15.0)
    prob[_col(lo) : _col(hi), _col(15.0) : _col(16.0)] = 0
    ok, cost, pq = lattice_plan(_planner(), _grid(prob), PATH, np.array([2.0, 20.0]))
    assert ok
    xy = CurvilinearFrame(PATH).to_enu(pq[:, 0], pq[:, 1])
    at_wall = xy[(xy[:, 0] >= 15.0) & (xy[:, 0] <= 16.0)]  # beside the wall's cells
    assert len(at_wall) >= 4
    assert np.all(at_wall[:, 1] >= lo + CLEARANCE) and np.all(at_wall[:, 1] <= hi - CLEARANCE)
    # Geometry: every way through the opening passes |q| >= 20 - (hi - clearance) = 7 m at
    # the wall, so it is at least the Euclidean length of that detour; the two straight
    # legs through q = -7.25 (free) are one feasible path, so the optimum costs at most that.
    q_gap = -(20.0 - (hi - CLEARANCE))
    lower = math.hypot(15.0 - 2.0, q_gap) + 1.0 + math.hypot(30.0 - 16.0, q_gap)
    legs = [(2.0, 0.0), (15.0, -7.25), (16.0, -7.25), (30.0, 0.0)]
    upper = sum(lateral_cost(*a, *b, ALPHA) for a, b in zip(legs[:-1], legs[1:], strict=True))
    assert lower < cost <= upper, (lower, cost, upper)
    # the mirrored opening (left of the path) costs about the same: the raster is symmetric
    # in q, the field's cells (0.125 m, looked up by floor) shift the band's edges by < 1 cell
    mirrored = _wall(_free(), 15.0)
    mirrored[_col(40.0 - hi) : _col(40.0 - lo), _col(15.0) : _col(16.0)] = 0
    ok_m, cost_m, pq_m = lattice_plan(_planner(), _grid(mirrored), PATH, np.array([2.0, 20.0]))
    assert ok_m and math.isclose(cost_m, cost, rel_tol=0.02), (cost_m, cost)
    assert pq_m[:, 1].max() > 6.0


def test_a_blocked_root_moves_to_the_nearest_free_node_at_the_far_end() -> None:
    prob = _free()
    yy, xx = np.mgrid[0:100, 0:100]
    cx, cy = (xx + 0.5) * RES + ORIGIN, (yy + 0.5) * RES + ORIGIN
    prob[np.hypot(cx - 30.0, cy - 20.0) <= 2.0] = 255  # a rock on the path's end
    ok, cost, pq = lattice_plan(_planner(), _grid(prob), PATH, np.array([2.0, 20.0]))
    assert ok
    p_root, q_root = pq[-1]
    assert math.isclose(p_root, 30.0, abs_tol=1e-9)  # the raster's last column (p_end)
    # the rock (2 m) + clearance (1 m) + the field's conservatism (≤ 0.18 m) off the path
    assert 3.0 <= abs(q_root) <= 3.25 + 0.18 + 1e-9
    assert cost > 28.0
