"""A throw-away simulator stack for tools and tests: router + ``asv run sim`` + services.

    with SimStack("tracking", services=("vehicle", "controller"), time_scale=4) as st:
        bus = st.client()          # a client Bus on the stack's router
        ...

Every port is a free loopback port (router, MAVLink, Ping360, Ping1D), the vehicle id is
random, and the children run under :class:`common.supervisor.Supervisor` (restart with
backoff, process groups) with ``ASV_TIME_SCALE`` / ``ASV_EPOCH`` set for all of them.
The simulator's camera is off unless asked for (it costs most of a core at 4x).
"""

from __future__ import annotations

import socket
import tempfile
import threading
import time
import uuid
from collections.abc import Sequence
from pathlib import Path

from common import clock
from common.bus import Bus, BusConfig
from common.supervisor import ProcessSpec, Stack, StackSection, Supervisor


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class SimStack:
    """Router, simulator and the named onboard services, on loopback, supervised."""

    def __init__(
        self,
        scenario: str = "tracking",
        services: Sequence[str] = ("vehicle",),
        time_scale: float = 1.0,
        camera: bool = False,
        extra_config: dict[str, str] | None = None,
    ) -> None:
        self.scenario = scenario
        self.services = tuple(services)
        self.time_scale = time_scale
        self.camera = camera
        self.extra = extra_config or {}
        self.vehicle = "s" + uuid.uuid4().hex[:9]
        self.ports = {k: _free_port() for k in ("router", "mavlink", "ping360", "ping1d")}
        self.router = f"tcp/127.0.0.1:{self.ports['router']}"
        self._tmp: tempfile.TemporaryDirectory | None = None
        self._sup: Supervisor | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._buses: list[Bus] = []

    def _configs(self, base: Path) -> dict[str, str]:
        p = self.ports
        files = {
            "sim": (
                f"camera_enabled = {'true' if self.camera else 'false'}\n"
                "[sim.devices]\n"
                f'mavlink_endpoint = "udpin:127.0.0.1:{p["mavlink"]}"\n'
                f"ping360_port = {p['ping360']}\nping1d_port = {p['ping1d']}\n"
            ),
            "vehicle": f'url = "udpout:127.0.0.1:{p["mavlink"]}"\n',
            "sonar": f"ping360_port = {p['ping360']}\nping1d_port = {p['ping1d']}\n",
        }
        out = {}
        for name in ("sim", *self.services):
            text = files.get(name, "") + self.extra.get(name, "")
            (base / f"{name}.toml").write_text(text)
            out[name] = f"{name}.toml"
        return out

    def __enter__(self) -> SimStack:
        self._tmp = tempfile.TemporaryDirectory(prefix="asv-simstack-")
        base = Path(self._tmp.name)
        cfg = self._configs(base)
        procs = [
            ProcessSpec(
                name="sim", run="sim", config=cfg["sim"], args=["--scenario", self.scenario]
            )
        ]
        procs += [ProcessSpec(name=s, run=s, config=cfg[s]) for s in self.services]
        stack = Stack(
            stack=StackSection(
                vehicle=self.vehicle,
                router=self.router,
                time_scale=self.time_scale,
                backoff_s=0.3,
                stable_s=5.0,
            ),
            env={"OMP_NUM_THREADS": "1"},
            process=procs,
            base=base,
        )
        epoch = time.time()
        self._sup = Supervisor(stack, epoch=epoch)
        # This process's clock must agree with the children's (same scale and epoch).
        self._saved_clock = clock.current()
        clock.configure(clock.ClockConfig(scale=self.time_scale, epoch=epoch))
        self._sup.start()
        self._thread = threading.Thread(target=self._poll, daemon=True)
        self._thread.start()
        return self

    def _poll(self) -> None:
        while not self._stop.wait(0.2):
            assert self._sup is not None
            self._sup.poll()

    def client(self) -> Bus:
        """A client Bus on this stack's router (closed with the stack)."""
        bus = Bus(BusConfig(mode="client", connect=[self.router], vehicle=self.vehicle))
        self._buses.append(bus)
        return bus

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        for b in self._buses:
            b.close()
        if self._sup is not None:
            self._sup.stop()
        clock.configure(self._saved_clock)
        if self._tmp is not None:
            self._tmp.cleanup()
