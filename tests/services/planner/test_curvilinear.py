"""The curvilinear frame: exact round trips, offsets measured in ENU, hint-limited
projection on a hairpin."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.planner.curvilinear import CurvilinearFrame


def arc(radius: float = 20.0, n: int = 90) -> np.ndarray:
    th = np.linspace(0, math.pi, n)
    return np.column_stack([radius * np.cos(th), radius * np.sin(th)])


def test_straight_path_p_is_distance_along_and_q_distance_to_the_left() -> None:
    f = CurvilinearFrame(np.array([[0.0, 0.0], [10.0, 0.0], [30.0, 0.0]]))
    xy = f.to_enu(np.array([0.0, 5.0, 25.0]), np.array([0.0, 2.0, -3.0]))
    assert np.allclose(xy, [[0, 0], [5, 2], [25, -3]])
    assert f.length == pytest.approx(30.0)


def test_round_trip_on_an_arc_both_ways_and_offsets_are_true_distances() -> None:
    f = CurvilinearFrame(arc())
    rng = np.random.default_rng(3)
    p = rng.uniform(0, f.length, 2000)
    q = rng.uniform(-8, 8, 2000)
    xy = f.to_enu(p, q)
    p2, q2 = f.from_enu(xy)
    assert np.abs(p2 - p).max() < 1e-9 and np.abs(q2 - q).max() < 1e-9
    # the ENU distance to the polyline is |q| (a constant-q curve is an offset curve)
    mid = (p > 1) & (p < f.length - 1)
    r = np.hypot(xy[mid, 0], xy[mid, 1])
    # the polyline is inscribed in the circle: its distance to the centre varies by the
    # chord sagitta, R (1 - cos(dθ / 2)); the offset follows the polyline, not the circle
    sag = 20.0 * (1 - math.cos(math.pi / 89 / 2))
    assert np.abs(r - (20.0 - q[mid])).max() < sag + 1e-9


def test_left_of_a_counter_clockwise_arc_is_inside() -> None:
    f = CurvilinearFrame(arc())
    inside = f.to_enu(f.length / 2, 5.0)
    assert np.hypot(*inside) < 20.0 - 4.9


def test_hairpin_projection_stays_on_the_leg_near_the_hint() -> None:
    # out along y = 0 to x = 30, U-turn, back along y = 4: the legs are 4 m apart
    out = np.column_stack([np.linspace(0, 30, 31), np.zeros(31)])
    th = np.linspace(-math.pi / 2, math.pi / 2, 20)
    turn = np.column_stack([30 + 2 * np.cos(th), 2 + 2 * np.sin(th)])
    back = np.column_stack([np.linspace(30, 0, 31), np.full(31, 4.0)])
    f = CurvilinearFrame(np.vstack([out, turn[1:-1], back]))
    boat = np.array([10.0, 1.9])  # between the legs, nearer the outbound one
    p_out, q_out = f.from_enu(boat, p_hint=10.0, search_m=10.0)
    assert p_out == pytest.approx(10.0, abs=1e-6) and q_out == pytest.approx(1.9, abs=1e-6)
    p_back, q_back = f.from_enu(boat, p_hint=f.length - 10.0, search_m=10.0)
    # on the return leg (heading west) the boat, south of it, is on its left
    assert p_back == pytest.approx(30 + math.pi * 2 + 20, abs=0.05)
    assert q_back == pytest.approx(2.1, abs=1e-6)


def test_beyond_the_ends_p_extrapolates() -> None:
    f = CurvilinearFrame(np.array([[0.0, 0.0], [10.0, 0.0]]))
    p, q = f.from_enu(np.array([[-3.0, 1.0], [14.0, -2.0]]))
    assert np.allclose(p, [-3, 14]) and np.allclose(q, [1, -2])


def test_degenerate_paths_are_refused() -> None:
    with pytest.raises(ValueError, match="two distinct"):
        CurvilinearFrame(np.array([[1.0, 1.0], [1.0, 1.0]]))
    with pytest.raises(ValueError, match="finite"):
        CurvilinearFrame(np.array([[0.0, 0.0], [np.nan, 1.0]]))


def test_scalar_point_matches_the_vectorised_map() -> None:
    f = CurvilinearFrame(arc())
    for p, q in ((0.0, 0.0), (13.7, -4.2), (f.length, 3.0), (f.length / 3, 7.5)):
        assert np.allclose(f.point(p, q), f.to_enu(p, q), atol=1e-12)


def test_enu_length_bound_holds_for_random_motions() -> None:
    f = CurvilinearFrame(arc(radius=12.0, n=40))
    rng = np.random.default_rng(0)
    for _ in range(300):
        p1, p2 = rng.uniform(0, f.length, 2)
        q1, q2 = rng.uniform(-6, 6, 2)
        t = np.linspace(0, 1, 400)
        xy = f.to_enu(p1 + t * (p2 - p1), q1 + t * (q2 - q1))
        true_len = np.hypot(*np.diff(xy, axis=0).T).sum()
        assert true_len <= f.enu_length_bound(p2 - p1, q2 - q1, max(abs(q1), abs(q2))) + 1e-9
