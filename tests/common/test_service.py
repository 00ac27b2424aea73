"""Service runtime driven through a shared memory bus: timers, heartbeat, faults."""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import pytest
from support.helpers import wait_for

from common import clock
from common.bus import Bus
from common.config import ConfigError, load
from common.messages import ControlCmd, Health, Odom
from common.service import Service, ServiceConfig


@dataclass
class EchoParams:
    gain: float = 2.0


@dataclass
class EchoConfig(ServiceConfig):
    echo: EchoParams = field(default_factory=EchoParams)


class Echo(Service):
    """Publishes control/cmd with v = gain * latest odom x, at 20 Hz."""

    name = "echo"
    Config = EchoConfig
    inputs = {"nav/odom": Odom}
    outputs = {"control/cmd": ControlCmd}

    def setup(self) -> None:
        self.last: Odom | None = None
        self.subscribe("nav/odom", self.on_odom)
        self.timer(20.0, self.step)

    def on_odom(self, m: Odom) -> None:
        self.last = m

    def step(self) -> None:
        if self.last is None:
            self.set_status("degraded", "no odom yet")
            return
        self.set_status("ok")
        self.publish("control/cmd", ControlCmd(v=self.config.echo.gain * self.last.x, omega=0.0))


class Crashy(Service):
    name = "crashy"

    def setup(self) -> None:
        self.n = 0
        self.timer(50.0, self.step)

    def step(self) -> None:
        self.n += 1
        if self.n % 2:
            raise ValueError("every other call fails")


def odom(x: float) -> Odom:
    return Odom(lat=0.0, lon=0.0, x=x, y=0.0, yaw=0.0, v=0.0, omega=0.0, fix_ok=True, hdop=1.0)


def test_nodes_share_a_memory_bus(memory_bus: Bus) -> None:
    cmds: list[ControlCmd] = []
    beats: list[Health] = []
    memory_bus.subscribe("control/cmd", cmds.append)
    memory_bus.subscribe("health/echo", beats.append)
    node = Echo(memory_bus, EchoConfig(echo=EchoParams(gain=3.0)))
    node.start()
    try:
        # Degraded without odometry. The first heartbeat may come before the node's first
        # step has set that status (a loaded machine), so wait for it rather than take beat 0.
        assert wait_for(
            lambda: any(b.status == "degraded" and "odom" in b.message for b in beats), timeout=5
        ), [(b.status, b.message) for b in beats]
        memory_bus.publish("nav/odom", odom(2.0))
        assert wait_for(lambda: cmds, timeout=3)
        assert cmds[-1].v == pytest.approx(6.0)
        n = len(beats)
        assert wait_for(lambda: len(beats) > n and beats[-1].status == "ok", timeout=3)
        h = beats[-1]
        assert h.counters["nav/odom.received"] == 1
        assert h.counters["control/cmd.published"] >= 1
        assert 5.0 < h.loop_hz < 30.0  # 20 Hz nominal, loose on a loaded CI machine
    finally:
        node.stop()


def test_heartbeat_rate_is_about_one_hertz(memory_bus: Bus) -> None:
    beats: list[float] = []
    memory_bus.subscribe("health/echo", lambda h: beats.append(clock.monotonic()))
    node = Echo(memory_bus)
    node.start()
    try:
        assert wait_for(lambda: len(beats) >= 4, timeout=6)
    finally:
        node.stop()
    periods = [b - a for a, b in zip(beats, beats[1:], strict=False)]
    assert all(0.5 < p < 1.6 for p in periods), periods


