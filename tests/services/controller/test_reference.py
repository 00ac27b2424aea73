"""Reference sampling along polylines: hand-derived values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.controller.reference import (
    Polyline,
    arc_profile,
    cross_track_error,
    project,
    sample_reference,
)


def test_straight_line_cruise() -> None:
    path = [[0.0, 0.0], [10.0, 0.0]]
    ref = sample_reference(path, 2.0, 1.0, 1.0, K=5, h=0.1)
    assert ref.progress == pytest.approx(2.0)
    assert ref.cross_track == pytest.approx(1.0)  # left of an eastward path
    np.testing.assert_allclose(ref.states[:, 0], [2.1, 2.2, 2.3, 2.4, 2.5])
    np.testing.assert_allclose(ref.states[:, 1], 0.0)
    np.testing.assert_allclose(ref.states[:, 2], 0.0)
    np.testing.assert_allclose(ref.controls[:, 0], 1.0)
    np.testing.assert_allclose(ref.controls[:, 1], 0.0)
    assert not ref.at_end


def test_clamped_at_end_with_braking() -> None:
    # 0.1 m from the end: inside the braking distance 1 / (2 * 0.3) = 1.67 m, so the
    # reference starts at sqrt(2 * 0.3 * 0.1) = 0.245 m/s and stops at the end after
    # 0.245 / 0.3 = 0.82 s, i.e. from k = 9 on it sits at (10, 0), yaw 0, speed 0.
    path = [[0.0, 0.0], [10.0, 0.0]]
    ref = sample_reference(path, 9.9, -0.2, 1.0, K=20, h=0.1, stop_decel=0.3)
    v0 = math.sqrt(2 * 0.3 * 0.1)
    assert ref.controls[0, 0] == pytest.approx(v0 - 0.5 * 0.3 * 0.1, abs=1e-9)
    np.testing.assert_allclose(ref.states[8:], [[10.0, 0.0, 0.0]] * 12, atol=1e-12)
    np.testing.assert_allclose(ref.controls[9:, 0], 0.0, atol=1e-12)
    assert np.all(np.diff(ref.s) >= -1e-12)
    assert ref.at_end
    assert ref.cross_track == pytest.approx(-0.2)  # right of the path


def test_beyond_the_end_keeps_last_tangent() -> None:
    path = [[0.0, 0.0], [5.0, 0.0], [5.0, 5.0]]
    ref = sample_reference(path, 7.0, 7.0, 1.0, K=4, h=0.1)
    assert ref.progress == pytest.approx(10.0)
    np.testing.assert_allclose(ref.states, [[5.0, 5.0, math.pi / 2]] * 4, atol=1e-12)
    np.testing.assert_allclose(ref.controls, 0.0, atol=1e-12)


def test_cruise_then_brake_profile() -> None:
    # 10 m at 1 m/s, a = 0.5: cruise until 9 m (t = 9 s), then brake 2 s to 10 m.
    s = arc_profile(0.0, 10.0, 1.0, K=120, h=0.1, decel=0.5)
    assert s[90] == pytest.approx(9.0)
    assert s[100] == pytest.approx(9.0 + 1.0 - 0.25)  # v t - a t^2 / 2 at t = 1
    assert s[110] == pytest.approx(10.0)
    assert s[-1] == 10.0
    v = np.diff(s) / 0.1
    assert v.max() <= 1.0 + 1e-12
    assert np.all(np.diff(v) >= -0.5 * 0.1 - 1e-9)


def test_corner_yaw_and_position() -> None:
    path = [[0.0, 0.0], [5.0, 0.0], [5.0, 5.0]]
    ref = sample_reference(path, 4.0, 0.0, 1.0, K=20, h=0.1, stop_decel=10.0)
    # s_k = 4 + 0.1 k: k = 10 at the corner (5, 0), k = 20 at (5, 1).
    np.testing.assert_allclose(ref.states[19], [5.0, 1.0, math.pi / 2], atol=1e-12)
    np.testing.assert_allclose(ref.states[8], [4.9, 0.0, 0.0], atol=1e-12)
    assert ref.states[10, 2] == pytest.approx(math.pi / 2)
    # The turn appears in one step's omega: (pi / 2) / h.
    assert ref.controls[:, 1].max() == pytest.approx(math.pi / 2 / 0.1)


def test_circle() -> None:
    R = 8.0
    th = np.linspace(0.0, 2 * math.pi, 3601)
    path = np.column_stack((R * np.cos(th), R * np.sin(th)))
    ref = sample_reference(path, R, 0.0, 0.8, K=40, h=0.1)
    k = np.arange(1, 41)
    ang = 0.8 * 0.1 * k / R
    np.testing.assert_allclose(ref.states[:, 0], R * np.cos(ang), atol=1e-3)
    np.testing.assert_allclose(ref.states[:, 1], R * np.sin(ang), atol=1e-3)
    np.testing.assert_allclose(ref.states[:, 2], ang + math.pi / 2, atol=2e-3)
    np.testing.assert_allclose(ref.controls[1:, 1], 0.8 / R, atol=0.02)
    # Inside the circle is left of a CCW path.
    assert cross_track_error(path, 7.0, 0.0) == pytest.approx(1.0, abs=1e-3)
    assert cross_track_error(path, 0.0, 9.0) == pytest.approx(-1.0, abs=1e-3)


def test_hint_window_prevents_shortcut() -> None:
    hairpin = [[0.0, 0.0], [10.0, 0.0], [10.0, 1.0], [0.0, 1.0]]
    assert project(hairpin, 5.0, 0.6).s == pytest.approx(16.0)  # return leg is closer
    p = project(hairpin, 5.0, 0.6, s_hint=5.0)
    assert p.s == pytest.approx(5.0)
    assert p.distance == pytest.approx(0.6)


def test_duplicates_and_single_point() -> None:
    pl = Polyline.of([[0, 0], [0, 0], [3, 4], [3, 4]])
    assert pl.n_seg == 1 and pl.length == pytest.approx(5.0)
    ref = sample_reference([[1.0, 2.0]], 0.0, 0.0, 1.0, K=3, h=0.1)
    np.testing.assert_allclose(ref.states[:, :2], [[1.0, 2.0]] * 3)
    with pytest.raises(ValueError):
        Polyline.of(np.zeros((0, 2)))
