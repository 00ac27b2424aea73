"""Station keeping: the pure module, the node holding the simulator's boat against the
wind once its path is gone, and the node driving it to a point it is asked to hold (a
one-point local path; the test owns the clock: ``step(t)``, ``Boat.step``)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from services.controller.node import ControllerConfig
from services.controller.prediction import Pose
from services.controller.station import StationConfig, StationKeeper
from sim.boat import Boat
from sim.world import Wind

K = 40


def test_latches_once_and_relatches_far_away() -> None:
    st = StationKeeper()
    assert st.hold(1.0, 2.0, 0.3) == Pose(1.0, 2.0, 0.3)
    assert st.hold(3.0, 2.0, 1.0) == Pose(1.0, 2.0, 0.3)  # 2 m off: the same point
    assert st.hold(6.5, 2.0, 1.0) == Pose(6.5, 2.0, 1.0)  # 5.5 m off: a boat moved by hand
    st.release()
    assert st.hold(0.0, 0.0, 0.0) == Pose(0.0, 0.0, 0.0) and st.latches == 3


def test_reference_is_the_point_facing_it_when_far_keeping_the_heading_near() -> None:
    st = StationKeeper()
    st.hold(0.0, 0.0, 0.0)
    ref = st.reference(Pose(-3.0, -3.0, 0.0), K)  # 4.2 m south-west: face north-east
    assert ref.states.shape == (K, 3) and np.all(ref.states[:, :2] == 0.0)
    assert np.allclose(ref.states[:, 2], math.pi / 4) and np.all(ref.controls == 0.0)
    assert ref.at_end and ref.cross_track == pytest.approx(math.hypot(3.0, 3.0))
    ref = st.reference(Pose(-1.0, 0.0, 0.2), K)  # 1 m: still facing (hysteresis) ...
    assert np.allclose(ref.states[:, 2], 0.0)
    ref = st.reference(Pose(-0.4, 0.0, 0.2), K)  # ... until within settle_m: own heading
    assert np.allclose(ref.states[:, 2], 0.2)
    ref = st.reference(Pose(-1.0, 0.0, 0.2), K)  # and not facing again below face_m
    assert np.allclose(ref.states[:, 2], 0.2)
    with pytest.raises(RuntimeError):
        StationKeeper().reference(Pose(0.0, 0.0, 0.0), K)


def test_a_given_point_is_latched_as_given_and_kept_while_it_is_the_same() -> None:
    st = StationKeeper()
    st.hold(0.0, 0.0, 0.0)  # latched where the boat is (a lost path) ...
    assert st.hold_at(30.0, 0.0, 0.5) == Pose(30.0, 0.0, 0.5)  # ... then asked: 30 m off
    st.reference(Pose(0.0, 0.0, 0.5), K)
    assert st.facing  # far from it: facing it
    assert st.hold_at(30.005, 0.004, 1.0) == Pose(30.0, 0.0, 0.5)  # within 1 cm: the same
    assert st.facing and st.latches == 2
    assert st.hold_at(30.02, 0.0, 1.0) == Pose(30.02, 0.0, 1.0)  # another point
    assert not st.facing and st.latches == 3
    # The boat's distance never relatches a given point (hold() would, beyond relatch_m).
    for x in (-20.0, 100.0):
        assert st.hold_at(30.02, 0.0, 0.0) == Pose(30.02, 0.0, 1.0)
        ref = st.reference(Pose(x, 0.0, 0.0), K)
        assert np.all(ref.states[:, :2] == [30.02, 0.0])
    assert st.latches == 3


def test_config_is_checked() -> None:
    with pytest.raises(ValueError):
        StationConfig(settle_m=2.0, face_m=1.5)


# -- the node, closed loop with the simulator's boat in the wind ---------------------------

DT = 0.1
EAST = [[0.0, 0.0], [60.0, 0.0]]
TRACK_S = 5.0  # tracking the path first, then the planner goes silent
HOLD_S = 60.0
RADIUS_M = 2.0


def drift_after_losing_the_path(rig: Any, seed: int) -> tuple[float, str]:
    """Track EAST for TRACK_S at 0.8 m/s in a gusty 5 m/s south-westerly, then publish no
    more paths: the largest distance (m) of the true boat, over the HOLD_S after the path
    went stale (stale_s = 1 s), from where it was then, and the health message then."""
    boat = Boat(x=0.0, y=0.0, yaw=0.0)
    wind = Wind(5.0, 225.0, 1.0, 8.0, np.random.default_rng(seed))
    t, where, message, far = 0.0, None, "", 0.0
    stale_at = TRACK_S + 1.0 + 1e-6  # the first step at which the last path is stale
    while t < stale_at + HOLD_S:
        if t < TRACK_S and round(t / DT) % 5 == 0:
            rig.path(t, EAST)
        s = boat.state
        rig.odom(t, x=s.x, y=s.y, yaw=s.yaw, v=s.u, omega=s.r)
        th = rig.step(t)
        if where is None and t >= stale_at:
            where, message = (s.x, s.y), rig.health.message
        if where is not None:
            far = max(far, math.hypot(s.x - where[0], s.y - where[1]))
        for _ in range(5):  # the wind's gusts at the boat's own substep
            wind.step(DT / 5)
            boat.step(DT / 5, th.left, th.right, wind=wind)
        t += DT
    return far, message


@pytest.mark.parametrize("seed", [3, 4])
def test_holds_station_against_the_wind_when_the_path_is_gone(make_rig: Any, seed: int) -> None:
    """Within RADIUS_M of where the path was lost for HOLD_S of wind; on zero thrust (the
    controller without station keeping) the same wind carries the boat away."""
    held, message = drift_after_losing_the_path(make_rig(), seed)
    print(f"seed {seed}: held within {held:.2f} m")
    assert held < RADIUS_M
    assert message == "local path stale (> 1 s): holding station"
    off = ControllerConfig(vehicle_description="heron-sim", station=StationConfig(enabled=False))
    drifted, _ = drift_after_losing_the_path(make_rig(off), seed)
    print(f"seed {seed}: zero thrust drifted {drifted:.1f} m")
    assert drifted > 3 * RADIUS_M


def test_a_one_point_local_path_is_driven_to_and_held(make_rig: Any) -> None:
    """The explicit hold: a one-point local path 3 m to the left of a boat at rest heading
    east. The boat turns to the point and goes, at most at the station speed, and then
    holds there, not where it was when the path came (calm water, the simulator's boat)."""
    rig = make_rig()
    boat = Boat(x=0.0, y=0.0, yaw=0.0)
    point = np.array([0.0, 3.0])
    t, dist = 0.0, []
    while t < 40.0:
        if round(t / DT) % 5 == 0:
            rig.path(t, [point])  # the planner republishes the hold
        s = boat.state
        rig.odom(t, x=s.x, y=s.y, yaw=s.yaw, v=s.u, omega=s.r)
        th = rig.step(t)
        for _ in range(5):
            boat.step(DT / 5, th.left, th.right)
        dist.append(float(np.hypot(*(np.array([s.x, s.y]) - point))))
        t += DT
    there = next((k * DT for k, d in enumerate(dist) if d < 0.5), math.inf)
    print(f"within 0.5 m after {there:.1f} s; the last 20 s within {max(dist[-200:]):.2f} m")
    assert there < 20.0 and max(dist[-200:]) < 0.5  # got there, and stays
    assert max(c.v for c in rig.cmd) <= StationConfig().v_max + 1e-6
    h = rig.health
    assert (h.status, h.message) == ("ok", "holding station at (0.0, 3.0) as asked")
    assert h.counters["station_latches"] == 1 and h.counters["hold_hold_point"] == len(dist)
