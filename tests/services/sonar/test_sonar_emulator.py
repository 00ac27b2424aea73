"""The sonar node against the simulator's Ping360 / Ping1D emulators over the real protocol
(stock brping clients, UDP on free loopback ports), in this process.

The world is ``sim/scenarios/sonar.toml`` (open water ~12 m deep, the boat still, a
submerged rock 20 deg to starboard, near face 8 m from the transducer). The clock runs at
``SCALE`` x (``common.clock``, as ``ASV_TIME_SCALE``; the emulators answer in scaled
device time) and the scenario's fault timeline is driven by stepping the simulation's own
clock (``Simulation.step``), so faults switch exactly when a test says, without waiting.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from support.helpers import free_port, wait_for

from common import clock
from common.bus import Bus
from common.messages import Health, SonarObstacles, SonarScan
from common.vehicle import ENV_DESCRIPTION, VEHICLES_DIR
from services.sonar.angles import sector_angles
from services.sonar.detect import DetectConfig, detect
from services.sonar.node import SonarConfig, SonarNode
from services.sonar.pipeline import PingResult
from sim.ping360 import Ping360Emulator
from sim.runner import DevicesConfig, SimParams, Simulation
from sim.scenario import FaultSpec, load_scenario
from sim.sonar_model import SonarModel, SonarModelConfig
from sim.world import World, build_world

SCALE = 4.0
CYCLE = 2 * (len(sector_angles(120.0, 1.8)) - 1)  # pings per back-and-forth sweep (132)
MOUNT = SonarModelConfig().mount_forward_m  # the emulator's transducer position (0.6 m)


@pytest.fixture(scope="module")
def world() -> World:
    return build_world(load_scenario("sonar"))


@pytest.fixture
def scaled_clock() -> Iterator[None]:
    saved = clock.current()
    clock.configure(clock.ClockConfig(scale=SCALE, epoch=time.time()))
    yield
    clock.configure(saved)


def variant(world: World, rocks: list | None = None, faults: tuple = ()) -> World:
    """The scenario's world with other rocks and a fault timeline."""
    sc = dataclasses.replace(world.scenario, fault=list(faults))
    return dataclasses.replace(world, rocks=world.rocks if rocks is None else rocks, scenario=sc)


class SimRig:
    """The simulation's devices on free ports and the sonar node on a memory bus."""

    def __init__(self, world: World, bus: Bus, **cfg) -> None:  # noqa: ANN003
        self.bus = bus
        p360, p1d = free_port(), free_port()
        dev = DevicesConfig(
            mavlink_endpoint=f"udpin:127.0.0.1:{free_port()}", ping360_port=p360, ping1d_port=p1d
        )
        self.sim = Simulation(world, SimParams(devices=dev), time_scale=SCALE)
        self.node = SonarNode(bus, SonarConfig(ping360_port=p360, ping1d_port=p1d, **cfg))
        self.obs: list[SonarObstacles] = []
        self.scans: list[SonarScan] = []
        self.health: list[Health] = []
        self.subs = [
            bus.subscribe(SonarObstacles.TOPIC, self.obs.append),
            bus.subscribe(SonarScan.TOPIC, self.scans.append, latest_only=False),
            bus.subscribe("health/sonar", self.health.append, msg_type=Health),
        ]

    def advance_to(self, t: float) -> None:
        """Step the simulation (and its fault timeline) to simulator time ``t``."""
        if t > self.sim.t:
            self.sim.step(t - self.sim.t)

    def pings(self, n: int) -> list[PingResult]:
        out = [self.node.ping_once() for _ in range(n)]
        return [r for r in out if r is not None]

    def close(self) -> None:
        for s in self.subs:
            s.close()
        self.node.stop()
        self.sim.close()


def truth(world: World) -> tuple[float, float]:
    """Boat-frame bearing (rad) of the rock's centre from the transducer, and the range (m)
    of its near face."""
    (rk,) = world.rocks
    x, y, yaw = world.start_pose()
    tx, ty = x + MOUNT * math.cos(yaw), y + MOUNT * math.sin(yaw)
    bearing = math.remainder(math.atan2(rk.y - ty, rk.x - tx) - yaw, 2 * math.pi)
    return bearing, math.hypot(rk.x - tx, rk.y - ty) - rk.radius


