"""Thrust model: direction conventions, inverse consistency, saturation, fit, TOML."""

from __future__ import annotations

import numpy as np
import pytest

from common.config import ConfigError
from services.controller.thrust_model import (
    ThrustGains,
    cmd_from_thrust,
    fit_gains,
    load_gains,
    save_gains,
    thrust_from_cmd,
)


def test_defaults_from_boat_physics() -> None:
    g = ThrustGains()
    assert g.k_v == pytest.approx((8.0 + 21.1 * 0.8) / 40.0, abs=1e-4)
    assert g.k_omega == pytest.approx((8.0 + 18.0 * 0.4) / (0.74 * 20.0), abs=1e-4)
    assert (g.bias, g.deadband) == (0.0, 0.0)
    # Secant exact at cruise: 2 * 20 N * c == X_u v + X_uu v^2 at 0.8 m/s.
    left, right = thrust_from_cmd(0.8, 0.0, g)
    assert 40.0 * left == pytest.approx(8.0 * 0.8 + 21.1 * 0.64, rel=1e-3)


def test_directions() -> None:
    assert thrust_from_cmd(0.0, 0.0) == (0.0, 0.0)
    left, right = thrust_from_cmd(0.5, 0.0)
    assert left == right > 0
    left, right = thrust_from_cmd(0.0, 0.3)  # CCW: more thrust on the right
    assert right > 0 > left and right == pytest.approx(-left)
    left, right = thrust_from_cmd(-0.3, 0.0)
    assert left == right < 0


@pytest.mark.parametrize("deadband", [0.0, 0.1])
def test_inverse_consistency(deadband: float) -> None:
    g = ThrustGains(k_v=0.7, k_omega=0.9, bias=0.02, deadband=deadband)
    rng = np.random.default_rng(1)
    for v, w in rng.uniform([-0.3, -0.4], [1.0, 0.4], size=(200, 2)):
        left, right = thrust_from_cmd(v, w, g)
        assert -1 <= left <= 1 and -1 <= right <= 1
        if max(abs(left), abs(right)) < 1 and min(abs(left), abs(right)) > deadband:
            v2, w2 = cmd_from_thrust(left, right, g)
            assert v2 == pytest.approx(v, abs=1e-9) and w2 == pytest.approx(w, abs=1e-9)


def test_saturation_keeps_the_turn() -> None:
    g = ThrustGains(k_v=1.0, k_omega=1.0)
    left, right = thrust_from_cmd(1.2, 0.5, g)
    assert right == pytest.approx(1.0) and left == pytest.approx(0.0)  # diff 0.5 kept
    left, right = thrust_from_cmd(0.0, 3.0, g)
    assert (left, right) == (-1.0, 1.0)


def test_fit_recovers_known_gains() -> None:
    true = ThrustGains(k_v=0.65, k_omega=1.1, bias=0.03)
    rng = np.random.default_rng(0)
    rows = []
    for v, w in rng.uniform([0.0, -0.3], [0.6, 0.3], size=(50, 2)):  # unsaturated
        left, right = thrust_from_cmd(v, w, true)
        rows.append((left, right, v, w))
    g = fit_gains(rows, with_bias=True)
    assert g.k_v == pytest.approx(0.65, abs=1e-9)
    assert g.k_omega == pytest.approx(1.1, abs=1e-9)
    assert g.bias == pytest.approx(0.03, abs=1e-9)
    # With measurement noise it is still close.
    noisy = np.array(rows) + np.column_stack((np.zeros((50, 2)), rng.normal(0, 0.01, (50, 2))))
    g2 = fit_gains(noisy, with_bias=True)
    assert g2.k_v == pytest.approx(0.65, rel=0.05) and g2.k_omega == pytest.approx(1.1, rel=0.05)


def test_default_fit_is_through_the_origin() -> None:
    # Quadratic drag: thrust grows faster than speed. A free bias would come out negative
    # (astern at "stop"); the default secant fit keeps zero command at zero thrust.
    rows = []
    for v in (0.3, 0.6, 0.9, 1.1):
        t = 0.5 * v + 0.4 * v * v
        for w in (-0.2, 0.0, 0.2):
            rows.append((t - 0.9 * w, t + 0.9 * w, v, w))
    free = fit_gains(rows, with_bias=True)
    assert free.bias < -0.05
    g = fit_gains(rows)
    assert g.bias == 0.0 and g.k_v > 0 and g.k_omega == pytest.approx(0.9, abs=1e-9)


def test_fit_with_deadband_and_degenerate() -> None:
    true = ThrustGains(k_v=0.6, k_omega=1.0, deadband=0.08)
    rows = [(*thrust_from_cmd(v, w, true), v, w) for v in (0.3, 0.6, 0.9) for w in (-0.2, 0.25)]
    g = fit_gains(rows, deadband=0.08)
    assert g.k_v == pytest.approx(0.6, abs=1e-9) and g.k_omega == pytest.approx(1.0, abs=1e-9)
    with pytest.raises(ValueError):
        fit_gains([(0.5, 0.5, 0.8, 0.0), (0.6, 0.6, 0.9, 0.0)])  # omega never varies


def test_save_load_roundtrip(tmp_path) -> None:
    g = ThrustGains(k_v=0.6123456789, k_omega=1.05, bias=-0.01, deadband=0.05)
    p = save_gains(tmp_path / "x" / "boat.gains.toml", g, comment="fitted on 12 samples")
    assert load_gains(p) == g
    assert "fitted on 12 samples" in p.read_text()
    assert not [f for f in p.parent.iterdir() if f.name.startswith(".")]  # no temp left
    (tmp_path / "bad.toml").write_text("k_v = 0.5\nk_w = 1\n")
    with pytest.raises(ConfigError, match="k_w"):
        load_gains(tmp_path / "bad.toml")
    (tmp_path / "neg.toml").write_text("k_v = -0.5\n")
    with pytest.raises(ConfigError):
        load_gains(tmp_path / "neg.toml")


def test_yaw_rate_feedback() -> None:
    g = ThrustGains(k_v=0.6, k_omega=1.0, k_omega_fb=1.0)
    ff = thrust_from_cmd(0.5, 0.2, g)
    assert thrust_from_cmd(0.5, 0.2, g, omega_meas=0.2) == ff  # steady turn: no effect
    lagging = thrust_from_cmd(0.5, 0.2, g, omega_meas=0.0)  # turning too slowly: more diff
    assert lagging[1] - lagging[0] == pytest.approx(2 * 0.4)
    assert ff[1] - ff[0] == pytest.approx(2 * 0.2)
    off = ThrustGains(k_v=0.6, k_omega=1.0, k_omega_fb=0.0)
    assert thrust_from_cmd(0.5, 0.2, off, omega_meas=0.0) == thrust_from_cmd(0.5, 0.2, off)
