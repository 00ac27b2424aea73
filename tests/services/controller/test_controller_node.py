"""The controller node on a memory bus (``conftest.Rig``), the test driving time through
``step(t)`` and reading only what the node publishes (control/cmd, control/thrust) and
its heartbeat (status, message, counters)."""

from __future__ import annotations

import logging
import threading
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from support.helpers import wait_for

from common import vehicle
from common.bus import Bus
from common.config import ConfigError
from common.messages import Reply
from services.controller.node import ControllerConfig, ControllerNode, main
from services.controller.thrust_model import ThrustGains, save_gains

Rig = Any  # conftest.Rig (fixtures rig, make_rig)
SIM = "heron-sim"
EAST = [[0.0, 0.0], [50.0, 0.0]]
HOLDING = "holding station"


def test_fresh_inputs_give_thrust_then_a_stale_path_holds_station(rig: Rig) -> None:
    t0 = 1000.0
    rig.path(t0, EAST)
    rig.odom(t0)
    for k in range(1, 6):
        th = rig.step(t0 + 0.1 * k)
    assert th.left > 0 and th.right > 0
    assert rig.cmd[-1].v > 0
    assert rig.health.status == "ok" and rig.health.message == "tracking"
    # Odometry keeps coming; the path is last stamped t0. At t0 + 1.0 it is still fresh,
    # at the very next step (t0 + 1.1) it is not: the boat holds where it is.
    rig.odom(t0 + 1.0)
    assert rig.step(t0 + 1.0).left > 0
    rig.odom(t0 + 1.1)
    rig.step(t0 + 1.1)
    h = rig.health
    assert h.status == "degraded" and h.message == f"local path stale (> 1 s): {HOLDING}"
    assert h.counters["hold_local_path_stale"] == 1 and h.counters["station_latches"] == 1
    # A fresh path restores tracking.
    rig.path(t0 + 1.15, EAST)
    assert rig.step(t0 + 1.2).left > 0
    assert rig.health.status == "ok"


def test_stale_odometry_stops(rig: Rig) -> None:
    t0 = 50.0
    rig.odom(t0)
    rig.path(t0, EAST)
    assert rig.step(t0 + 0.1).left > 0
    rig.path(t0 + 0.9, EAST)
    assert rig.step(t0 + 1.0).left > 0
    th = rig.step(t0 + 1.1)
    assert (th.left, th.right) == (0.0, 0.0)
    assert (rig.cmd[-1].v, rig.cmd[-1].omega) == (0.0, 0.0)
    assert rig.health.message == "odometry stale (> 1 s)"
    assert rig.health.counters["stop_odometry_stale"] == 1


def test_no_odometry_stops_and_no_usable_path_holds(rig: Rig) -> None:
    t0 = 10.0
    th = rig.step(t0)
    assert (th.left, th.right) == (0.0, 0.0) and rig.health.message == "no odometry"
    rig.odom(t0)
    rig.step(t0)
    assert rig.health.message == f"no local path: {HOLDING}"
    rig.path(t0, EAST, feasible=False)
    rig.step(t0)
    assert rig.health.message == f"local path infeasible: {HOLDING}"
    rig.path(t0, np.zeros((0, 2)))  # no point (a one-point path is a hold at that point)
    rig.step(t0)
    assert rig.health.message == f"local path empty: {HOLDING}"
    rig.path(t0, [[1.0, 1.0], [1.0, 1.0]])  # two points, no segment
    rig.step(t0)
    assert rig.health.message == f"local path empty: {HOLDING}"
    # At the held point, at rest: nothing to correct.
    assert abs(rig.cmd[-1].v) < 0.05 and abs(rig.cmd[-1].omega) < 0.05
    c = rig.health.counters
    assert c["stop_no_odometry"] == 1 and c["hold_no_local_path"] == 1
    assert c["hold_local_path_infeasible"] == 1 and c["hold_local_path_empty"] == 2
    assert c["station_latches"] == 1  # one point held throughout


