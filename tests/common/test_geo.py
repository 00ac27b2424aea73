"""Tests of common.geo: angle conventions, FLU<->ENU, WGS84<->ENU.

Expected values are derived by hand or from geodesy facts (DESIGN "Frames,
units, time"): ENU yaw 0 = east, CCW positive, wrapped to (-pi, pi]; compass
0 deg = north = yaw pi/2, 90 deg = east = yaw 0; 1 deg of latitude is
111.0-111.7 km; 1 deg of longitude at latitude phi is ~111.32 cos(phi) km.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common import geo
from common.geo import Origin

PI = math.pi
finite_angles = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False, allow_infinity=False)
fast = settings(deadline=None, max_examples=150)


def circ_close(a: float, b: float, tol: float = 1e-9) -> bool:
    """Angles (rad) equal on the circle."""
    return abs(math.sin(a) - math.sin(b)) < tol and abs(math.cos(a) - math.cos(b)) < tol


# --------------------------------------------------------------------------- wrap_angle


@pytest.mark.parametrize(
    ("a", "expected"),
    [
        (0.0, 0.0),
        (0.5, 0.5),
        (-0.5, -0.5),
        (PI / 2, PI / 2),
        (-PI / 2, -PI / 2),
        (PI, PI),  # the upper end is included
        (-PI, PI),  # the lower end is excluded: -pi becomes pi
        (3 * PI, PI),
        (-3 * PI, PI),
        (2 * PI, 0.0),
        (-2 * PI, 0.0),
        (1.5 * PI, -0.5 * PI),
        (-1.5 * PI, 0.5 * PI),
        (PI / 2 + 10 * 2 * PI, PI / 2),
    ],
)
def test_wrap_angle_values(a: float, expected: float) -> None:
    w = geo.wrap_angle(a)
    assert isinstance(w, float)
    assert w == pytest.approx(expected, abs=1e-9)
    assert -PI < w <= PI


def test_wrap_angle_vectorised() -> None:
    a = np.array([[0.0, PI], [-PI, 2.5 * PI]])
    w = geo.wrap_angle(a)
    assert isinstance(w, np.ndarray)
    assert w.shape == (2, 2)
    np.testing.assert_allclose(w, [[0.0, PI], [PI, 0.5 * PI]], atol=1e-9)


def test_wrap_angle_just_above_pi_stays_in_range() -> None:
    # One ulp above pi is an angle of ~pi; it must wrap into (-pi, pi], i.e. to ~+pi.
    # BUG (common/geo.py:65): np.mod(pi - a, 2pi) rounds to exactly 2pi here, so
    # wrap_angle returns -pi, outside the documented range.
    a = float(np.nextafter(PI, 4.0))
    w = geo.wrap_angle(a)
    assert -PI < w <= PI, f"wrap_angle({a!r}) = {w!r} is outside (-pi, pi]"
    wa = geo.wrap_angle(np.array([a, a + 2 * PI]))
    assert np.all((wa > -PI) & (wa <= PI)), f"wrap_angle array gave {wa!r}"


@fast
@given(finite_angles)
def test_wrap_angle_in_range_idempotent_and_same_direction(a: float) -> None:
    w = geo.wrap_angle(a)
    assert -PI < w <= PI
    assert geo.wrap_angle(w) == pytest.approx(w, abs=1e-12)
    # a and w differ by a whole number of turns.
    turns = (a - w) / (2 * PI)
    assert turns == pytest.approx(round(turns), abs=1e-9)


# --------------------------------------------------------------------------- angle_diff


@pytest.mark.parametrize(
    ("a", "b", "expected"),
    [
        (0.1, -0.1, 0.2),
        (-0.1, 0.1, -0.2),
        (PI - 0.1, -PI + 0.1, -0.2),  # across the +-pi seam the short way
        (-PI + 0.1, PI - 0.1, 0.2),
        (0.0, PI, PI),
        (PI / 2, -PI / 2, PI),
    ],
)
def test_angle_diff_values(a: float, b: float, expected: float) -> None:
    assert geo.angle_diff(a, b) == pytest.approx(expected, abs=1e-9)


@fast
@given(finite_angles, finite_angles)
def test_angle_diff_is_shortest_signed_turn(a: float, b: float) -> None:
    d = geo.angle_diff(a, b)
    assert -PI < d <= PI
    assert circ_close(b + d, a, tol=1e-8)


# --------------------------------------------------------------------------- compass / NED


@pytest.mark.parametrize(
    ("yaw", "heading"),
    [
        (PI / 2, 0.0),  # north
        (0.0, 90.0),  # east
        (-PI / 2, 180.0),  # south
        (PI, 270.0),  # west
        (-PI, 270.0),
        (PI / 4, 45.0),  # north-east
        (3 * PI / 4, 315.0),  # north-west
        (-PI / 4, 135.0),  # south-east
        (PI / 2 + 2 * PI, 0.0),
    ],
)
def test_enu_yaw_to_compass(yaw: float, heading: float) -> None:
    h = geo.enu_yaw_to_compass_deg(yaw)
    assert isinstance(h, float)
    assert 0.0 <= h < 360.0
    assert h == pytest.approx(heading, abs=1e-9)


@pytest.mark.parametrize(
    ("heading", "yaw"),
    [
        (0.0, PI / 2),
        (90.0, 0.0),
        (180.0, -PI / 2),
        (270.0, PI),  # west is +pi, never -pi
        (360.0, PI / 2),
        (-90.0, PI),
        (45.0, PI / 4),
        (450.0, 0.0),
    ],
)
def test_compass_to_enu_yaw(heading: float, yaw: float) -> None:
    y = geo.compass_deg_to_enu_yaw(heading)
    assert -PI < y <= PI
    assert y == pytest.approx(yaw, abs=1e-9)


def test_compass_heading_just_past_north_stays_below_360() -> None:
    # A yaw one ulp CCW of north is a heading of ~0 deg (a hair west of north: ~360-).
    # BUG (common/geo.py:76): np.mod(90 - deg, 360) rounds to exactly 360.0 for a tiny
    # negative argument, so the heading is 360.0, outside the documented [0, 360).
    yaw = float(np.nextafter(PI / 2, 4.0))
    h = geo.enu_yaw_to_compass_deg(yaw)
    assert 0.0 <= h < 360.0, f"enu_yaw_to_compass_deg({yaw!r}) = {h!r} is outside [0, 360)"


def test_compass_vectorised() -> None:
    h = geo.enu_yaw_to_compass_deg(np.array([0.0, PI / 2, PI]))
    np.testing.assert_allclose(h, [90.0, 0.0, 270.0], atol=1e-9)
    y = geo.compass_deg_to_enu_yaw(np.array([0.0, 90.0, 180.0]))
    np.testing.assert_allclose(y, [PI / 2, 0.0, -PI / 2], atol=1e-9)


@fast
@given(finite_angles)
def test_compass_of_yaw_round_trip(yaw: float) -> None:
    h = geo.enu_yaw_to_compass_deg(yaw)
    assert 0.0 <= h <= 360.0  # the strict upper bound is checked by the test above
    assert circ_close(geo.compass_deg_to_enu_yaw(h), yaw, tol=1e-8)


@fast
@given(st.floats(min_value=-720.0, max_value=720.0))
def test_yaw_of_compass_round_trip(heading: float) -> None:
    y = geo.compass_deg_to_enu_yaw(heading)
    assert -PI < y <= PI
    h = geo.enu_yaw_to_compass_deg(y)
    assert circ_close(math.radians(h), math.radians(heading), tol=1e-8)


@pytest.mark.parametrize(
    ("ned", "enu"),
    [(0.0, PI / 2), (PI / 2, 0.0), (PI, -PI / 2), (-PI / 2, PI), (PI / 4, PI / 4)],
)
def test_ned_yaw_to_enu_yaw(ned: float, enu: float) -> None:
    assert geo.ned_yaw_to_enu_yaw(ned) == pytest.approx(enu, abs=1e-9)
    assert circ_close(geo.enu_yaw_to_ned_yaw(enu), ned)


@fast
@given(finite_angles)
def test_ned_enu_round_trip_and_matches_compass(yaw_ned: float) -> None:
    enu = geo.ned_yaw_to_enu_yaw(yaw_ned)
    assert -PI < enu <= PI
    back = geo.enu_yaw_to_ned_yaw(enu)
    assert -PI < back <= PI
    assert circ_close(back, yaw_ned, tol=1e-8)
    # NED yaw is the compass heading in radians.
    assert circ_close(enu, geo.compass_deg_to_enu_yaw(math.degrees(yaw_ned)), tol=1e-8)


# --------------------------------------------------------------------------- body <-> ENU


@pytest.mark.parametrize(
    ("yaw", "forward_enu", "left_enu"),
    [
        (0.0, (1.0, 0.0), (0.0, 1.0)),  # facing east: left is north
        (PI / 2, (0.0, 1.0), (-1.0, 0.0)),  # facing north: left is west
        (PI, (-1.0, 0.0), (0.0, -1.0)),  # facing west: left is south
        (-PI / 2, (0.0, -1.0), (1.0, 0.0)),  # facing south: left is east
    ],
)
def test_body_to_enu_axes(
    yaw: float, forward_enu: tuple[float, float], left_enu: tuple[float, float]
) -> None:
    x, y = 10.0, -20.0
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [2.0, 0.0]])
    out = geo.body_to_enu(pts, x, y, yaw)
    assert out.shape == (4, 2)
    np.testing.assert_allclose(out[0], (x, y), atol=1e-12)
    np.testing.assert_allclose(out[1], (x + forward_enu[0], y + forward_enu[1]), atol=1e-12)
    np.testing.assert_allclose(out[2], (x + left_enu[0], y + left_enu[1]), atol=1e-12)
    np.testing.assert_allclose(out[3], (x + 2 * forward_enu[0], y + 2 * forward_enu[1]), atol=1e-12)
    back = geo.enu_to_body(out, x, y, yaw)
    np.testing.assert_allclose(back, pts, atol=1e-12)


def test_body_to_enu_45_degrees() -> None:
    # Facing north-east, a point 2 m ahead and 2 m left is sqrt(8) m due north.
    out = geo.body_to_enu([2.0, 2.0], 0.0, 0.0, PI / 4)
    assert out.shape == (1, 2)
    np.testing.assert_allclose(out[0], (0.0, math.sqrt(8.0)), atol=1e-12)


def test_body_points_with_z_keep_xy_only() -> None:
    out = geo.body_to_enu([[1.0, 0.0, 5.0], [0.0, 1.0, -3.0]], 1.0, 1.0, 0.0)
    assert out.shape == (2, 2)
    np.testing.assert_allclose(out, [[2.0, 1.0], [1.0, 2.0]], atol=1e-12)


coords = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False, allow_infinity=False)


@fast
@given(
    st.lists(st.tuples(coords, coords), min_size=1, max_size=8),
    coords,
    coords,
    st.floats(min_value=-10.0, max_value=10.0),
)
def test_body_enu_inverse_and_rigid(
    pts: list[tuple[float, float]], x: float, y: float, yaw: float
) -> None:
    p = np.array(pts)
    e = geo.body_to_enu(p, x, y, yaw)
    np.testing.assert_allclose(geo.enu_to_body(e, x, y, yaw), p, atol=1e-7)
    # Rotation + translation keeps distances to the boat.
    np.testing.assert_allclose(
        np.hypot(e[:, 0] - x, e[:, 1] - y), np.hypot(p[:, 0], p[:, 1]), atol=1e-7
    )
    b = geo.enu_to_body(p, x, y, yaw)
    np.testing.assert_allclose(geo.body_to_enu(b, x, y, yaw), p, atol=1e-7)


# --------------------------------------------------------------------------- geodetic <-> ENU


@pytest.mark.parametrize(
    "kwargs",
    [
        {"lat0": 90.5, "lon0": 0.0},
        {"lat0": -91.0, "lon0": 0.0},
        {"lat0": 0.0, "lon0": 180.5},
        {"lat0": 0.0, "lon0": -181.0},
        {"lat0": math.nan, "lon0": 0.0},
        {"lat0": 0.0, "lon0": math.inf},
        {"lat0": 0.0, "lon0": 0.0, "alt0": math.nan},
    ],
)
def test_origin_refuses_bad_values(kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        Origin(**kwargs)


def test_origin_accepts_limits() -> None:
    Origin(90.0, 180.0)
    Origin(-90.0, -180.0, -50.0)


def test_origin_maps_to_zero() -> None:
    o = Origin(47.37, 8.54, 400.0)
    e, n, u = geo.geodetic_to_enu(47.37, 8.54, 400.0, o)
    assert abs(float(e)) < 1e-6 and abs(float(n)) < 1e-6 and abs(float(u)) < 1e-6


def test_small_step_north_is_meridian_degree() -> None:
    o = Origin(45.0, 10.0)
    e, n, u = geo.geodetic_to_enu(45.01, 10.0, 0.0, o)
    # 1 deg of latitude is 111.0-111.7 km, so 0.01 deg is 1110-1117 m due north.
    assert 1110.0 <= float(n) <= 1117.0
    assert abs(float(e)) < 1e-3
    # The ellipsoid curves away below the tangent plane: u ~ -d^2 / (2 R) ~ -0.097 m.
    assert float(u) == pytest.approx(-(1111.0**2) / (2 * 6.371e6), abs=0.01)


@pytest.mark.parametrize("lat0", [0.0, 30.0, 60.0, -45.0])
def test_small_step_east_is_parallel_degree(lat0: float) -> None:
    o = Origin(lat0, -70.0)
    e, n, _ = geo.geodetic_to_enu(lat0, -70.0 + 0.01, 0.0, o)
    expected = 0.01 * 111_320.0 * math.cos(math.radians(lat0))
    assert float(e) == pytest.approx(expected, rel=5e-3)
    # Along a parallel the point drifts slightly north of the tangent plane's east axis
    # away from the equator, but only by centimetres over ~1 km.
    assert abs(float(n)) < 0.1


def test_signs_south_west_and_up() -> None:
    o = Origin(-33.86, 151.21, 10.0)
    e, n, u = geo.geodetic_to_enu(-33.87, 151.20, 10.0, o)
    assert float(e) < 0 and float(n) < 0
    e, n, u = geo.geodetic_to_enu(-33.86, 151.21, 25.0, o)
    assert float(u) == pytest.approx(15.0, abs=1e-6)
    assert abs(float(e)) < 1e-6 and abs(float(n)) < 1e-6


def test_enu_to_geodetic_known_offsets() -> None:
    o = Origin(0.0, 0.0)
    # Equator: 1 deg of longitude is 2 pi a / 360 = 111 319.49 m (a = 6 378 137 m).
    deg_m = 2 * math.pi * 6_378_137.0 / 360.0
    lat, lon, alt = geo.enu_to_geodetic(deg_m * 0.01, 0.0, 0.0, o)
    assert float(lon) == pytest.approx(0.01, abs=1e-6)
    assert float(lat) == pytest.approx(0.0, abs=1e-9)
    # Moving along the tangent plane rises above the ellipsoid by ~d^2 / (2 a).
    assert float(alt) == pytest.approx((deg_m * 0.01) ** 2 / (2 * 6_378_137.0), abs=0.01)


def test_geodetic_vectorised() -> None:
    o = Origin(52.0, 4.0)
    lat = np.array([52.0, 52.001, 52.002])
    lon = np.array([4.0, 4.0, 4.001])
    e, n, u = geo.geodetic_to_enu(lat, lon, np.zeros(3), o)
    assert e.shape == n.shape == u.shape == (3,)
    assert n[0] == pytest.approx(0.0, abs=1e-6)
    assert n[1] == pytest.approx(111.2, abs=0.5)
    assert n[2] == pytest.approx(2 * 111.2, abs=1.0)
    assert e[2] == pytest.approx(111.32 * math.cos(math.radians(52.0)), rel=5e-3)
    lat2, lon2, alt2 = geo.enu_to_geodetic(e, n, u, o)
    np.testing.assert_allclose(lat2, lat, atol=1e-9)
    np.testing.assert_allclose(lon2, lon, atol=1e-9)
    np.testing.assert_allclose(alt2, 0.0, atol=1e-3)


offset = st.floats(min_value=-5000.0, max_value=5000.0)
origins = st.builds(
    Origin,
    st.floats(min_value=-80.0, max_value=80.0),
    st.floats(min_value=-180.0, max_value=180.0),
    st.floats(min_value=-100.0, max_value=3000.0),
)


@fast
@given(origins, offset, offset, st.floats(min_value=-50.0, max_value=50.0))
def test_enu_geodetic_enu_round_trip_within_1mm(o: Origin, e: float, n: float, u: float) -> None:
    lat, lon, alt = geo.enu_to_geodetic(e, n, u, o)
    e2, n2, u2 = geo.geodetic_to_enu(lat, lon, alt, o)
    assert abs(float(e2) - e) < 1e-3
    assert abs(float(n2) - n) < 1e-3
    assert abs(float(u2) - u) < 1e-3


@fast
@given(
    origins,
    st.floats(min_value=-0.04, max_value=0.04),
    st.floats(min_value=-0.04, max_value=0.04),
    st.floats(min_value=-50.0, max_value=50.0),
)
def test_geodetic_enu_geodetic_round_trip_within_1mm(
    o: Origin, dlat: float, dlon: float, dalt: float
) -> None:
    lat, lon, alt = o.lat0 + dlat, o.lon0 + dlon, o.alt0 + dalt
    e, n, u = geo.geodetic_to_enu(lat, lon, alt, o)
    lat2, lon2, alt2 = geo.enu_to_geodetic(e, n, u, o)
    # Angular error converted to metres (1 deg ~ 111.3 km; longitude wraps at +-180).
    dlon_deg = (float(lon2) - lon + 180.0) % 360.0 - 180.0
    err_n = (float(lat2) - lat) * 111_320.0
    err_e = dlon_deg * 111_320.0 * math.cos(math.radians(lat))
    assert abs(err_n) < 1e-3
    assert abs(err_e) < 1e-3
    assert abs(float(alt2) - alt) < 1e-3
