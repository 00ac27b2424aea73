"""The simulation loop (sim/runner.py) with its real device endpoints, and the sim node."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav2
from support.helpers import free_port, wait_for
from support.mavgcs import Gcs

from common.messages import MissionOrigin, SimTruth
from sim.node import SimConfig, SimNode
from sim.runner import DevicesConfig, SimParams, Simulation
from sim.scenario import FaultSpec, load_scenario
from sim.world import build_world


@pytest.fixture(scope="module")
def world():
    sc = load_scenario()
    sc.wind.speed_mps = sc.wind.gust_std_mps = 0.0  # calm: motion is the thrust's alone
    return build_world(sc)


def _devices() -> DevicesConfig:
    return DevicesConfig(
        mavlink_endpoint=f"udpin:127.0.0.1:{free_port()}",
        ping360_port=free_port(),
        ping1d_port=free_port(),
    )


class RealTime:
    """Steps a Simulation against the monotonic clock on a thread (like the node)."""

    def __init__(self, sim: Simulation) -> None:
        self.sim = sim
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        last = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            self.sim.step(now - last, now)
            last = now
            self._stop.wait(0.01)  # the stepper's pace, not a synchronisation

    def stop(self) -> None:
        self._stop.set()
        self._t.join(2.0)


@pytest.fixture
def running(world) -> Iterator[tuple[Simulation, Gcs]]:
    dev = _devices()
    sim = Simulation(world, SimParams(devices=dev))
    loop = RealTime(sim)
    port = int(dev.mavlink_endpoint.rsplit(":", 1)[1])
    gcs = Gcs(port)
    gcs.start_heartbeats()
    try:
        yield sim, gcs
    finally:
        loop.stop()
        gcs.close()
        sim.close()


def drive(sim: Simulation, gcs: Gcs, rc: tuple[int, int], sim_s: float, hz: float = 10.0) -> int:
    """Send an RC override at ``hz`` (wall) until the simulation has advanced ``sim_s``;
    returns how many were sent."""
    t_end, n = sim.t + sim_s, 0
    while sim.t < t_end:
        gcs.rc(*rc)
        n += 1
        time.sleep(1.0 / hz)  # the override's send rate, not a synchronisation
    return n


def test_client_arms_overrides_and_the_boat_moves_the_right_way(running) -> None:
    sim, gcs = running
    gcs.recv("HEARTBEAT", 5.0, lambda m: m.type == mav2.MAV_TYPE_SURFACE_BOAT)
    p0 = gcs.recv("GLOBAL_POSITION_INT")
    x0, y0, yaw0 = sim.pose()
    assert abs(math.degrees(yaw0) - 90.0) < 1e-6  # the bundled scenario starts facing north
    assert gcs.command(mav2.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav2.MAV_RESULT_ACCEPTED
    assert gcs.set_mode(0) == mav2.MAV_RESULT_ACCEPTED  # MANUAL
    # 3 s of *simulated* time (a loaded machine just takes longer in wall time).
    drive(sim, gcs, (1500, 1900), 3.0)  # full throttle, straight
    x1, y1, _ = sim.pose()
    assert y1 - y0 > 1.5 and abs(x1 - x0) < 0.3 * (y1 - y0)  # north, about straight
    gcs.drain()
    p1 = gcs.recv("GLOBAL_POSITION_INT")
    assert p1.lat > p0.lat  # the autopilot's position moved north too
    assert p1.vx > 50  # cm/s, NED x = north
    assert 0 <= p1.hdg < 1500 or p1.hdg > 34500  # compass heading ~ north
    # Steering right: the boat turns clockwise (ENU yaw decreases).
    _, _, ya = sim.pose()
    drive(sim, gcs, (1800, 1700), 1.5)
    _, _, yb = sim.pose()
    assert math.remainder(yb - ya, 2 * math.pi) < -0.2


def test_override_from_another_system_is_ignored(running, world) -> None:
    sim, gcs = running
    gcs.recv("HEARTBEAT", 5.0)
    assert gcs.command(mav2.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav2.MAV_RESULT_ACCEPTED
    assert gcs.set_mode(0) == mav2.MAV_RESULT_ACCEPTED
    port = int(sim.autopilot.cfg.endpoint.rsplit(":", 1)[1])
    other = Gcs(port, sysid=200)
    try:
        x0, y0, _ = sim.pose()
        ignored = sim.autopilot.counters["ignored_sysid"]
        # Full throttle from system 200 at 20 Hz for 1 s of *simulated* time (the loaded
        # machine's wall time does not matter), then until the autopilot has read them all.
        n = drive(sim, other, (1500, 1900), 1.0, hz=20.0)
        assert wait_for(lambda: sim.autopilot.counters["ignored_sysid"] - ignored >= n, 10.0), (
            f"{n} overrides sent, {sim.autopilot.counters['ignored_sysid'] - ignored} ignored"
        )
        assert sim.autopilot.counters["ignored_sysid"] - ignored == n
        assert sim.autopilot.thrust() == (0.0, 0.0)
        x1, y1, _ = sim.pose()
        assert math.hypot(x1 - x0, y1 - y0) < 0.05
    finally:
        other.close()


def test_faults_fire_on_time(world) -> None:
    sc = world.scenario
    saved = list(sc.fault)
    sc.fault = [
        FaultSpec("link_loss", 1.0, 0.5),
        FaultSpec("sonar_dropout", 2.0, 0.5),
        FaultSpec("echo_dropout", 3.0, 0.5),
        FaultSpec("gps_outage", 4.0, 0.5),
        FaultSpec("sonar_spikes", 5.0, 0.5),
    ]
    sim = Simulation(world, SimParams(devices=_devices()))
    try:
        hooks = {
            "link_loss": lambda: sim.autopilot.link_down,
            "sonar_dropout": lambda: sim.ping360.dropout,
            "echo_dropout": lambda: sim.ping1d.dropout,
            "sonar_spikes": lambda: sim.ping360.noise_spikes,
        }
        seen: dict[str, list[float]] = {k: [] for k in [*hooks, "gps_outage"]}
        while sim.t < 6.0:
            sim.step(0.02)
            for k, f in hooks.items():
                if f():
                    seen[k].append(sim.t)
            if not sim.nav_sample(0.0).fix_ok:
                seen["gps_outage"].append(sim.t)
        for spec in sc.fault:
            ts = seen[spec.kind]
            assert ts, spec.kind
            assert min(ts) == pytest.approx(spec.at_s, abs=0.021), spec.kind
            assert max(ts) == pytest.approx(spec.at_s + spec.duration_s, abs=0.021), spec.kind
        assert [e.kind for e in sim.events if e.active] == [f.kind for f in sc.fault]
    finally:
        sc.fault = saved
        sim.close()


def test_gps_error_is_worse_under_trees(world) -> None:
    sim = Simulation(world, SimParams(devices=DevicesConfig(enabled=False)))
    zone = world.scenario.gps_zone[0]
    errs_in, errs_out = [], []
    s = sim.boat.state
    tx, ty = map(float, world.graph.xy[1])  # a target, far from the tree cover
    assert math.hypot(tx - zone.x, ty - zone.y) > zone.radius_m
    sim.boat.state = type(s)(tx, ty, s.yaw, 0.0, 0.0, 0.0, 0.0, 0.0)
    for _ in range(3000):
        sim.nav_sample(0.5)
        errs_out.append(math.hypot(*sim._gps_err))
    sim.boat.state = type(s)(zone.x, zone.y, s.yaw, 0.0, 0.0, 0.0, 0.0, 0.0)
    for _ in range(3000):
        sim.nav_sample(0.5)
        errs_in.append(math.hypot(*sim._gps_err))
    assert sum(errs_in) / len(errs_in) > 2.5 * sum(errs_out) / len(errs_out)


def test_node_publishes_truth_and_origin(memory_bus, world, monkeypatch) -> None:
    monkeypatch.setattr("sim.node.build_world", lambda sc, res_m: world)
    got: dict[str, object] = {}
    memory_bus.subscribe(SimTruth.TOPIC, lambda m: got.setdefault("truth", m))
    memory_bus.subscribe(MissionOrigin.TOPIC, lambda m: got.setdefault("origin", m))
    cfg = SimConfig(sim=SimParams(devices=DevicesConfig(enabled=False)))
    node = SimNode(memory_bus, cfg)
    node.start()
    try:
        assert wait_for(lambda: "truth" in got and "origin" in got, 5.0)
    finally:
        node.stop()
    o = got["origin"]
    assert (o.lat0, o.lon0) == (world.origin.lat0, world.origin.lon0)
    t = got["truth"]
    sx, sy, _ = world.start_pose()
    assert math.hypot(t.x - sx, t.y - sy) < 0.5 and t.collisions == 0


def test_a_fault_switched_on_while_running_lasts_its_duration(world) -> None:
    sim = Simulation(world, SimParams(devices=_devices()))
    try:
        while sim.t < 1.0:
            sim.step(0.02)
        assert not sim.autopilot.link_down and sim.nav_sample(0.0).fix_ok
        t_on = sim.t
        spec = sim.inject("link_loss", 0.5)
        assert spec.at_s == t_on
        sim.inject("gps_outage", 1.0)
        down, no_fix = [], []
        while sim.t < t_on + 2.0:
            sim.step(0.02)
            if sim.autopilot.link_down:
                down.append(sim.t)
            if not sim.nav_sample(0.0).fix_ok:
                no_fix.append(sim.t)
        assert min(down) == pytest.approx(t_on, abs=0.021)
        assert max(down) == pytest.approx(t_on + 0.5, abs=0.021)
        assert max(no_fix) == pytest.approx(t_on + 1.0, abs=0.021)
        with pytest.raises(ValueError, match="kind"):
            sim.inject("meteor", 1.0)
    finally:
        sim.close()


def test_node_switches_a_fault_on_when_asked(memory_bus, world, monkeypatch) -> None:
    from common.messages import SimFault

    monkeypatch.setattr("sim.node.build_world", lambda sc, res_m: world)
    cfg = SimConfig(sim=SimParams(devices=DevicesConfig(enabled=False)))
    node = SimNode(memory_bus, cfg)
    node.start()
    try:
        r = memory_bus.query(SimFault.TOPIC, SimFault(kind="gps_outage", duration_s=30.0))
        assert r.ok, r.error
        assert wait_for(lambda: node.counters.get("fault.gps_outage.on") == 1, 5.0)
        assert not node.sim.nav_sample(0.0).fix_ok
        assert "fault.gps_outage.off" not in node.counters
    finally:
        node.stop()


def test_thrust_turning_neutral_and_driving_is_noted_with_its_stamp(running) -> None:
    sim, gcs = running
    gcs.recv("HEARTBEAT", 5.0)
    assert gcs.command(mav2.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav2.MAV_RESULT_ACCEPTED
    assert gcs.set_mode(0) == mav2.MAV_RESULT_ACCEPTED
    drive(sim, gcs, (1500, 1800), 1.0)  # then silence: the RC override times out
    timeout = sim.autopilot.cfg.rc_timeout_s
    assert wait_for(lambda: [n for _, n in sim.thrust_events] == [True, False, True], 10.0), (
        sim.thrust_events
    )
    (t0, _), (t1, _), (t2, _) = sim.thrust_events
    assert t0 <= t1 and t2 - t1 >= 1.0 - 0.2 + timeout  # driven ~1 s, then the timeout


def test_node_traces_faults_and_thrust_to_a_file(memory_bus, world, monkeypatch, tmp_path) -> None:
    import json

    from common.messages import SimFault

    monkeypatch.setattr("sim.node.build_world", lambda sc, res_m: world)
    trace = tmp_path / "drill" / "trace.jsonl"
    cfg = SimConfig(sim=SimParams(devices=DevicesConfig(enabled=False)), trace=str(trace))
    node = SimNode(memory_bus, cfg)
    node.start()
    try:
        assert memory_bus.query(SimFault.TOPIC, SimFault(kind="link_loss", duration_s=0.2)).ok

        def records() -> list[dict]:
            text = trace.read_text() if trace.exists() else ""
            return [json.loads(line) for line in text.splitlines()]

        assert wait_for(lambda: len(records()) >= 3, 5.0), records()
    finally:
        node.stop()
    rec = records()
    assert rec[0]["kind"] == "thrust" and rec[0]["neutral"] is True  # no autopilot: neutral
    faults = [(r["fault"], r["active"]) for r in rec if r["kind"] == "fault"]
    assert faults[:2] == [("link_loss", True), ("link_loss", False)], rec
    on, off = (r["t"] for r in rec if r["kind"] == "fault")
    assert off - on >= 0.2 - 0.05, rec  # clock seconds, the fault's duration (one tick's slack)
