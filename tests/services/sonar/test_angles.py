"""Ping360 gradians (clockwise from the bow) ↔ boat-frame radians (CCW), the sector, the sweep."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.sonar.angles import (
    Sweep,
    boat_rad_to_grad,
    grad_to_boat_rad,
    sector_angles,
    step_grad,
)
from sim.sonar_model import grad_to_bearing


@pytest.mark.parametrize(
    "grad, rad",
    [(0, 0.0), (100, -math.pi / 2), (300, math.pi / 2), (200, math.pi), (50, -math.pi / 4)],
)
def test_known_angles(grad: float, rad: float) -> None:
    assert grad_to_boat_rad(grad) == pytest.approx(rad)
    assert boat_rad_to_grad(rad) == pytest.approx(grad % 400)


def test_round_trip_and_arrays() -> None:
    g = np.arange(400)
    r = grad_to_boat_rad(g)
    assert isinstance(r, np.ndarray) and r.shape == (400,)
    assert (r > -math.pi).all() and (r <= math.pi).all()
    np.testing.assert_allclose(boat_rad_to_grad(r), g, atol=1e-9)
    assert isinstance(grad_to_boat_rad(5), float) and isinstance(boat_rad_to_grad(0.1), float)
    assert 0.0 <= boat_rad_to_grad(1e-18) < 400.0  # never 400 (np.mod rounds up)
    assert boat_rad_to_grad(2 * math.pi + 0.01) == pytest.approx(boat_rad_to_grad(0.01))


def test_matches_the_simulator_s_convention() -> None:
    """The emulator looks along ENU bearing yaw - grad * 2 pi / 400: boat angle + yaw."""
    yaw = 0.7
    for g in (0, 22, 66, 334, 399):
        want = math.remainder(grad_to_bearing(g, yaw) - yaw, 2 * math.pi)
        assert math.remainder(grad_to_boat_rad(g) - want, 2 * math.pi) == pytest.approx(0.0)


def test_step_grad() -> None:
    assert step_grad(1.8) == 2 and step_grad(0.9) == 1 and step_grad(9.0) == 10
    for bad in (1.0, 0.0, -1.8, 0.45, float("nan")):
        with pytest.raises(ValueError, match="multiple of 0.9"):
            step_grad(bad)


def test_default_sector() -> None:
    a = sector_angles(120.0, 1.8)
    assert len(a) == 67 and a[0] == 334 and a[-1] == 66 and 0 in a
    deg = np.degrees(grad_to_boat_rad(np.array(a)))
    assert deg[0] == pytest.approx(59.4) and deg[-1] == pytest.approx(-59.4)  # port → starboard
    np.testing.assert_allclose(np.diff(deg), -1.8)


def test_other_sectors() -> None:
    assert sector_angles(10.0, 1.8) == [396, 398, 0, 2, 4]
    assert sector_angles(10.0, 1.8, centre_deg=90.0) == [296, 298, 300, 302, 304]  # port beam
    full = sector_angles(360.0, 0.9)
    assert len(full) == 400 and len(set(full)) == 400
    for bad in (0.0, -5.0, 400.0):
        with pytest.raises(ValueError):
            sector_angles(bad, 1.8)


def test_sweep_bounces_without_repeating_the_ends() -> None:
    s = Sweep([1, 2, 3])
    assert [s.next() for _ in range(9)] == [1, 2, 3, 2, 1, 2, 3, 2, 1]
    s.restart()
    assert s.next() == 1
    one = Sweep([7])
    assert [one.next() for _ in range(3)] == [7, 7, 7]
    with pytest.raises(ValueError):
        Sweep([])
