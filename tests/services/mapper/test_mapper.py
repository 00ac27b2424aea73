"""The mapper core against test-side geometry: waterline and sonar land where the DESIGN
frames put them, free space stays free, far points change nothing, decay and dilation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from support.mapper_geometry import (
    CAM_FWD,
    RES,
    SONAR_FWD,
    W,
    cell,
    column_bearing_flu,
    flu_to_enu,
    grid_origin,
    occupied_u8,
    wall_waterline,
)

from common import vehicle
from services.mapper.mapper import (
    CameraModel,
    MapParams,
    Mapper,
    SensorGeometry,
    SonarLogOdds,
    SonarModel,
)
from services.mapper.poses import Pose

# The Heron's description: the camera at CAM_FWD, the Ping360 at SONAR_FWD (mapper_geometry).
HERON = SensorGeometry.from_vehicle(vehicle.load("heron"))

OCC = occupied_u8(0.65)


def test_wall_lands_at_its_enu_place_after_move_and_turn() -> None:
    m = Mapper(None, HERON)
    # Start at the origin, then the boat moves 4 m east, 3 m north and turns to 0.6 rad.
    m.recenter(0.0, 0.0)
    pose = (4.0, 3.0, 0.6)
    m.recenter(pose[0], pose[1])
    origin = grid_origin(pose[0], pose[1])
    assert m.grid.origin == origin
    state, pts, enu = wall_waterline(pose, wall_x=14.0)
    st = m.integrate_waterline(state, pts, Pose(*pose))
    assert st.hits == int((state == 0).sum()) > 300
    prob = m.output()
    inside = []
    for px, py in enu[state == 0]:
        r, c = cell(origin, px, py)
        if 0 <= r < 80 and 0 <= c < 80:
            inside.append((r, c))
            assert prob[r, c] >= OCC, (px, py, prob[r, c])
    assert len(inside) > 200
    # Raw camera evidence: every occupied cell within 1 cell (the hit halo) of the wall.
    rows, cols = np.nonzero(m.grid.layers[0] > 0)
    xc = origin[0] + (cols + 0.5) * RES
    assert np.all(np.abs(xc - 14.0) <= 1.5 * RES + 1e-9)
    # Published grid: also within the default dilation (0.5 m) of that.
    rows, cols = np.nonzero(prob >= OCC)
    xc = origin[0] + (cols + 0.5) * RES
    assert np.all(np.abs(xc - 14.0) <= 2.5 * RES + 1e-9)


def test_free_along_rays_stays_free_over_scans() -> None:
    m = Mapper(None, HERON)
    pose = (-2.0, 5.0, -0.4)
    m.recenter(pose[0], pose[1])
    origin = grid_origin(pose[0], pose[1])
    state, pts, enu = wall_waterline(pose, wall_x=11.0)
    cam = flu_to_enu([[CAM_FWD, 0.0]], *pose)[0]
    for _ in range(5):
        m.integrate_waterline(state, pts, Pose(*pose))
    prob = m.output()
    checked = 0
    for k in np.flatnonzero(state == 0)[::20]:
        for f in (0.25, 0.5, 0.75):
            q = cam + f * (enu[k] - cam)
            r, c = cell(origin, *q)
            if 0 <= r < 80 and 0 <= c < 80:
                assert prob[r, c] < 100, (f, q, prob[r, c])
                checked += 1
    assert checked > 50
    # FREE columns (no wall there: bearing beyond the wall's end) clear along their bearing.
    free_cols = np.flatnonzero(state == 1)
    assert free_cols.size
    th = pose[2] + column_bearing_flu(free_cols[len(free_cols) // 2])
    q = cam + 8.0 * np.array([math.cos(th), math.sin(th)])
    r, c = cell(origin, *q)
    assert prob[r, c] < 100


def test_free_column_bearing_comes_from_intrinsics() -> None:
    for width in (W, 320):  # also a decimated waterline: columns map proportionally
        m = Mapper(None, HERON)
        state = np.full(width, 2, np.uint8)  # INVALID: nothing
        pts = np.full((width, 3), np.nan, np.float32)
        col = width // 6
        state[col] = 1
        m.integrate_waterline(state, pts, Pose(0.0, 0.0, 0.0))
        b = float(column_bearing_flu(col, width))  # ~ +44 deg (to port)
        assert b > math.radians(40)
        layer = m.grid.layers[0]
        origin = grid_origin(0.0, 0.0)
        for d in (4.0, 9.0, 15.0):
            r, c = cell(origin, CAM_FWD + d * math.cos(b), d * math.sin(b))
            assert layer[r, c] < 0
            for off in (math.radians(8), -math.radians(8)):
                r, c = cell(origin, CAM_FWD + d * math.cos(b + off), d * math.sin(b + off))
                assert layer[r, c] == 0
        assert not (layer > 0).any()


def test_invalid_columns_and_point_beyond_max_range_change_nothing() -> None:
    p = MapParams(camera=CameraModel(max_range_m=15.0))
    m = Mapper(p, HERON)
    state = np.full(W, 2, np.uint8)
    pts = np.full((W, 3), np.nan, np.float32)
    m.integrate_waterline(state, pts, Pose(0.0, 0.0, 0.0))
    assert not m.grid.layers.any()
    c = W // 2  # straight ahead
    state[c] = 0
    pts[c] = (CAM_FWD + 17.0, 0.0, 0.0)  # 17 m from the camera > 15 m
    before = m.output()
    st = m.integrate_waterline(state, pts, Pose(0.0, 0.0, 0.0))
    assert st.far == 1 and st.hits == 0
    assert not m.grid.layers.any()
    assert np.array_equal(m.output(), before) and (before == 128).all()
    pts[c] = (CAM_FWD + 14.0, 0.0, 0.0)  # within range: it counts
    m.integrate_waterline(state, pts, Pose(0.0, 0.0, 0.0))
    r, cc = cell(grid_origin(0, 0), CAM_FWD + 14.0, 0.0)
    assert m.output()[r, cc] >= OCC
    # A HIT column without a point is bad, and ignored.
    state[c + 1] = 0
    st = m.integrate_waterline(state, pts, Pose(0.0, 0.0, 0.0))
    assert st.bad == 1 and st.hits == 1


def test_sonar_obstacle_and_clear_angles_from_the_bow() -> None:
    m = Mapper(None, HERON)
    pose = (10.0, -6.0, math.pi / 2)  # facing north
    m.recenter(pose[0], pose[1])
    origin = grid_origin(pose[0], pose[1])
    # An obstacle 8 m ahead and 3 m to port (FLU); the beam at +30 deg is clear to 12 m.
    obs = np.array([[8.0, 3.0]], np.float32)
    a = math.radians(30)
    m.integrate_sonar(obs, np.array([a], np.float32), 12.0, Pose(*pose))
    prob = m.output()
    ox, oy = flu_to_enu(obs, *pose)[0]
    assert (ox, oy) == pytest.approx((10.0 - 3.0, -6.0 + 8.0))  # FLU (8, 3) facing north
    assert prob[cell(origin, ox, oy)] >= OCC
    son = flu_to_enu([[SONAR_FWD, 0.0]], *pose)[0]
    th = pose[2] + a
    for d in (3.0, 7.0, 11.0):
        q = son + d * np.array([math.cos(th), math.sin(th)])
        assert m.grid.layers[1][cell(origin, *q)] < 0
    for d in (0.5, 1.5):  # the blind zone (2.5 m) stays unknown
        q = son + d * np.array([math.cos(th), math.sin(th)])
        assert m.grid.layers[1][cell(origin, *q)] == 0
    q = son + 13.5 * np.array([math.cos(th), math.sin(th)])  # past clear_range
    assert m.grid.layers[1][cell(origin, *q)] == 0
    assert not m.grid.layers[0].any()  # the camera layer is untouched
    far = np.array([[40.0, 0.0]], np.float32)  # beyond sonar.max_range_m (30 m)
    st = m.integrate_sonar(far, np.zeros(0, np.float32), 0.0, Pose(*pose))
    assert st.far == 1 and st.hits == 0


def test_moved_obstacle_decays_away_in_the_configured_time() -> None:
    lam, clamp = 0.5, 3.5
    p = MapParams(sonar=SonarModel(log_odds=SonarLogOdds(clamp_max=clamp, decay_per_s=lam)))
    m = Mapper(p, HERON)
    pose = Pose(0.0, 0.0, 0.0)
    origin = grid_origin(0, 0)
    a, b = np.array([[6.0, 2.0]], np.float32), np.array([[6.0, -4.0]], np.float32)
    t = 100.0
    m.decay_to(t)
    for _ in range(20):  # 20 pings at 50 Hz: saturated at clamp_max
        t += 0.02
        m.decay_to(t)
        m.integrate_sonar(a, np.zeros(0, np.float32), 0.0, pose)
    ca = cell(origin, *flu_to_enu(a, *pose)[0])
    cb = cell(origin, *flu_to_enu(b, *pose)[0])
    assert m.output()[ca] >= OCC
    # The obstacle moves to b; nothing looks at a again. Expected: L(t) = clamp e^{-lam t}
    # drops below logit(0.65) after ln(clamp / logit(0.65)) / lam.
    expect = math.log(clamp / math.log(0.65 / 0.35)) / lam
    t0, gone = t, None
    while t - t0 < 3 * expect:
        t += 0.1
        m.decay_to(t)
        m.integrate_sonar(b, np.zeros(0, np.float32), 0.0, pose)
        out = m.output()
        assert out[cb] >= OCC
        if gone is None and out[ca] < OCC:
            gone = t - t0
    assert gone is not None and abs(gone - expect) <= 0.25, (gone, expect)
    assert abs(int(m.output()[ca]) - 128) <= 8  # back to (almost) unknown


def _saturated_point_grid(depth: float | None) -> tuple[np.ndarray, tuple[int, int]]:
    m = Mapper(None, HERON)  # shadow_fill_m 0 by default: the echo's cell only
    pt = np.array([[9.0, -1.0]], np.float32)
    for _ in range(10):
        m.integrate_sonar(pt, np.zeros(0, np.float32), 0.0, Pose(0.0, 0.0, 0.0))
    return m.output(depth), cell(grid_origin(0, 0), 9.0, -1.0)


def _expected_obstacle(centre: tuple[int, int], radius_m: float) -> set[tuple[int, int]]:
    """A hit marks its 3×3 block; the 3×3 median keeps the plus (centre + 4 neighbours,
    the corners see only 4 of 9 occupied); the disk dilation adds every cell whose centre is
    within the radius (in cells) of a plus cell."""
    r0, c0 = centre
    plus = [(r0, c0), (r0 + 1, c0), (r0 - 1, c0), (r0, c0 + 1), (r0, c0 - 1)]
    k = round(radius_m / RES)
    out = set()
    for r, c in plus:
        for dr in range(-k, k + 1):
            for dc in range(-k, k + 1):
                if dr * dr + dc * dc <= k * k:
                    out.add((r + dr, c + dc))
    return out


def test_dilation_grows_in_shallow_water() -> None:
    # r = min(2.0, 0.5 + 1.0 * max(0, 2.0 - depth)) (the config docstring's formula).
    cases = {None: 0.5, 6.0: 0.5, 1.5: 1.0, 1.0: 1.5, 0.3: 2.0}
    sizes = []
    for depth, radius in cases.items():
        prob, centre = _saturated_point_grid(depth)
        got = set(zip(*np.nonzero(prob >= OCC), strict=True))
        got = {(int(r), int(c)) for r, c in got}
        assert got == _expected_obstacle(centre, radius), depth
        sizes.append(len(got))
    assert sizes[1] < sizes[2] < sizes[3] < sizes[4]


def test_grid_roll_moves_cell_values_by_whole_cells() -> None:
    m = Mapper(None, HERON)
    pt = np.array([[5.0, 5.0]], np.float32)
    m.integrate_sonar(pt, np.zeros(0, np.float32), 0.0, Pose(0.0, 0.0, 0.0))
    before, o0 = m.output(), m.grid.origin
    # The boat drifts 3.2 m east and 1.1 m south: whole-cell shift (6, -3).
    m.recenter(3.2, -1.1)
    o1 = m.grid.origin
    assert o1 == grid_origin(3.2, -1.1)
    dcol, drow = round((o1[0] - o0[0]) / RES), round((o1[1] - o0[1]) / RES)
    assert (dcol, drow) == (6, -3)
    after = m.output()
    assert np.array_equal(after[3:, : 80 - 6], before[: 80 - 3, 6:])
    assert after[cell(o1, 5.0, 5.0)] == before[cell(o0, 5.0, 5.0)] >= OCC


def test_sonar_rock_under_open_water_stays_occupied() -> None:
    """The camera sees open water over a submerged rock; one confirmed sonar point there
    still makes it occupied: sonar hit (+2.0) + camera free clamp (-1.0) = +1.0 > logit 0.65."""
    m = Mapper(None, HERON)
    pose = Pose(0.0, 0.0, 0.0)
    origin = grid_origin(0, 0)
    state = np.full(W, 1, np.uint8)  # water to the horizon in every column
    pts = np.full((W, 3), np.nan, np.float32)
    for _ in range(10):
        m.integrate_waterline(state, pts, pose)
    rock = (SONAR_FWD + 7.0, 1.0)
    rc = cell(origin, *rock)
    assert m.output()[rc] < 128
    assert 2.0 - 1.0 > math.log(0.65 / 0.35)
    m.integrate_sonar(np.array([rock], np.float32), np.zeros(1, np.float32), 7.0, pose)
    assert m.output()[rc] >= OCC
    # And the other way round: a shore the camera sees over water the sonar holds free
    # is occupied after two frames (2 x 0.85 - 1.0 = 0.7 > 0.62).
    m2 = Mapper(None, HERON)
    for _ in range(10):
        m2.integrate_sonar(np.zeros((0, 2), np.float32), np.zeros(1, np.float32), 20.0, pose)
    c = W // 2
    st = np.full(W, 2, np.uint8)
    st[c] = 0
    p2 = np.full((W, 3), np.nan, np.float32)
    p2[c] = (CAM_FWD + 10.0, 0.0, 0.0)
    sc = cell(origin, CAM_FWD + 10.0, 0.0)
    m2.integrate_waterline(st, p2, pose)
    assert m2.output()[sc] < OCC
    m2.integrate_waterline(st, p2, pose)
    assert m2.output()[sc] >= OCC


SKIFF_TOML = "[camera]\nforward_m = 0.5\nleft_m = 0.0\n[ping360]\nforward_m = 1.0\n"


def free_cells_ahead(layer: np.ndarray, origin: tuple[float, float], y: float) -> np.ndarray:
    """ENU x of the lower edges of the free cells (log-odds < 0) on the row holding y."""
    r = math.floor((y - origin[1]) / RES)
    cols = np.flatnonzero(layer[r] < 0)
    return origin[0] + cols * RES


@pytest.mark.parametrize("name", ["heron", "skiff"])
def test_ray_origins_follow_the_vehicle_description(name: str, tmp_path) -> None:  # noqa: ANN001
    """The camera's and the Ping360's rays start where the description puts them: free
    space ahead begins in the cell of the camera (a FREE column) and in the cell of head +
    blind zone (a clear sonar angle), and a clear ray ends at head + clear range."""
    if name == "skiff":
        (tmp_path / "skiff.toml").write_text(SKIFF_TOML)
        name = str(tmp_path / "skiff.toml")
    v = vehicle.load(name)
    geo = SensorGeometry.from_vehicle(v)
    assert (geo.camera_x_m, geo.sonar_x_m) == (v.camera.forward_m, v.ping360.forward_m)
    x0, y0 = 0.25, 0.25  # mid-cell, so that a 0.4 m shift moves every edge by one cell
    m = Mapper(None, geo)
    m.recenter(x0, y0)
    origin = grid_origin(x0, y0)
    pose = Pose(x0, y0, 0.0)
    m.integrate_sonar(np.zeros((0, 2), np.float32), np.zeros(1, np.float32), 10.0, pose)
    edges = free_cells_ahead(m.grid.layers[1], origin, y0)
    head = x0 + v.ping360.forward_m
    blind = MapParams().sonar.blind_range_m
    assert edges.min() == math.floor((head + blind) / RES) * RES
    last = head + 10.0 - 0.25  # the last sample strictly before the end (0.25 m steps)
    assert edges.max() == math.floor(last / RES) * RES
    state = np.full(W, 2, np.uint8)
    state[W // 2] = 1  # one FREE column, straight ahead
    m.integrate_waterline(state, np.full((W, 3), np.nan, np.float32), pose)
    cam_edges = free_cells_ahead(m.grid.layers[0], origin, y0)
    assert cam_edges.min() == math.floor((x0 + v.camera.forward_m) / RES) * RES


def test_an_echo_occupies_its_beam_behind_it_to_the_shadow_fill_depth() -> None:
    # a submerged rock's near face 9 m ahead of the head: its body (the shadow) lies behind
    m = Mapper(MapParams(sonar=SonarModel(shadow_fill_m=1.0)), HERON)  # off by default
    pose = Pose(0.0, 0.0, 0.0)
    origin = grid_origin(0, 0)
    echo = np.array([[SONAR_FWD + 9.0, 0.0]], np.float32)
    st = m.integrate_sonar(echo, np.zeros(0, np.float32), 0.0, pose)
    assert st.hits == 1  # the message's points, not the filled ones
    sonar = m.grid.layers[1]
    for d in (9.0, 9.5, 10.0):  # the echo, the body behind it
        assert sonar[cell(origin, SONAR_FWD + d + 0.1, 0.0)] > 0, d
    assert sonar[cell(origin, SONAR_FWD + 11.6, 0.0)] == 0  # past the fill and its halo
    assert sonar[cell(origin, SONAR_FWD + 7.4, 0.0)] == 0  # in front: untouched
    # without the fill (the default) only the echo's 3x3 block
    m0 = Mapper(None, HERON)
    m0.integrate_sonar(echo, np.zeros(0, np.float32), 0.0, pose)
    assert m0.grid.layers[1][cell(origin, SONAR_FWD + 10.6, 0.0)] == 0
    assert np.count_nonzero(m0.grid.layers[1]) < np.count_nonzero(sonar)
    # seen clear from the side (a beam across the filled cells), they are cleared
    side = Pose(SONAR_FWD + 10.5, -6.0, math.pi / 2)  # facing north, 6 m south of them
    for _ in range(10):  # a miss is -0.4 against the hit's +2.0
        m.integrate_sonar(np.zeros((0, 2), np.float32), np.zeros(1, np.float32), 12.0, side)
    assert sonar[cell(origin, SONAR_FWD + 10.5, 0.1)] < 0


def test_shadow_filled_steps_along_each_beam_away_from_the_head() -> None:
    from services.mapper.mapper import shadow_filled

    pts = np.array([[3.0, 4.0], [0.0, -2.0]])  # 5 m and 2 m from a head at the origin
    out = shadow_filled(pts, (0.0, 0.0), 1.0, 0.25)
    assert out.shape == (2 + 2 * 4, 2)
    np.testing.assert_allclose(out[:2], pts)
    r = np.hypot(out[:, 0], out[:, 1])
    np.testing.assert_allclose(np.sort(r[2:6]), [5.25, 5.5, 5.75, 6.0])  # on the first beam
    np.testing.assert_allclose(np.arctan2(out[2:6, 1], out[2:6, 0]), math.atan2(4, 3))
    np.testing.assert_allclose(out[6:, 0], 0.0)
    np.testing.assert_allclose(np.sort(out[6:, 1]), [-3.0, -2.75, -2.5, -2.25])
    assert shadow_filled(pts, (0.0, 0.0), 0.0, 0.25).shape == (2, 2)
    with pytest.raises(ValueError, match="shadow_fill_m"):
        SonarModel(shadow_fill_m=-1.0)