def test_held_point_pulls_the_boat_back_at_the_station_speed(rig: Rig) -> None:
    """Latched at the origin, then reported away from it: the command moves the boat
    towards the point (ahead, turning left to it, astern), never faster than 0.5 m/s."""
    rig.odom(0.0)
    rig.step(0.0)  # latched at the origin
    t = 0.0

    def hold(x: float, y: float, seconds: float = 2.0) -> tuple[float, float]:
        nonlocal t
        for _ in range(round(seconds / 0.1)):
            t += 0.1
            rig.odom(t, x=x, y=y, yaw=0.0)
            rig.step(t)
        return rig.cmd[-1].v, rig.cmd[-1].omega

    v, _ = hold(-4.0, 0.0)  # 4 m straight ahead
    assert v == pytest.approx(0.5, abs=0.02)
    v, w = hold(-2.0, -2.0)  # ahead and to the left
    assert v > 0 and w > 0.1
    v, _ = hold(3.0, 0.0)  # 3 m astern: back up to it
    assert v < -0.1
    assert max(c.v for c in rig.cmd) <= 0.5 + 1e-6
    assert rig.health.message == f"no local path: {HOLDING}"
    assert rig.health.counters["station_latches"] == 1


def test_a_one_point_path_holds_at_that_point_ok_and_is_never_stuck(rig: Rig) -> None:
    """The explicit hold, the boat pinned 3 m from the point (odometry never moves): the
    command drives towards the point at the station speed for 20 s (twice the stuck
    window), yet the evasive manoeuvre never fires: holding is not tracking."""
    t = 0.0
    for k in range(200):
        t = 0.1 * k
        if k % 5 == 0:
            rig.path(t, [[3.0, 0.0]])
        rig.odom(t, x=0.0, y=0.0, yaw=0.0, v=0.0)
        rig.step(t)
        h = rig.health
        assert (h.status, h.message) == ("ok", "holding station at (3.0, 0.0) as asked"), t
    assert rig.cmd[-1].v == pytest.approx(0.5, abs=0.02) and abs(rig.cmd[-1].omega) < 0.05
    c = rig.health.counters
    assert c["station_latches"] == 1 and c["hold_hold_point"] == 200
    assert "replan_requests" not in c and rig.node.evasive.backups == 0
    # A lost hold (stale) keeps the point held, degraded now: nobody asked any more.
    rig.odom(t + 1.5)
    rig.step(t + 1.5)
    assert rig.health.message == f"local path stale (> 1 s): {HOLDING}"
    assert rig.cmd[-1].v > 0.3 and rig.health.counters["station_latches"] == 1


def test_speed_hint_and_turn_direction(rig: Rig) -> None:
    t0 = 5.0
    rig.speed_hint(t0, EAST, 0.4)
    # Path to the north-east of a boat heading east: turn left (CCW) → right > left.
    north = [[0.0, 0.0], [0.0, 30.0]]
    for k in range(1, 30):
        if k % 5 == 1:
            rig.path(t0 + 0.1 * k, north)
        rig.odom(t0 + 0.1 * k, x=0.0, y=0.0, yaw=0.0)
        th = rig.step(t0 + 0.1 * k)
    assert th.right > th.left
    assert rig.cmd[-1].omega > 0
    assert max(c.v for c in rig.cmd) <= 0.4 + 1e-6


def test_delay_compensation_plans_from_the_predicted_pose(make_rig: Callable[..., Rig]) -> None:
    """A boat 0.3 m left of an eastward path, moving at 0.8 m/s and turning right at
    0.5 rad/s: predicted 0.45 s ahead it has crossed most of the offset already, so the
    compensated controller turns right less hard than one without compensation."""
    out = {}
    for delay in (0.0, 0.3):
        r = make_rig(ControllerConfig(vehicle_description=SIM, actuation_delay_s=delay))
        r.path(9.9, EAST)
        r.odom(9.85, x=0.0, y=0.3, yaw=-0.3, v=0.8, omega=-0.5)  # 0.15 s old at step
        r.step(10.0)
        out[delay] = r.cmd[-1].omega
    assert out[0.3] > out[0.0]


