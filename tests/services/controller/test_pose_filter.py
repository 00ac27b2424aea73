"""The tracking position filter (services/controller/pose_filter.py) on synthetic fixes:
a boat on a straight line with a Gauss-Markov receiver error, a crosswind drift, gaps
and jumps. Truth comes from the test's own kinematics, never from the filter."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from services.controller.pose_filter import PoseFilter, PoseFilterConfig

DT = 0.1  # s, the odometry's rate on the simulator (10 Hz)


def drive(
    n: int, v: float = 0.8, yaw: float = 0.4, drift: tuple[float, float] = (0.0, 0.0)
) -> np.ndarray:
    """True (t, x, y) of a boat moving at ``v`` along ``yaw`` plus a ground ``drift``."""
    t = np.arange(n) * DT
    x = (v * math.cos(yaw) + drift[0]) * t
    y = (v * math.sin(yaw) + drift[1]) * t
    return np.column_stack((t, x, y))


def gauss_markov(n: int, sigma: float, tau: float, rng: np.random.Generator) -> np.ndarray:
    """(n, 2) first-order Gauss-Markov errors, stationary from the first sample."""
    a = math.exp(-DT / tau)
    e = np.zeros((n, 2))
    e[0] = rng.normal(0.0, sigma, 2)
    w = rng.normal(0.0, sigma * math.sqrt(1 - a * a), (n, 2))
    for k in range(1, n):
        e[k] = a * e[k - 1] + w[k]
    return e


def run(f: PoseFilter, truth: np.ndarray, meas: np.ndarray, v: float, yaw: float) -> np.ndarray:
    return np.array(
        [f.update(t, mx, my, yaw, v) for t, (mx, my) in zip(truth[:, 0], meas, strict=True)]
    )


def test_exact_fixes_on_a_straight_line_pass_unchanged() -> None:
    truth = drive(300)
    out = run(PoseFilter(), truth, truth[:, 1:], 0.8, 0.4)
    assert np.abs(out - truth[:, 1:]).max() < 1e-9


def test_the_fast_part_of_a_wandering_receiver_error_is_removed() -> None:
    """sigma 0.7 m, tau 30 s (the simulated receiver): the sample-to-sample jitter of
    the position across the track is at least 4x smaller after the filter, and the
    filtered position is no farther from the truth than the fix (RMS)."""
    rng = np.random.default_rng(3)
    n, yaw = 3000, 0.4
    truth = drive(n, yaw=yaw)
    meas = truth[:, 1:] + gauss_markov(n, 0.7, 30.0, rng)
    out = run(PoseFilter(), truth, meas, 0.8, yaw)
    normal = np.array([-math.sin(yaw), math.cos(yaw)])
    jitter_raw = np.std(np.diff(meas @ normal))
    jitter_filt = np.std(np.diff(out @ normal))
    assert jitter_filt < jitter_raw / 4
    err_raw = np.sqrt(np.mean(np.sum((meas - truth[:, 1:]) ** 2, axis=1)))
    err_filt = np.sqrt(np.mean(np.sum((out - truth[:, 1:]) ** 2, axis=1)))
    assert err_filt <= err_raw * 1.05


def test_a_steady_crosswind_drift_leaves_no_offset() -> None:
    """Ground velocity 0.2 m/s sideways that the heading does not explain: after 30 s
    the filtered position is within 2 cm of the (exact) fixes."""
    drift = (-0.2 * math.sin(0.4), 0.2 * math.cos(0.4))
    truth = drive(600, drift=drift)
    out = run(PoseFilter(), truth, truth[:, 1:], 0.8, 0.4)
    late = truth[:, 0] > 30.0
    assert np.abs(out[late] - truth[late, 1:]).max() < 0.02


def test_a_gap_or_a_jump_restarts_at_the_measurement() -> None:
    f = PoseFilter(PoseFilterConfig(max_gap_s=1.0, reset_m=5.0))
    f.update(0.0, 0.0, 0.0, 0.0, 1.0)
    f.update(0.1, 0.1, 0.0, 0.0, 1.0)
    assert f.update(5.0, 40.0, 3.0, 0.0, 1.0) == (40.0, 3.0)  # a 4.9 s gap
    assert f.update(5.1, 52.0, 3.0, 0.0, 1.0) == (52.0, 3.0)  # 11.9 m off the prediction
    x, _ = f.update(5.2, 53.0, 3.0, 0.0, 1.0)  # 0.9 m off: filtered, not taken as is
    assert 52.0 < x < 53.0
    assert f.resets == 3  # the first sample, the gap, the jump


def test_an_old_or_repeated_sample_changes_nothing() -> None:
    f = PoseFilter()
    f.update(1.0, 0.0, 0.0, 0.0, 0.0)
    before = f.update(1.1, 0.3, 0.0, 0.0, 0.0)
    assert f.update(1.1, 9.0, 9.0, 0.0, 0.0) == before
    assert f.update(0.5, 9.0, 9.0, 0.0, 0.0) == before


def test_disabled_passes_the_odometry_through() -> None:
    f = PoseFilter(PoseFilterConfig(enabled=False))
    f.update(0.0, 0.0, 0.0, 0.0, 0.0)
    assert f.update(0.1, 3.0, -2.0, 0.0, 0.0) == (3.0, -2.0)


@pytest.mark.parametrize(
    "bad", [{"tau_s": 0.0}, {"zeta": -1.0}, {"reset_m": math.nan}, {"max_gap_s": math.inf}]
)
def test_bad_settings_are_refused(bad: dict[str, Any]) -> None:
    name = next(iter(bad))
    with pytest.raises(ValueError, match=name):
        PoseFilterConfig(**bad)
