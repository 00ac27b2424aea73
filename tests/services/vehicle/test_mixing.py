"""services.vehicle.mixing: the inverse of ArduPilot Rover's skid-steer mixing.

Expected values by hand: t = (l + r) / 2, s = (l - r) / 2, PWM = 1500 + 400 x.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from services.vehicle.mixing import QUANTUM, rc_to_thrust, thrust_to_rc

unit = st.floats(-1.0, 1.0, allow_nan=False)
wide = st.floats(-10.0, 10.0, allow_nan=False)


@pytest.mark.parametrize(
    "left, right, pwm",
    [
        (0.0, 0.0, (1500, 1500)),
        (1.0, 1.0, (1500, 1900)),  # full ahead: throttle only
        (-1.0, -1.0, (1500, 1100)),
        (1.0, -1.0, (1900, 1500)),  # spin right (clockwise): steering only
        (-1.0, 1.0, (1100, 1500)),
        (0.5, 0.5, (1500, 1700)),
        (0.3, -0.3, (1620, 1500)),
        (1.0, 0.5, (1600, 1800)),  # t = 0.75, s = 0.25
        (1.0, 0.0, (1700, 1700)),  # |s| + |t| = 1 exactly
        (2.0, -3.0, (1900, 1500)),  # clipped to (1, -1)
        (math.nan, 0.4, (1420, 1580)),  # NaN -> 0
    ],
)
def test_known_values(left: float, right: float, pwm: tuple[int, int]) -> None:
    assert thrust_to_rc(left, right) == pwm


def test_forward_mixing_matches_the_autopilot_emulator_cases() -> None:
    # the cases of tests/sim/test_mavlink_autopilot.py, incl. the saturated one
    assert rc_to_thrust(1500, 1900) == pytest.approx((1.0, 1.0))
    assert rc_to_thrust(1700, 1500) == pytest.approx((0.5, -0.5))
    assert rc_to_thrust(1300, 1700) == pytest.approx((0.0, 1.0))
    assert rc_to_thrust(1900, 1900) == pytest.approx((1.0, 0.0))  # s = t = 1 -> halved
    assert rc_to_thrust(1700, 1100, pilot_steer_type=3) == pytest.approx((-1 / 3, -1.0))
    assert rc_to_thrust(1700, 1100, pilot_steer_type=0) == pytest.approx((-1.0, -1 / 3))


@given(unit, unit)
def test_round_trip_within_quantisation(left: float, right: float) -> None:
    steer, throttle = thrust_to_rc(left, right)
    assert isinstance(steer, int) and isinstance(throttle, int)
    assert 1100 <= steer <= 1900 and 1100 <= throttle <= 1900
    # always in the unsaturated region, so the autopilot never rescales
    assert abs(steer - 1500) + abs(throttle - 1500) <= 400
    lq, rq = rc_to_thrust(steer, throttle)
    assert abs(lq - left) <= QUANTUM + 1e-12
    assert abs(rq - right) <= QUANTUM + 1e-12


@given(unit, unit)
def test_round_trip_with_pilot_steer_type_0(left: float, right: float) -> None:
    lq, rq = rc_to_thrust(*thrust_to_rc(left, right, 0), pilot_steer_type=0)
    assert abs(lq - left) <= QUANTUM + 1e-12
    assert abs(rq - right) <= QUANTUM + 1e-12


@given(wide, wide)
def test_out_of_range_inputs_are_clipped(left: float, right: float) -> None:
    clip = lambda x: min(1.0, max(-1.0, x))  # noqa: E731
    assert thrust_to_rc(left, right) == thrust_to_rc(clip(left), clip(right))


@given(st.integers(1100, 1900), st.integers(1100, 1900))
def test_unsaturated_pwm_is_a_fixed_point(steer: int, throttle: int) -> None:
    """Every PWM pair the autopilot would not rescale is reproduced exactly."""
    if abs(steer - 1500) + abs(throttle - 1500) > 400:
        return
    assert thrust_to_rc(*rc_to_thrust(steer, throttle)) == (steer, throttle)


def test_exact_half_ties_stay_unsaturated() -> None:
    # l = 1, r = 1 - 1/400 -> t = 399.5 µs, s = 0.5 µs: rounding both up would give 401
    left, right = 1.0, 1.0 - 1.0 / 400
    steer, throttle = thrust_to_rc(left, right)
    assert abs(steer - 1500) + abs(throttle - 1500) <= 400
    lq, rq = rc_to_thrust(steer, throttle)
    assert abs(lq - left) <= QUANTUM and abs(rq - right) <= QUANTUM


def test_bad_pilot_steer_type() -> None:
    with pytest.raises(ValueError):
        thrust_to_rc(0.0, 0.0, pilot_steer_type=1)
