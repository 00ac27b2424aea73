"""sim.boat: 3-DOF catamaran dynamics, thrusters, external forces and contact."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.geo import Origin
from mission.graph import MissionGraph
from sim.boat import Boat, BoatConfig, BoatState, integrate, thrust_force
from sim.world import Grid, Patch, WaveZone, Wind, World

DT = 0.05


def make_world(
    land_x: float | None = None,
    patches: list[Patch] | None = None,
    waves: list[WaveZone] | None = None,
    half: float = 150.0,
    res: float = 1.0,
) -> World:
    """A square lake of ±``half`` m, all water, or land where x >= ``land_x``."""
    n = int(2 * half / res)
    water = np.ones((n, n), bool)
    if land_x is not None:
        xs = -half + (np.arange(n) + 0.5) * res
        water[:, xs >= land_x] = False
    depth = np.where(water, 5.0, 0.0).astype(np.float32)
    graph = MissionGraph(n_nodes=1, start=0, targets=(), edges=(), stochastic_edges=())
    return World(
        graph=graph,
        origin=Origin(46.96, 9.01),
        grid=Grid(-half, -half, res, water, depth),
        blocked={},
        patches=patches or [],
        waves=waves or [],
    )


def run(boat: Boat, seconds: float, left: float, right: float, **kw) -> list[BoatState]:
    out = []
    for _ in range(round(seconds / DT)):
        out.append(boat.step(DT, left, right, **kw))
    return out


def steady_speed(left: float = 1.0, right: float = 1.0, seconds: float = 30.0, **kw) -> float:
    b = Boat()
    run(b, seconds, left, right, **kw)
    return b.speed


def fit_circle(xy: np.ndarray) -> tuple[float, float, float]:
    """Least-squares (Kasa) circle: centre x, centre y, radius."""
    A = np.column_stack([2 * xy, np.ones(len(xy))])
    c, *_ = np.linalg.lstsq(A, (xy**2).sum(1), rcond=None)
    return float(c[0]), float(c[1]), float(math.sqrt(c[2] + c[0] ** 2 + c[1] ** 2))


# ---------------------------------------------------------------------- thrusters


def test_thrust_force_clipped_asymmetric_and_vectorised():
    cfg = BoatConfig()
    assert thrust_force(1.0) == pytest.approx(cfg.max_thrust_n)
    assert thrust_force(5.0) == pytest.approx(cfg.max_thrust_n)
    assert thrust_force(-1.0) == pytest.approx(-cfg.reverse_fraction * cfg.max_thrust_n)
    assert thrust_force(-7.0) == thrust_force(-1.0)
    assert thrust_force(0.0) == 0.0
    f = thrust_force(np.array([-1.0, -0.5, 0.0, 0.5, 1.0]))
    assert isinstance(f, np.ndarray) and np.all(np.diff(f) > 0)
    db = BoatConfig(deadband=0.1)
    assert thrust_force(0.09, db) == 0.0 and thrust_force(-0.09, db) == 0.0
    assert thrust_force(1.0, db) == pytest.approx(db.max_thrust_n)


def test_thruster_lag_first_order():
    cfg = BoatConfig()
    s = BoatState()
    t = 0.0
    while t < cfg.thruster_tau_s - 1e-9:
        s = integrate(cfg, s, 0.01, 1.0, -1.0)
        t += 0.01
    assert s.left == pytest.approx(1 - math.exp(-1), abs=1e-6)
    assert s.right == pytest.approx(-(1 - math.exp(-1)), abs=1e-6)


def test_hull_outline_covers_rectangle():
    cfg = BoatConfig()
    p = cfg.hull_outline()
    assert np.abs(p[:, 0]).max() == pytest.approx(cfg.length_m / 2)
    assert np.abs(p[:, 1]).max() == pytest.approx(cfg.width_m / 2)
    d = np.hypot(*np.diff(np.vstack([p, p[:1]]), axis=0).T)
    assert d.max() <= cfg.hull_spacing_m + 1e-9 and len(np.unique(p, axis=0)) == len(p)


# ---------------------------------------------------------------------- speed


def test_top_speed_forward_reverse_and_coasting():
    fwd = steady_speed(1.0, 1.0)
    assert fwd == pytest.approx(1.2, abs=0.1)
    # Same in an all-water world.
    assert steady_speed(1.0, 1.0, world=make_world()) == pytest.approx(fwd, abs=1e-9)
    rev = steady_speed(-1.0, -1.0)
    assert rev < 0 and abs(rev) < fwd - 0.1
    b = Boat()
    run(b, 30, 1, 1)
    states = run(b, 30, 0, 0)
    speeds = [s.u for s in states]
    assert np.all(np.diff(speeds) <= 1e-12)  # monotone deceleration
    assert abs(b.speed) < 0.02
    # Straight-ahead: no sideways motion or turning.
    assert b.y == pytest.approx(0.0, abs=1e-9) and b.yaw == pytest.approx(0.0, abs=1e-12)


def test_heading_and_velocity_world():
    b = Boat(x=3.0, y=-2.0, yaw=math.pi / 2)
    run(b, 20, 1, 1)
    vx, vy = b.velocity_world()
    assert vx == pytest.approx(0.0, abs=1e-9) and vy == pytest.approx(b.speed)
    assert b.x == pytest.approx(3.0, abs=1e-9) and b.y > 15


# ---------------------------------------------------------------------- turning


def test_spin_in_place():
    # Right forward, left reverse → CCW (yaw increases). Reverse is weaker, so full
    # differential leaves a small net surge: the centre moves on a small circle.
    b = Boat()
    yaws, drift = [], 0.0
    for s in run(b, 2.0, -1.0, 1.0):
        yaws.append(s.yaw)
        drift = max(drift, math.hypot(s.x, s.y))
    assert np.all(np.diff(yaws) > 0) and yaws[-1] > 0.5
    for s in run(b, 20.0, -1.0, 1.0):
        drift = max(drift, math.hypot(s.x, s.y))
    assert b.state.r > 0.4
    assert drift < 1.2
    # Balanced forces (-1 reverse = -12 N, +0.6 forward = +12 N): a pure spin.
    b = Boat()
    states = run(b, 20.0, -1.0, 0.6)
    assert b.state.r > 0.3
    assert max(math.hypot(s.x, s.y) for s in states) < 0.05
    # Left forward, right reverse → CW.
    b = Boat()
    run(b, 5.0, 1.0, -1.0)
    assert b.state.r < -0.4


def turning_circle(left: float, right: float) -> tuple[float, BoatState]:
    b = Boat()
    run(b, 30, left, right)  # settle
    xy = np.array([(s.x, s.y) for s in run(b, 30, left, right)])
    _, _, radius = fit_circle(xy)
    return radius, b.state


def test_turning_circle_left_right_symmetric():
    radius, s = turning_circle(0.3, 1.0)
    assert s.r > 0  # left (CCW) turn
    assert 0.5 < radius < 20
    assert radius == pytest.approx(math.hypot(s.u, s.v) / s.r, rel=0.1)
    mradius, ms = turning_circle(1.0, 0.3)
    assert ms.r < 0
    assert mradius == pytest.approx(radius, rel=0.01)
    assert ms.v == pytest.approx(-s.v, rel=1e-6) and ms.u == pytest.approx(s.u, rel=1e-6)
    # Sway drifts outwards in a turn (to the right in a left turn).
    assert s.v < 0 < ms.v
    # A gentler differential turns wider.
    wide, _ = turning_circle(0.7, 1.0)
    assert wide > 1.5 * radius


def test_yaw_stays_wrapped():
    b = Boat(yaw=3.1)
    wrapped = 0
    prev = b.yaw
    for s in run(b, 40, -1.0, 1.0):
        assert -math.pi < s.yaw <= math.pi
        if s.yaw < prev - math.pi:
            wrapped += 1
        prev = s.yaw
    assert wrapped >= 3  # several full turns, each wrapped across ±pi
    assert -math.pi < Boat(yaw=-math.pi).yaw <= math.pi
    assert Boat(yaw=7.0).yaw == pytest.approx(7.0 - 2 * math.pi)


# ---------------------------------------------------------------------- contact


def hull_in_land(b: Boat, world: World) -> bool:
    p = b.hull_points()
    return bool(world.solid(p[:, 0], p[:, 1], b.cfg.draft_m).any())


def test_contact_wall_stop_back_away_and_second_collision():
    wall = 10.0
    w = make_world(land_x=wall, half=40.0)
    b = Boat(x=0.0, y=0.0, yaw=0.0)
    front = b.cfg.length_m / 2
    contact_seen = False
    for _ in range(round(20 / DT)):
        b.step(DT, 1.0, 1.0, world=w)
        assert not hull_in_land(b, w)
        assert b.x + front < wall
        contact_seen |= b.in_contact
    assert contact_seen and b.in_contact
    assert b.collisions == 1  # one sustained push, one collision
    assert b.x + front > wall - 0.05  # it did reach the wall
    assert abs(b.speed) < 0.05
    # Keep pushing: still in contact, still one collision, no progress.
    x_at_wall = b.x
    for _ in range(round(5 / DT)):
        b.step(DT, 1.0, 1.0, world=w)
        assert b.in_contact
    assert b.collisions == 1 and b.x <= x_at_wall + 1e-9
    # Back away.
    run(b, 4, -1.0, -1.0, world=w)
    assert b.x < x_at_wall - 1.0 and not b.in_contact and b.collisions == 1
    # Second approach.
    run(b, 15, 1.0, 1.0, world=w)
    assert b.in_contact and b.collisions == 2
    assert not hull_in_land(b, w)


def test_contact_oblique_slides_along_wall():
    wall = 10.0
    w = make_world(land_x=wall, half=40.0)
    b = Boat(x=5.0, y=0.0, yaw=math.radians(45))
    y_first = None
    for _ in range(round(20 / DT)):
        b.step(DT, 1.0, 1.0, world=w)
        assert not hull_in_land(b, w)
        if b.in_contact and y_first is None:
            y_first = b.y
    assert y_first is not None and b.collisions >= 1
    assert b.y > y_first + 1.0  # slid north along the wall instead of sticking


def test_submerged_rock_below_draft_is_harmless():
    from sim.world import Rock

    w = make_world(half=40.0)
    w.rocks = [Rock(5.0, 0.0, 1.0, -0.5), Rock(5.0, 8.0, 1.0, 0.2)]
    b = Boat()
    run(b, 10, 1.0, 1.0, world=w)
    assert b.collisions == 0 and b.x > 8
    b = Boat(x=0.0, y=8.0)
    run(b, 10, 1.0, 1.0, world=w)
    assert b.collisions == 1 and b.x < 5.0 - 1.0


# ---------------------------------------------------------------------- environment


def test_weed_patch_reduces_top_speed():
    open_speed = steady_speed(world=make_world())
    weed = make_world(patches=[Patch("weed", 0.0, 0.0, 100.0, 3.0)])
    weed_speed = steady_speed(world=weed)
    assert weed_speed < 0.75 * open_speed
    # Steady state: 3 (X_u U + X_uu U^2) = 40 N.
    cfg = BoatConfig()
    a, bq, c = 3 * cfg.x_uu, 3 * cfg.x_u, -2 * cfg.max_thrust_n
    assert weed_speed == pytest.approx((-bq + math.sqrt(bq * bq - 4 * a * c)) / (2 * a), rel=0.01)


def test_wind_from_ahead_slows_from_behind_speeds_up():
    rng = np.random.default_rng(0)
    base = steady_speed()
    # Boat heads east (yaw 0): wind from 90 deg (east) is a head wind, from 270 a tail wind.
    head = Wind(5.0, 90.0, 0.0, 10.0, rng)
    tail = Wind(5.0, 270.0, 0.0, 10.0, rng)
    assert steady_speed(wind=head) < base - 0.05
    assert steady_speed(wind=tail) > base + 0.02


def test_wave_zone_stops_progress():
    zone = WaveZone(0, 0.0, 0.0, 60.0, 0.0, 10.0, 150.0)  # push 150 N > 40 N thrust
    w = make_world(waves=[zone])
    b = Boat(x=-5.0, y=0.0)
    xs = [s.x for s in run(b, 40, 1.0, 1.0, world=w)]
    assert max(xs) < 1.0  # it cannot get into the zone past its edge
    assert max(xs) > -0.5  # but it did reach the edge
    free = Boat(x=-5.0, y=0.0)
    run(free, 40, 1.0, 1.0, world=make_world())
    assert free.x > 30