def polar(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bearing (rad) and range (m) from the transducer of boat-frame points."""
    dx, dy = points[:, 0] - MOUNT, points[:, 1]
    return np.arctan2(dy, dx), np.hypot(dx, dy)


def test_submerged_rock_at_the_right_bearing_and_range(
    world: World, memory_bus: Bus, scaled_clock: None
) -> None:
    rig = SimRig(world, memory_bus)
    try:
        res = rig.pings(2 * CYCLE + 1)
        assert len(res) == 2 * CYCLE + 1  # every ping answered
        assert wait_for(lambda: len(rig.obs) == len(res), 5.0)
        # depth under the boat from the Ping1D (the lake is 12 m deep there)
        d = rig.node.depth_once()
        assert d is not None and d.depth_m == pytest.approx(12.0, abs=0.3) and d.confidence > 80
    finally:
        rig.close()
    pts = np.concatenate([o.points for o in rig.obs])
    assert len(pts) >= 4  # several bearings, seen on both passes
    b_true, r_true = truth(world)
    b, r = polar(pts)
    # every confirmed point is on the rock (no false obstacles elsewhere) ...
    assert np.all(np.abs(np.degrees(b - b_true)) < 4.0) and np.all(np.abs(r - r_true) < 0.5)
    # ... and the rock is where it is
    b_err = math.degrees(float(np.median(b)) - b_true)
    r_err = float(r.min()) - r_true
    print(f"\nrock: bearing error {b_err:+.2f} deg, range error {r_err:+.3f} m ({len(pts)} points)")
    assert abs(b_err) <= 2.0 and abs(r_err) <= 0.5
    # clear bearings: clear out to the range; the rock's bearings only up to the rock
    rock_obs = [o for o in rig.obs if len(o.points)]
    assert all(
        o.clear_range_m == pytest.approx(math.hypot(*polar(o.points)[1]), abs=1e-3)
        for o in rock_obs
    )
    far = [o for o in rig.obs if abs(math.degrees(o.clear_angles[0] - b_true)) > 6.0]
    assert far and all(o.clear_range_m == pytest.approx(20.0, abs=0.01) for o in far)
    c = rig.node.counters
    assert c["ping360_timeouts"] == 0 and c["ping360_malformed"] == 0


def test_sonar_spikes_produce_no_detection(
    world: World, memory_bus: Bus, scaled_clock: None
) -> None:
    spikes = FaultSpec(kind="sonar_spikes", at_s=1.0, duration_s=600.0)
    # Normal gain: at high gain (the default) the open water's reverberation behind a
    # spike is above the shadow threshold, so even the moving average alone sees nothing
    # and the test would show no difference.
    rig = SimRig(variant(world, rocks=[], faults=(spikes,)), memory_bus, gain_setting=1)
    try:
        rig.advance_to(1.5)
        assert rig.sim.ping360 is not None and rig.sim.ping360.noise_spikes
        res = rig.pings(2 * CYCLE)
        assert wait_for(lambda: len(rig.obs) == len(res), 5.0)
    finally:
        rig.close()
    assert len(res) == 2 * CYCLE
    assert wait_for(lambda: len(rig.scans) == len(res), 5.0)
    far = rig.scans[0].intensities.size // 8  # beyond 2.5 m
    assert all((s.intensities[far:] == 255).sum() >= 5 for s in rig.scans)  # spikes in all
    single = sum(r.detection is not None for r in res)
    # The paper's moving average alone (no running median) would see "obstacles" in them.
    paper = DetectConfig(despike_samples=1)
    naive = sum(detect(s.intensities, s.range_m, paper).detection is not None for s in rig.scans)
    print(f"\nspikes: {single} single-ping detections in {len(res)} pings, none confirmed "
          f"(moving average alone: {naive})")  # fmt: skip
    assert naive > 10 and single <= 5
    assert not any(r.confirmed for r in res)
    assert all(o.points.shape == (0, 2) for o in rig.obs)


def test_sonar_dropout_is_survived(world: World, memory_bus: Bus, scaled_clock: None) -> None:
    drop = FaultSpec(kind="sonar_dropout", at_s=10.0, duration_s=20.0)
    # The Ping1D keeps answering here: a generous timeout (0.5 s wall at 4x, not the
    # default 37 ms) so that a busy machine cannot make it look lost too.
    rig = SimRig(
        variant(world, faults=(drop,)),
        memory_bus,
        reply_timeout_s=0.5,
        retry_interval_s=1.0,
        ping1d_timeout_s=2.0,
    )
    node = rig.node
    try:
        node.start()
        assert wait_for(lambda: any(len(o.points) for o in rig.obs), 20.0), "no detection"
        assert wait_for(lambda: rig.health and rig.health[-1].status == "ok", 3.0)

        rig.advance_to(10.5)  # the Ping360 stops answering
        assert rig.sim.ping360 is not None and rig.sim.ping360.dropout
        assert wait_for(lambda: "Ping360 lost" in rig.health[-1].message, 10.0), rig.health[
            -1
        ].message
        assert rig.health[-1].status == "degraded"
        assert node.counters["ping360_timeouts"] >= 3
        n = len(rig.obs)
        assert wait_for(lambda: node.counters["ping360_open_failed"] >= 1, 3.0)  # retrying
        assert len(rig.obs) == n  # nothing published while the device is gone
        assert rig.health[-1].status == "degraded"

        t_back = clock.now()
        rig.advance_to(30.5)  # back
        assert not rig.sim.ping360.dropout
        assert wait_for(lambda: rig.health[-1].status == "ok", 5.0)
        assert wait_for(lambda: any(len(o.points) and o.stamp > t_back for o in rig.obs), 20.0), (
            "no detection after the dropout"
        )
        assert node.counters["ping360_reconnects"] >= 1
    finally:
        rig.close()


def description_with_ping360_forward(tmp_path: Path, forward_m: float) -> Path:
    """The simulated Heron's description with the Ping360 moved to ``forward_m`` (m)."""
    text = (VEHICLES_DIR / "heron-sim.toml").read_text()
    head, sep, tail = text.partition("[ping360]")
    assert sep and "forward_m = 0.6" in tail
    text = head + sep + tail.replace("forward_m = 0.6", f"forward_m = {forward_m}", 1)
    text = text.replace('gains_file = "heron-sim.gains.toml"', 'gains_file = ""')
    path = tmp_path / "heron-long-bow.toml"
    path.write_text(text)
    return path


def on_the_rock(world: World, points: np.ndarray) -> np.ndarray:
    """Signed distance (m) of boat-frame points from the rock's surface (ENU, boat at its
    start pose): 0 on the face, > 0 outside."""
    (rk,) = world.rocks
    x, y, yaw = world.start_pose()
    c, s = math.cos(yaw), math.sin(yaw)
    ex = x + points[:, 0] * c - points[:, 1] * s
    ey = y + points[:, 0] * s + points[:, 1] * c
    return np.hypot(ex - rk.x, ey - rk.y) - rk.radius


@pytest.mark.parametrize("node_reads", ["same", "heron-sim"])
def test_the_ping360_mount_comes_from_the_vehicle_description(
    world: World,
    memory_bus: Bus,
    scaled_clock: None,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    node_reads: str,
) -> None:
    """A description with the Ping360 1.0 m forward (the Heron's: 0.6 m), which the
    simulator runs (``ASV_VEHICLE_DESCRIPTION``, as the stack sets it): the emulator pings
    from 1.0 m, so the rock's face is 0.4 m nearer the transducer than with the Heron.
    When the sonar service reads the same description its points land on the rock (ENU);
    when it reads the Heron's mount instead they land 0.4 m short of it (the boat-frame
    points are the service's mount + the measured range)."""
    custom = description_with_ping360_forward(tmp_path, 1.0)
    monkeypatch.setenv(ENV_DESCRIPTION, str(custom))
    node_cfg = {} if node_reads == "same" else {"vehicle_description": "heron-sim"}
    rig = SimRig(world, memory_bus, **node_cfg)
    try:
        assert rig.sim.ping360 is not None
        assert rig.node.vehicle.ping360.forward_m == (1.0 if node_reads == "same" else 0.6)
        res = rig.pings(CYCLE + 1)  # every rock bearing twice: confirmed on the second pass
        assert len(res) == CYCLE + 1
        assert wait_for(lambda: len(rig.obs) == len(res), 5.0)
    finally:
        rig.close()
    rock_obs = [o for o in rig.obs if len(o.points)]
    assert rock_obs, "the rock was not confirmed"
    # The emulator's transducer is 1.0 m forward whatever the service reads: the rock's
    # near face is 8.5 - 0.4 * cos(20 deg) - 0.5 ~ 7.62 m from it, not 8.0 m.
    (rk,) = world.rocks
    x, y, yaw = world.start_pose()
    tx, ty = x + 1.0 * math.cos(yaw), y + 1.0 * math.sin(yaw)
    face = math.hypot(rk.x - tx, rk.y - ty) - rk.radius
    assert face == pytest.approx(7.62, abs=0.02)
    # The nearest ping's range is the face's (the pings of the rock's flanks, confirmed as
    # an arc, are farther).
    ranges = np.array([o.clear_range_m for o in rock_obs])
    assert float(ranges.min()) == pytest.approx(face, abs=0.15)
    pts = np.concatenate([o.points for o in rock_obs])
    err = on_the_rock(world, pts)
    print(f"\nnode reads {node_reads}: {len(pts)} points, {np.median(err):+.3f} m off the face")
    if node_reads == "same":
        assert np.all(np.abs(err) < 0.2)  # on the rock's face
    else:
        assert np.all(err > 0.2)  # short of the face: between the boat and the rock
        # exactly the mount error: moved by the 0.4 m the service got wrong, they are on it
        assert np.all(np.abs(on_the_rock(world, pts + np.array([0.4, 0.0]))) < 0.2)


class FaultyPing360(Ping360Emulator):
    """A misbehaving device: every 3rd ping reply is preceded by a stale copy of the previous
    one (another angle), every 4th by a garbage datagram whose bogus header claims a 61 kB
    message (it swallows the real reply), every 5th has a flipped byte (a checksum error)
    and every 7th carries 10 samples instead of the requested number."""

    def __init__(self, *a, **kw) -> None:  # noqa: ANN002, ANN003
        super().__init__(*a, **kw)
        self.k = self.j = 0
        self.prev: bytes | None = None

    def _device_data(self, data: bytes = b"") -> bytes:
        if data:
            self.j += 1
            if self.j % 7 == 0:
                data = data[:10]
        return super()._device_data(data)

    def _send(self, data: bytes, addr: tuple[str, int]) -> None:
        if len(data) < 100:  # not a ping reply
            return super()._send(data, addr)
        self.k += 1
        if self.k % 3 == 0 and self.prev is not None:
            super()._send(self.prev, addr)
        if self.k % 4 == 0:
            super()._send(b"\x00junk BR\xff\xf0\x00\x00", addr)
        self.prev = data
        if self.k % 5 == 0:
            data = data[:50] + bytes([data[50] ^ 0xFF]) + data[51:]
        super()._send(data, addr)


def test_malformed_and_stale_replies_are_counted(
    world: World, memory_bus: Bus, scaled_clock: None
) -> None:
    model = SonarModel(world, world.start_pose)
    with FaultyPing360(model.ping360_fn, port=free_port(), time_scale=SCALE) as em:
        cfg = SonarConfig(
            ping360_port=em.port, ping1d_enabled=False, reply_timeout_s=0.4, lost_after=4
        )
        node = SonarNode(memory_bus, cfg)
        try:
            res = [node.ping_once() for _ in range(70)]
        finally:
            node.stop()
    c = node.counters
    ok = sum(r is not None for r in res)
    bad = {k: c[k] for k in c if k.startswith("ping360_") and c[k]}
    print(f"\nfaulty device: {ok}/70 pings usable, {bad}")
    # Of 70 replies ~1/3 come after a stale copy (skipped), ~1/4 are swallowed by garbage
    # and ~1/5 corrupted (the parser resynchronised at the next command each time), 1/7
    # are short.
    assert c["ping360_stale"] >= 15 and c["ping360_bad"] >= 7
    assert c["ping360_malformed"] >= 20 and c["ping360_timeouts"] >= 20
    assert ok >= 30 and node.status == "ok"  # never 4 failures in a row: never lost
    assert all(r.analysis.n == 1200 for r in res if r is not None)
