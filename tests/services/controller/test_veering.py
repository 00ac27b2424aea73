"""The detour test of services/controller/veering.py on hand-made polylines (distances
worked out by hand)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.controller.veering import VeerConfig, is_detour, max_offset

EAST = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]])


def test_max_offset_is_the_farthest_point_from_the_polyline() -> None:
    around = np.array([[2.0, 0.0], [5.0, 0.4], [8.0, 3.0], [12.0, 0.5], [15.0, 0.0]])
    assert max_offset(around, EAST) == pytest.approx(3.0)
    assert max_offset(EAST[::-1], EAST) == pytest.approx(0.0)
    # beyond the end the distance is to the end point: (23, 4) is 5 m from (20, 0)
    assert max_offset([[23.0, 4.0]], EAST) == pytest.approx(5.0)
    assert max_offset([[3.0, 4.0]], [[0.0, 0.0]]) == pytest.approx(5.0)
    assert max_offset(np.zeros((0, 2)), EAST) == 0.0


def test_a_detour_is_farther_than_the_offset_and_needs_a_global_path() -> None:
    cfg = VeerConfig(offset_m=1.0)
    near = np.array([[0.0, 0.0], [10.0, 0.8], [20.0, 0.0]])
    far = np.array([[0.0, 0.0], [10.0, 1.5], [20.0, 0.0]])
    assert not is_detour(near, EAST, cfg)
    assert is_detour(far, EAST, cfg)
    assert not is_detour(far, None, cfg)
    assert not is_detour(far, EAST, VeerConfig(enabled=False))


@pytest.mark.parametrize("bad", [{"offset_m": 0.0}, {"speed_mps": math.nan}, {"speed_mps": -1}])
def test_bad_settings_are_refused(bad: dict) -> None:
    with pytest.raises(ValueError, match=next(iter(bad))):
        VeerConfig(**bad)
