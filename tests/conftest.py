"""Shared fixtures: isolated memory buses, a real Zenoh router on a random loopback port;
and a session-end check that fails the run naming any process the suite started that is
still alive (every child inherits ``ASVNAV_TEST_SESSION``; the check reads /proc)."""

from __future__ import annotations

import os
import sys
import uuid
from collections.abc import Iterator

import pytest
from support.helpers import (
    SESSION_MARK,
    free_port,
    kill_processes,
    processes_with_env,
    start_router,
    stop_process,
    wait_for,
    wait_port,
)

from common.bus import Bus, BusConfig


@pytest.fixture
def vehicle() -> str:
    """A random vehicle id, so parallel runs never cross-talk."""
    return "t" + uuid.uuid4().hex[:10]


@pytest.fixture
def memory_bus(vehicle: str) -> Iterator[Bus]:
    bus = Bus.memory(vehicle)
    yield bus
    bus.close()


@pytest.fixture
def router(vehicle: str) -> Iterator[str]:
    """A real router (`asv run router`) on a random loopback port; yields its endpoint."""
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    proc = start_router(ep, vehicle)
    try:
        wait_port(port)
        yield ep
    finally:
        stop_process(proc, 5)


@pytest.fixture
def client_bus(router: str, vehicle: str) -> Iterator[Bus]:
    bus = Bus(BusConfig(mode="client", connect=[router], vehicle=vehicle))
    yield bus
    bus.close()


def pytest_configure(config: pytest.Config) -> None:
    # Only the controlling pytest process sets the mark; everything it starts inherits it.
    os.environ.setdefault(SESSION_MARK, uuid.uuid4().hex)
    # State (supervisor locks, generated credentials, services' default state folders) in a
    # folder of this run's, never the user's ~/.local/state; children inherit it; removed
    # at the end of the session.
    import tempfile

    global _STATE_HOME
    _STATE_HOME = tempfile.mkdtemp(prefix="asvnav-test-state-")
    os.environ["XDG_STATE_HOME"] = _STATE_HOME


_STATE_HOME = ""


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    try:
        _check_processes(session)
    finally:
        if _STATE_HOME:
            import shutil

            shutil.rmtree(_STATE_HOME, ignore_errors=True)


def _check_processes(session: pytest.Session) -> None:
    mark = os.environ.get(SESSION_MARK)
    if not mark:
        return
    # A stack stopping in a teardown may still be exiting: give it a moment.
    if wait_for(lambda: not processes_with_env(SESSION_MARK, mark), timeout=5.0):
        return
    left = processes_with_env(SESSION_MARK, mark)
    if not left:
        return
    kill_processes(left)
    lines = [f"  pid {pid}: {cmd}" for pid, cmd in sorted(left.items())]
    text = "processes started by the test suite are still alive (killed now):\n" + "\n".join(lines)
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    if reporter is not None:
        reporter.write_sep("=", "leaked processes", red=True)
        reporter.write_line(text)
    else:
        print(text, file=sys.stderr)
    session.exitstatus = pytest.ExitCode.TESTS_FAILED