def test_stuck_backs_off_asks_for_a_replan_then_holds_until_a_new_path(
    memory_bus: Bus, rig: Rig
) -> None:
    called = threading.Event()
    reasons: list[str] = []

    def replan(req) -> Reply:  # noqa: ANN001
        reasons.append(req.reason)
        called.set()
        return Reply(ok=True)

    memory_bus.serve("planner/replan", replan)
    t, k, msgs = 0.0, 0, []
    rig.path(t, EAST)
    while k < 300 and "waiting" not in rig.health.message:  # stuck at the origin
        k += 1
        t = 0.1 * k
        if k % 5 == 0:
            rig.path(t, EAST)
        rig.odom(t, v=0.0)
        rig.step(t)
        msgs.append(rig.health.message)
    assert "evasive manoeuvre: backing" in msgs, "never backed off"
    first_back = msgs.index("evasive manoeuvre: backing")  # step first_back + 1
    # The window (10 s) of commanded-forward cycles is full 10 s after the first one.
    assert 10.0 <= 0.1 * (first_back + 1) <= 11.0
    backing = rig.cmd[first_back : first_back + 10]
    assert all(c.v == pytest.approx(-0.3) and c.omega == 0.0 for c in backing)
    assert rig.thrust[first_back].left < 0 and rig.thrust[first_back].right < 0
    # It cannot move astern either (odometry says 0 m/s): backing ends at backup_s = 8 s.
    assert msgs.count("evasive manoeuvre: backing") == 80
    assert called.wait(5.0) and reasons == ["stuck"]
    assert wait_for(lambda: rig.health.counters.get("replan_ok") == 1, 5.0)
    assert rig.health.counters["replan_requests"] == 1
    # Waiting for the new path: holding station, no new path yet.
    assert rig.health.message == f"evasive manoeuvre: waiting for a new path: {HOLDING}"
    rig.path(t + 0.15, EAST)
    rig.odom(t + 0.2)
    rig.step(t + 0.2)
    assert rig.health.message == "tracking" and rig.cmd[-1].v > rig.cmd[-2].v  # rate-limited


def test_timer_runs_step_with_clock_now(rig: Rig) -> None:
    from common import clock

    now = clock.now()
    rig.path(now, EAST)
    rig.odom(now)
    rig.node.start()
    assert wait_for(lambda: len(rig.thrust) >= 2, 5.0), (
        f"2 control/thrust from the running timer within 5 s: {len(rig.thrust)}"
    )
    assert rig.thrust[-1].left > 0
    assert rig.health.loop_hz >= 0


# -- thrust gains from the vehicle description --------------------------------------------

UNCALIBRATED = "uncalibrated thrust gains (vehicle heron): run asv controller calibrate"


def test_the_real_heron_drives_on_physics_defaults_degraded(
    make_rig: Callable[..., Rig], monkeypatch: pytest.MonkeyPatch, caplog
) -> None:  # noqa: ANN001
    """heron.toml has no gains: the defaults derived in thrust_model.py's docstring
    (k_v = (8 + 21.1 x 0.8) / 40, k_omega = (8 + 18 x 0.4) / (0.74 x 20)), a warning, and
    health degraded saying so, also while it tracks."""
    monkeypatch.delenv(vehicle.ENV_DESCRIPTION, raising=False)
    with caplog.at_level(logging.WARNING, logger="asv.controller"):
        r = make_rig(ControllerConfig())  # "" → no environment → heron
    assert r.node.gains.k_v == pytest.approx(0.622, abs=1e-3)
    assert r.node.gains.k_omega == pytest.approx(1.027, abs=1e-3)
    assert any(
        rec.levelno == logging.WARNING
        and "heron" in rec.getMessage()
        and "calibrate" in rec.getMessage()
        for rec in caplog.records
    )
    assert r.health.status == "degraded" and UNCALIBRATED in r.health.message
    r.path(1.0, EAST)
    r.odom(1.0)
    assert r.step(1.1).left > 0  # degraded but working
    assert (r.health.status, r.health.message) == ("degraded", UNCALIBRATED)
    r.path(3.0, EAST, feasible=False)
    r.odom(3.0)
    r.step(3.0)
    assert r.health.message == f"local path infeasible: {HOLDING}; {UNCALIBRATED}"
    assert r.node.vehicle.name == "heron" and not r.node.calibrated


