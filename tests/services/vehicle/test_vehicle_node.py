"""VehicleNode end to end: the simulator's MAVLink autopilot on a random loopback UDP port,
driven in a background thread with a fixed NavSample, and the node on a memory bus.

Hand-derived expectations: the sample is 1e-4 deg north and 2e-4 deg east of the mission
origin (M·dφ ≈ 11.118 m north, N·cosφ·dλ ≈ 15.07 m east at 47.38 deg), heading ENU 0.3 rad
at 1.5 m/s along the bow, turning 0.1 rad/s CCW.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator

import pytest
from support.helpers import free_port, wait_for
from support.mavgcs import AutopilotLoop

from common.bus import Bus
from common.messages import Health, MissionOrigin, Odom, Thrust, VehicleCommand, VehicleStatus
from services.vehicle.mixing import QUANTUM
from services.vehicle.node import VehicleConfig, VehicleNode, main
from sim.mavlink_autopilot import Autopilot, AutopilotConfig, NavSample

LAT0, LON0, ALT0 = 47.3769, 8.5417, 406.0
YAW, SPEED = 0.3, 1.5
SAMPLE = NavSample(
    lat=LAT0 + 1e-4,
    lon=LON0 + 2e-4,
    alt_m=ALT0,
    yaw=YAW,
    yaw_rate=0.1,
    vx_east=SPEED * math.cos(YAW),
    vy_north=SPEED * math.sin(YAW),
    hdop=1.3,
)
FAST_HB = {**AutopilotConfig().rates_hz, "HEARTBEAT": 10.0}


def enu_expected() -> tuple[float, float]:
    a, e2 = 6378137.0, 6.69437999014e-3
    phi = math.radians(LAT0)
    w = 1.0 - e2 * math.sin(phi) ** 2
    north = a * (1.0 - e2) / w**1.5 * math.radians(1e-4)
    east = a / math.sqrt(w) * math.cos(phi) * math.radians(2e-4)
    return east, north


class Loop(AutopilotLoop):
    """A simulated autopilot on ``port``, run in a thread (closed on stop)."""

    def __init__(self, port: int) -> None:
        # rc_timeout 5 s: only the bridge's own failsafe can neutralise the thrust quickly
        cfg = AutopilotConfig(
            endpoint=f"udpin:127.0.0.1:{port}", rates_hz=FAST_HB, rc_timeout_s=5.0
        )
        super().__init__(Autopilot(cfg), SAMPLE, close=True)


class Pub:
    """Publishes control/thrust at 10 Hz until stopped (the controller's role); ``t_last``:
    the monotonic time just before the last publish."""

    def __init__(self, bus: Bus) -> None:
        self.bus, self.cmd = bus, (0.0, 0.0)
        self.t_last = -math.inf
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.1):
            self.t_last = time.monotonic()
            self.bus.publish(Thrust.TOPIC, Thrust(left=self.cmd[0], right=self.cmd[1]))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        assert not self._thread.is_alive(), "the control/thrust publisher did not stop"


class PositionCount:
    """Counts the GLOBAL_POSITION_INT messages the node's MAVLink link hands its reader
    (the input each ``nav/odom`` comes from)."""

    def __init__(self, link) -> None:  # noqa: ANN001 - services.vehicle.bridge.MavLink
        self.n = 0
        recv = link.recv

        def counting(timeout: float = 0.1):  # noqa: ANN202
            msg = recv(timeout)
            if msg is not None and msg.get_type() == "GLOBAL_POSITION_INT":
                self.n += 1
            return msg

        link.recv = counting


@pytest.fixture
def rig(memory_bus: Bus) -> Iterator[tuple[Bus, VehicleNode, list[Loop], int, PositionCount]]:
    port = free_port()
    loops = [Loop(port)]
    cfg = VehicleConfig(
        url=f"udpout:127.0.0.1:{port}", link_timeout_s=0.5, status_hz=5.0, health_hz=5.0
    )
    node = VehicleNode(memory_bus, cfg)
    positions = PositionCount(node.link)  # before start: every one the node reads
    node.start()
    try:
        yield memory_bus, node, loops, port, positions
    finally:
        node.stop()
        for lp in loops:
            lp.stop()


def collect(bus: Bus, topic: str) -> list:
    out: list = []
    bus.subscribe(topic, out.append)
    return out


def test_odom_status_commands_thrust_failsafe_and_reconnect(rig) -> None:  # noqa: ANN001
    bus, node, loops, port, positions = rig
    odoms: list[Odom] = collect(bus, Odom.TOPIC)
    status: list[VehicleStatus] = collect(bus, VehicleStatus.TOPIC)
    health: list[Health] = collect(bus, "health/vehicle")

    # link up; no origin yet -> no odom, counted
    assert wait_for(lambda: status and status[-1].link_ok, timeout=3.0)
    assert wait_for(lambda: node.counters["odom_no_origin"] >= 2, timeout=2.0)
    assert odoms == []

    bus.publish(MissionOrigin.TOPIC, MissionOrigin(lat0=LAT0, lon0=LON0, alt0=ALT0))
    assert wait_for(lambda: len(odoms) >= 3, timeout=3.0)
    o = odoms[-1]
    east, north = enu_expected()
    assert o.x == pytest.approx(east, abs=0.05) and o.y == pytest.approx(north, abs=0.05)
    assert o.lat == pytest.approx(SAMPLE.lat, abs=1e-7)
    assert o.yaw == pytest.approx(YAW, abs=1e-4)  # ATTITUDE (float) over hdg (cdeg)
    assert o.v == pytest.approx(SPEED, abs=0.02)  # cm/s quantisation
    assert o.omega == pytest.approx(0.1, abs=1e-6)
    assert o.fix_ok and o.hdop == pytest.approx(1.3)
    # One nav/odom per GLOBAL_POSITION_INT (10 Hz): over the next 10 of them, every one
    # the node read is accounted for exactly once (the ones before the origin as
    # odom_no_origin), and each odom it published reached the bus.
    c = node.counters

    def accounted() -> int:
        return c["nav/odom.published"] + c["odom_no_origin"] + c["odom_no_heading"]

    g0, no_origin = positions.n, c["odom_no_origin"]
    assert wait_for(lambda: positions.n >= g0 + 10 and accounted() == positions.n, 5.0), (
        f"10 more GLOBAL_POSITION_INT read and each turned into one nav/odom within 5 s: "
        f"read {positions.n - g0}, accounted {accounted()} of {positions.n}, {dict(c)}"
    )
    assert c["odom_no_origin"] == no_origin and c["odom_no_heading"] == 0
    assert wait_for(lambda: len(odoms) == c["nav/odom.published"], 3.0), (
        f"the {c['nav/odom.published']} published nav/odom on the bus within 3 s: {len(odoms)}"
    )

    # commands
    ap = loops[0].ap
    assert bus.query(VehicleCommand.TOPIC, VehicleCommand(op="arm")).ok
    assert ap.armed
    r = bus.query(VehicleCommand.TOPIC, VehicleCommand(op="mode", mode="HOLD"))
    assert r.ok and ap.mode == "HOLD"
    r = bus.query(VehicleCommand.TOPIC, VehicleCommand(op="mode", mode="MANUAL"))
    assert r.ok and ap.mode == "MANUAL"
    r = bus.query(VehicleCommand.TOPIC, VehicleCommand(op="servo", channel=9, pwm=1800))
    assert r.ok and [(c, p) for _, c, p in ap.servo_events] == [(9, 1800)]
    # a thruster output: refused by the autopilot, the refusal reaches the caller
    r = bus.query(VehicleCommand.TOPIC, VehicleCommand(op="servo", channel=1, pwm=1800))
    assert not r.ok and "FAILED" in r.error
    assert not node.on_command(VehicleCommand(op="fly")).ok  # type: ignore[arg-type]
    assert wait_for(lambda: status[-1].armed and status[-1].mode == "MANUAL", timeout=2.0)
    s = status[-1]
    assert s.battery_v == pytest.approx(16.8, abs=0.05) and s.battery_pct >= 99

    # thrust through the RC override and the autopilot's mixing
    pub = Pub(bus)
    try:
        for cmd in ((0.5, 0.5), (0.3, -0.3), (-0.2, 0.6)):
            pub.cmd = cmd

            def close(cmd=cmd) -> bool:  # noqa: ANN001
                lq, rq = ap.thrust()
                return abs(lq - cmd[0]) <= QUANTUM and abs(rq - cmd[1]) <= QUANTUM

            assert wait_for(close, timeout=2.0), (cmd, ap.thrust())
        stale_before = node.counters["stale_thrust"]  # read while the thrust is fresh
    finally:
        pub.stop()
    assert wait_for(lambda: ap.thrust() == (0.0, 0.0), timeout=2.0, step=0.01), (
        f"neutral thrust at the autopilot within 2 s of stopping control/thrust: {ap.thrust()}"
    )
    # Not before the thrust timeout since the last command (it is timed from the node's
    # receipt, which is after the publish). A lower bound only: an overloaded machine can
    # only make it later; the upper bound is the 2 s wait above.
    quiet = time.monotonic() - pub.t_last
    assert quiet >= VehicleConfig().thrust_timeout_s, quiet
    assert wait_for(lambda: node.counters["stale_thrust"] == stale_before + 1, timeout=2.0), (
        f"stale_thrust counted once within 2 s: {node.counters['stale_thrust'] - stale_before}"
    )
    assert ap.armed and ap.mode == "MANUAL"  # neutral, not a mode change

    # autopilot gone: degraded, link_ok false, reconnect attempts
    loops[0].stop()
    assert wait_for(lambda: node.status == "degraded", timeout=2.0)
    assert wait_for(lambda: not status[-1].link_ok, timeout=1.0)
    assert wait_for(lambda: health and health[-1].status == "degraded", timeout=1.0)
    assert wait_for(lambda: node.counters["reconnects"] >= 1, timeout=2.0)
    r = bus.query(VehicleCommand.TOPIC, VehicleCommand(op="arm"))
    assert not r.ok and "link down" in r.error

    # a new autopilot on the same port: link restored
    loops.append(Loop(port))
    assert wait_for(lambda: node.status == "ok", timeout=3.0)
    assert wait_for(lambda: status[-1].link_ok and not status[-1].armed, timeout=2.0)
    assert wait_for(lambda: health[-1].status == "ok", timeout=1.0)
    n = len(odoms)
    assert wait_for(lambda: len(odoms) > n + 2, timeout=2.0)

    h = health[-1].counters
    for k in ("mavlink_rx", "rc_sent", "stale_thrust", "reconnects"):
        assert h[k] >= 1, k
    assert h["mavlink_bad"] == 0
    assert h["control/thrust.received"] >= 3


def test_entry_point_and_refused_config(tmp_path) -> None:  # noqa: ANN001
    from asv_cli import entry_point

    assert entry_point("vehicle") is main
    bad = tmp_path / "v.toml"
    bad.write_text('urll = "udpout:127.0.0.1:1"\n')
    assert main(["--config", str(bad)]) == 2


def test_bad_url_refused(memory_bus: Bus) -> None:
    from common.config import ConfigError

    with pytest.raises(ConfigError, match="url"):
        VehicleNode(memory_bus, VehicleConfig(url="http://127.0.0.1:14550"))
