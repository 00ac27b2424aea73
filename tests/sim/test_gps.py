"""Tests of sim.gps: the Gauss–Markov GNSS error's statistics, sigma changes, outages.

Expected statistics follow from the model: stationary per-axis variance
sigma^2, autocorrelation exp(-lag / tau). Series are long (thousands of
correlation times) and seeded, so the tolerances (15 % variance, 25 % tau)
are several standard errors wide yet would catch a wrong discretisation
(e.g. Euler with a large step, or a missing sqrt(1 - a^2)).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.gps import GaussMarkovGps, estimate_gauss_markov


def series(gps: GaussMarkovGps, n: int, dt: float, **kw) -> np.ndarray:  # noqa: ANN003
    out = np.empty((n, 2))
    for i in range(n):
        r = gps.step(dt, **kw)
        out[i] = (r.east_m, r.north_m)
    return out


@pytest.mark.parametrize("dt", [0.5, 5.0])
def test_variance_and_correlation_time(dt: float) -> None:
    sigma, tau = 2.0, 20.0
    x = series(GaussMarkovGps(sigma_m=sigma, tau_s=tau, seed=7), 60_000, dt)
    for axis in (0, 1):
        var, tau_hat = estimate_gauss_markov(x[:, axis], dt)
        assert var == pytest.approx(sigma**2, rel=0.15)
        assert tau_hat == pytest.approx(tau, rel=0.25)
    # the two axes are independent
    assert abs(np.corrcoef(x[:, 0], x[:, 1])[0, 1]) < 0.1


def test_estimator_on_known_ar1_and_white_noise() -> None:
    rng = np.random.default_rng(3)
    a, n = math.exp(-0.1), 50_000  # dt 1, tau 10
    w = rng.standard_normal(n)
    x = np.empty(n)
    x[0] = w[0]
    for i in range(1, n):
        x[i] = a * x[i - 1] + math.sqrt(1 - a * a) * w[i]
    var, tau = estimate_gauss_markov(3.0 * x, 1.0)
    assert var == pytest.approx(9.0, rel=0.15)
    assert tau == pytest.approx(10.0, rel=0.25)
    _, tau_white = estimate_gauss_markov(rng.standard_normal(n), 1.0)
    assert tau_white < 0.5


def test_seeded_reproducible() -> None:
    a = series(GaussMarkovGps(seed=11), 200, 0.2)
    b = series(GaussMarkovGps(seed=11), 200, 0.2)
    c = series(GaussMarkovGps(seed=12), 200, 0.2)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_sigma_change_takes_effect_immediately() -> None:
    base = GaussMarkovGps(sigma_m=1.0, tau_s=30.0, seed=5)
    tree = GaussMarkovGps(sigma_m=1.0, tau_s=30.0, seed=5)
    series(base, 100, 0.2)
    series(tree, 100, 0.2)
    r_base = base.step(0.2)
    r_tree = tree.step(0.2, sigma_m=4.0, hdop=3.5, satellites=6)
    assert r_tree.east_m == pytest.approx(4.0 * r_base.east_m)
    assert r_tree.north_m == pytest.approx(4.0 * r_base.north_m)
    assert (r_tree.hdop, r_tree.satellites) == (3.5, 6)
    # the new sigma persists and gives the new stationary variance
    x = series(tree, 40_000, 1.0)
    var, _ = estimate_gauss_markov(x[:, 0], 1.0)
    assert var == pytest.approx(16.0, rel=0.15)
    # and back out of the trees
    y = series(tree, 40_000, 1.0, sigma_m=0.5)
    var, _ = estimate_gauss_markov(y[:, 1], 1.0)
    assert var == pytest.approx(0.25, rel=0.15)


def test_outage_gives_no_fix_and_error_keeps_evolving() -> None:
    gps = GaussMarkovGps(sigma_m=2.0, tau_s=5.0, seed=1)
    ok = gps.step(0.2)
    assert ok.fix_ok and ok.fix_type == 3 and ok.east_m is not None
    hidden_before = gps.error_enu
    for _ in range(100):
        r = gps.step(0.2, outage=True)
        assert not r.fix_ok
        assert r.fix_type in (0, 1)
        assert r.east_m is None and r.north_m is None
    assert gps.error_enu != hidden_before
    back = gps.step(0.2)
    assert back.fix_ok and back.fix_type == 3
    assert (back.east_m, back.north_m) == pytest.approx(gps.error_enu)


def test_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError):
        GaussMarkovGps(tau_s=0.0)
    with pytest.raises(ValueError):
        GaussMarkovGps().step(-1.0)
    with pytest.raises(ValueError):
        GaussMarkovGps().step(0.1, sigma_m=-1.0)