def test_the_simulated_heron_drives_on_its_gains_file(
    make_rig: Callable[..., Rig], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(vehicle.ENV_DESCRIPTION, "heron-sim")
    r = make_rig(ControllerConfig())  # "" → the environment's heron-sim
    gains_file = Path(vehicle.__file__).parent / "vehicles" / "heron-sim.gains.toml"
    want = tomllib.loads(gains_file.read_text())
    assert r.node.vehicle.name == "heron-sim" and r.node.calibrated
    assert (r.node.gains.k_v, r.node.gains.k_omega) == (want["k_v"], want["k_omega"])
    r.path(1.0, EAST)
    r.odom(1.0)
    r.step(1.1)
    assert (r.health.status, r.health.message) == ("ok", "tracking")


def test_an_explicit_gains_file_overrides_the_description(
    make_rig: Callable[..., Rig], tmp_path: Path
) -> None:
    p = save_gains(tmp_path / "g.toml", ThrustGains(k_v=0.5, k_omega=0.9))
    r = make_rig(ControllerConfig(vehicle_description="heron", gains_file=str(p)))
    assert (r.node.gains.k_v, r.node.gains.k_omega) == (0.5, 0.9) and r.node.calibrated


def test_a_missing_description_or_gains_file_is_a_clear_error(
    memory_bus: Bus, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(vehicle.ENV_DESCRIPTION, "no-such-boat")
    with pytest.raises(ConfigError, match=r"no-such-boat\.toml does not exist.*heron-sim"):
        ControllerNode(memory_bus, ControllerConfig())
    monkeypatch.delenv(vehicle.ENV_DESCRIPTION)
    with pytest.raises(ConfigError, match=r"no-such-boat\.toml does not exist"):
        ControllerNode(memory_bus, ControllerConfig(vehicle_description="no-such-boat"))
    missing = tmp_path / "no.toml"
    with pytest.raises(ConfigError, match=r"gains_file .*no\.toml does not exist"):
        ControllerNode(
            memory_bus, ControllerConfig(vehicle_description=SIM, gains_file=str(missing))
        )


def test_main_refuses_bad_config(tmp_path, capsys) -> None:  # noqa: ANN001
    bad = tmp_path / "c.toml"
    bad.write_text("[mpc]\nK_typo = 3\n")
    assert main(["--config", str(bad)]) == 2
    assert "K_typo" in capsys.readouterr().err


def test_the_position_filter_calms_the_steering_on_a_jittering_fix(
    make_rig: Callable[..., Rig],
) -> None:
    """A boat moving east along the path at 0.8 m/s whose fix jitters across the track
    (white, 0.15 m per sample): the commanded turn rate varies at most half as much with
    the position filter as without it (services/controller/pose_filter.py)."""
    from services.controller.pose_filter import PoseFilterConfig

    jitter = np.random.default_rng(5).normal(0.0, 0.15, 120)
    spread = {}
    for enabled in (False, True):
        r = make_rig(
            ControllerConfig(vehicle_description=SIM, pose_filter=PoseFilterConfig(enabled=enabled))
        )
        omegas = []
        for k, dy in enumerate(jitter):
            t = 10.0 + 0.1 * k
            if k % 5 == 0:
                r.path(t, [[0.0, 0.0], [200.0, 0.0]])
            r.odom(t, x=0.8 * 0.1 * k, y=float(dy), yaw=0.0, v=0.8)
            r.step(t)
            omegas.append(r.cmd[-1].omega)
        spread[enabled] = float(np.std(omegas[20:]))
    assert spread[True] < 0.5 * spread[False]


def test_a_detour_from_the_global_path_is_driven_at_the_veer_speed(rig: Rig) -> None:
    """The executor asks 0.8 m/s along an eastward global path. A local path on it is
    tracked at up to 0.8 m/s; one bulging 3 m north of it (the planner going around an
    obstacle) at no more than the 0.5 m/s veer speed."""
    glob = [[0.0, 0.0], [100.0, 0.0]]
    bulge = [[0.0, 0.0], [20.0, 3.0], [40.0, 0.0], [100.0, 0.0]]
    top = {}
    for name, local in (("on", glob), ("detour", bulge)):
        speeds = []
        for k in range(60):
            t = 100.0 * (name == "detour") + 10.0 + 0.1 * k
            if k % 5 == 0:
                rig.speed_hint(t, glob, 0.8)
                rig.path(t, local)
            rig.odom(t, x=0.0, y=0.0, yaw=0.0, v=0.8)
            rig.step(t)
            speeds.append(rig.cmd[-1].v)
        top[name] = max(speeds[-20:])  # after the rate limits let the speed settle
    assert top["on"] > 0.7
    assert top["detour"] <= 0.5 + 1e-6
