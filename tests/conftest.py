"""Shared fixtures: isolated memory buses, a real Zenoh router on a random loopback port."""

from __future__ import annotations

import subprocess
import sys
import uuid
from collections.abc import Iterator

import pytest
from helpers import ROOT, child_env, free_port, stop_process, wait_port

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
    proc = subprocess.Popen(
        [sys.executable, "-m", "common.cli", "run", "router", "--listen", ep, "--vehicle", vehicle],
        env=child_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        cwd=ROOT,
    )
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
