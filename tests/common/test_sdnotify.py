"""sd_notify from the service runtime: READY=1, WATCHDOG=1 per heartbeat, STOPPING=1."""

from __future__ import annotations

import logging
import socket
import subprocess
import sys
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from support.helpers import ROOT, child_env, free_port, stop_process, wait_or_fail

from common.bus import Bus
from common.messages import Health
from common.sdnotify import ENV_SOCKET, Notifier, socket_address
from common.service import Service, ServiceConfig
from common.supervisor import ProcessSpec, Stack, StackSection, Supervisor, die_with_parent


@dataclass
class BeatConfig(ServiceConfig):
    health_hz: float = 20.0  # quick heartbeats (clock-Hz)


class Beat(Service):
    """Does nothing but beat; ``hang`` makes its heartbeat fail (a hung heartbeat)."""

    name = "beat"
    Config = BeatConfig

    def setup(self) -> None:
        self.hang = False
        self.timer(10.0, lambda: None, name="step")

    def health(self) -> Health:
        if self.hang:
            raise RuntimeError("heartbeat hangs")
        return super().health()


@pytest.fixture
def listener(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[socket.socket]:
    """A datagram socket in tmp, named by NOTIFY_SOCKET (as systemd's own)."""
    path = tmp_path / "notify"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(str(path))
    s.settimeout(5.0)
    monkeypatch.setenv(ENV_SOCKET, str(path))
    yield s
    s.close()


def fields(s: socket.socket, timeout: float = 5.0) -> dict[str, str]:
    """The next datagram's ``KEY=VALUE`` lines (socket.timeout after ``timeout`` s)."""
    s.settimeout(timeout)
    data = s.recv(4096).decode()
    return dict(line.split("=", 1) for line in data.splitlines())


def test_ready_watchdog_per_heartbeat_and_stopping(
    listener: socket.socket, memory_bus: Bus
) -> None:
    beats: list[Health] = []
    memory_bus.subscribe("health/beat", beats.append)
    node = Beat(memory_bus)
    node.start()
    try:
        first = fields(listener)
        assert first["READY"] == "1" and "started" in first["STATUS"]
        for n in range(1, 6):
            got = fields(listener)
            assert got.get("WATCHDOG") == "1", got
            assert got["STATUS"].startswith(("ok", "degraded")), got
            # Sent after its heartbeat was published: never ahead of the heartbeats.
            assert node.counters.get("health_errors", 0) == 0
            wait_or_fail(lambda n=n: len(beats) >= n, 5, f"heartbeat {n} on the bus")
    finally:
        node.stop()
    rest = []
    while True:  # the watchdogs still queued, then STOPPING
        got = fields(listener)
        rest.append(got)
        if "STOPPING" in got:
            break
    assert rest[-1] == {"STOPPING": "1"}


def test_no_watchdog_while_the_heartbeat_fails(listener: socket.socket, memory_bus: Bus) -> None:
    """A heartbeat that does not go out sends no WATCHDOG=1: systemd's watchdog fires."""
    node = Beat(memory_bus)
    node.start()
    try:
        assert fields(listener)["READY"] == "1"
        assert fields(listener)["WATCHDOG"] == "1"
        node.hang = True
        wait_or_fail(lambda: node.counters["health_errors"] >= 2, 5, "failing heartbeats")
        listener.setblocking(False)
        try:
            while True:  # drop what was sent before the heartbeat failed
                listener.recv(4096)
        except BlockingIOError:
            pass
        with pytest.raises(TimeoutError):
            fields(listener, timeout=0.5)  # 10 heartbeat periods without a watchdog
        node.hang = False
        assert fields(listener)["WATCHDOG"] == "1"  # back with the heartbeat
    finally:
        node.stop()


def test_abstract_namespace_socket(monkeypatch: pytest.MonkeyPatch, memory_bus: Bus) -> None:
    name = f"asv-test-{uuid.uuid4().hex}"
    assert socket_address(f"@{name}") == b"\0" + name.encode()
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(b"\0" + name.encode())
    monkeypatch.setenv(ENV_SOCKET, f"@{name}")
    node = Beat(memory_bus)
    node.start()
    try:
        assert fields(s)["READY"] == "1"
        assert fields(s)["WATCHDOG"] == "1"
    finally:
        node.stop()
        s.close()


@pytest.mark.parametrize("target", ["unset", "missing", "closed", "vsock"])
def test_unset_or_dead_socket_changes_nothing(
    target: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    memory_bus: Bus,
    caplog: pytest.LogCaptureFixture,
) -> None:
    if target == "unset":
        monkeypatch.delenv(ENV_SOCKET, raising=False)
    elif target == "missing":
        monkeypatch.setenv(ENV_SOCKET, str(tmp_path / "nobody-here"))
    elif target == "closed":  # the file is there, nobody reads it
        s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        s.bind(str(tmp_path / "closed"))
        s.close()
        monkeypatch.setenv(ENV_SOCKET, str(tmp_path / "closed"))
    else:
        monkeypatch.setenv(ENV_SOCKET, "vsock:2:1234")
    beats: list[Health] = []
    memory_bus.subscribe("health/beat", beats.append)
    with caplog.at_level(logging.WARNING, logger="asv.sdnotify"):
        node = Beat(memory_bus)
        node.start()
        try:
            wait_or_fail(lambda: len(beats) >= 5, 10, "five heartbeats")
            assert node.counters.get("health_errors", 0) == 0
            assert node.status == "ok"
        finally:
            node.stop()
    warnings = [r for r in caplog.records if r.name == "asv.sdnotify"]
    assert len(warnings) == (0 if target == "unset" else 1), [r.message for r in warnings]
    assert Notifier().enabled == (target in ("missing", "closed"))


def test_notifier_sends_nothing_without_a_socket(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(ENV_SOCKET, raising=False)
    n = Notifier()
    assert not n.enabled and not n.ready() and not n.watchdog("ok") and not n.stopping()
    assert socket_address("") is None and socket_address("relative/path") is None


def test_supervisor_children_do_not_inherit_the_notify_socket(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """`asv up` under systemd: the notifications are its own, not its children's."""
    monkeypatch.setenv(ENV_SOCKET, "/run/systemd/notify")
    monkeypatch.setenv("WATCHDOG_USEC", "10000000")
    stack = Stack(
        stack=StackSection(start_router=True),
        process=[ProcessSpec(name="p", run="planner")],
    )
    for c in Supervisor(stack).children:
        assert ENV_SOCKET not in c.env and "WATCHDOG_USEC" not in c.env


def test_the_router_process_notifies(listener: socket.socket, vehicle: str) -> None:
    """`asv run router` as a `Type=notify` unit runs it: READY=1, WATCHDOG=1, STOPPING=1."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    proc = subprocess.Popen(
        [sys.executable, "-m", "asv_cli", "run", "router", "--vehicle", vehicle, "--listen", ep],
        env=child_env(**{ENV_SOCKET: listener.getsockname()}),
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        preexec_fn=die_with_parent,
    )
    try:
        assert fields(listener, timeout=60)["READY"] == "1"
        assert fields(listener, timeout=10)["WATCHDOG"] == "1"
        proc.terminate()
        while "STOPPING" not in (got := fields(listener, timeout=10)):
            assert got.get("WATCHDOG") == "1", got
        assert proc.wait(timeout=10) == 0
    finally:
        stop_process(proc, 5)