def test_timer_exceptions_are_counted_and_survived(memory_bus: Bus) -> None:
    node = Crashy(memory_bus)
    before = set(threading.enumerate())
    node.start()
    new = set(threading.enumerate()) - before
    timers = {t for t in new if t.name.startswith("crashy:")}  # step timer and heartbeat
    assert len(timers) == 2, new
    try:
        assert wait_for(lambda: node.n >= 10, timeout=3)
        h = node.health()
        assert h.counters["step_errors"] >= 4
        assert h.counters["step_errors"] <= (node.n + 1) // 2
    finally:
        node.stop()
    n = node.n
    # Rather than sleeping and hoping a stray tick would show: stop() has ended the timer
    # threads, so nothing can call step() any more.
    alive = [t.name for t in timers if t.is_alive()]
    assert alive == [], f"timer threads still running after stop: {alive}"
    assert node.n == n, "timer kept running after stop"


class Slow(Service):
    """A 20 Hz loop whose every call works 120 ms: each iteration overruns its 50 ms."""

    name = "slow"
    limit = False

    def setup(self) -> None:
        self.timer(20.0, lambda: threading.Event().wait(0.12), hz_is_limit=self.limit)


class Paced(Slow):
    """The same loop, its 20 Hz only a bound (its work paces it, as the sonar's device)."""

    name = "paced"
    limit = True


def test_health_counts_the_main_loops_overruns(memory_bus: Bus) -> None:
    """``loops`` and ``loop_overruns``: a loop slower than its period overruns every time
    (a busier machine only makes it slower); a fast one is counted without overruns that
    it did not have (it cannot overrun more often than it ran)."""
    slow, echo = Slow(memory_bus), Echo(memory_bus)
    slow.start()
    echo.start()
    try:
        assert wait_for(lambda: slow.health().counters["loops"] >= 4, timeout=10)
        c = slow.health().counters
        assert c["loop_overruns"] >= c["loops"] - 1 >= 3
        assert wait_for(lambda: echo.health().counters["loops"] >= 4, timeout=10)
        e = echo.health().counters
        assert 0 <= e["loop_overruns"] <= e["loops"]
    finally:
        slow.stop()
        echo.stop()
    paced = Paced(memory_bus)
    paced.start()
    try:
        assert wait_for(lambda: paced.health().counters["loops"] >= 2, timeout=10)
        assert "loop_overruns" not in paced.health().counters
    finally:
        paced.stop()


def test_stop_is_idempotent_and_unsubscribes(memory_bus: Bus) -> None:
    before = set(threading.enumerate())
    node = Echo(memory_bus)
    node.start()
    new = set(threading.enumerate()) - before  # (Zenoh may add threads of its own)
    threads = {t for t in new if t.name == "sub:nav/odom" or t.name.startswith("echo:")}
    assert {t.name for t in threads} == {"sub:nav/odom", "echo:step", "echo:health"}, new
    node.stop()
    node.stop()
    # Instead of sleeping and hoping a late delivery would show: the worker that runs the
    # node's callbacks has ended, so nothing can reach on_odom any more.
    alive = [t.name for t in threads if t.is_alive()]
    assert alive == [], f"still running after stop: {alive}"
    # A probe subscribed on the same bus shows the odom really went out; the node's own
    # subscription must not have taken it.
    probe: list[Odom] = []
    memory_bus.subscribe("nav/odom", probe.append)
    memory_bus.publish("nav/odom", odom(1.0))
    assert wait_for(lambda: probe, timeout=5.0), "the probe got no nav/odom within 5 s"
    assert node.last is None
    assert node.health().counters["nav/odom.received"] == 0
    assert node.wait(0)


def test_config_from_toml(tmp_path) -> None:  # noqa: ANN001
    p = tmp_path / "echo.toml"
    p.write_text('health_hz = 2.0\n[echo]\ngain = 0.5\n[bus]\nvehicle = "boat2"\n')
    cfg = load(EchoConfig, p)
    assert cfg.echo.gain == 0.5 and cfg.health_hz == 2.0 and cfg.bus.vehicle == "boat2"
    assert cfg.bus.mode == "client"  # untouched defaults survive a partial section
    p.write_text("[echo]\ngian = 0.5\n")
    with pytest.raises(ConfigError, match="gian"):
        load(EchoConfig, p)
