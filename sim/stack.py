"""A throw-away simulator stack for tools, tests and the demo: router + ``asv run sim`` +
services, on free loopback ports.

    with SimStack("tracking", services=("vehicle", "controller"), time_scale=4) as st:
        bus = st.client()          # a client Bus on the stack's router, connected
        ...

Every port is a free loopback port (router, MAVLink, Ping360, Ping1D, the dashboard), the
vehicle id is random, so a SimStack runs beside ``asv up --sim`` and beside other SimStacks. The
children run under :class:`common.supervisor.RunningStack` (restart with backoff,
process groups, stopped on exit) with ``ASV_TIME_SCALE`` / ``ASV_EPOCH`` set for all of
them. The simulator's camera is off unless asked for (it costs most of a core at 4x).
"""

from __future__ import annotations

import socket
import tempfile
import uuid
from collections.abc import Sequence
from pathlib import Path

from common.bus import Bus
from common.config import ConfigError
from common.supervisor import ProcessSpec, RunningStack, Stack, StackSection, load_stack

PORTS = ("router", "mavlink", "ping360", "ping1d", "webui")
SIM_STACK = Path(__file__).resolve().parents[1] / "common" / "stacks" / "sim.toml"
"""The bundled simulator stack (``asv up --sim``): which services, with which arguments."""


def sim_stack_args(path: Path = SIM_STACK) -> dict[str, list[str]]:
    """The arguments each service of the simulator stack file runs with (its ``run`` name
    -> ``args``; only those that have some), e.g. perception's ``--backend onnx``."""
    return {p.run: list(p.args) for p in load_stack(path).process if p.run and p.args}


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def device_configs(ports: dict[str, int], camera: bool) -> dict[str, str]:
    """TOML text per process that points the simulator's device emulators and the
    services that talk to them at ``ports``."""
    p = ports
    return {
        "sim": (
            f"camera_enabled = {'true' if camera else 'false'}\n"
            "[sim.devices]\n"
            f'mavlink_endpoint = "udpin:127.0.0.1:{p["mavlink"]}"\n'
            f"ping360_port = {p['ping360']}\nping1d_port = {p['ping1d']}\n"
        ),
        "vehicle": f'url = "udpout:127.0.0.1:{p["mavlink"]}"\n',
        "sonar": f"ping360_port = {p['ping360']}\nping1d_port = {p['ping1d']}\n",
        "webui": f'listen = "127.0.0.1:{p["webui"]}"\n',
    }


class SimStack:
    """Router, simulator and the named onboard services, on loopback, supervised."""

    def __init__(
        self,
        scenario: str | None = "tracking",
        services: Sequence[str] = ("vehicle",),
        time_scale: float = 1.0,
        camera: bool = False,
        extra_config: dict[str, str] | None = None,
        env: dict[str, str] | None = None,
        description: str = "heron-sim",
        args: dict[str, list[str]] | None = None,
    ) -> None:
        self.scenario = scenario
        self.description = description
        self.services = tuple(services)
        self.time_scale = time_scale
        self.camera = camera
        self.extra = extra_config or {}
        self.args = {k: list(v) for k, v in (args or {}).items()}
        self.env = {"OMP_NUM_THREADS": "1", **(env or {})}
        self.vehicle = "s" + uuid.uuid4().hex[:9]
        self.ports = {k: free_port() for k in PORTS}
        self.router = f"tcp/127.0.0.1:{self.ports['router']}"
        self._tmp: tempfile.TemporaryDirectory | None = None
        self._run: RunningStack | None = None

    @classmethod
    def like(cls, stack: Stack, camera: bool = True) -> SimStack:
        """A SimStack with the processes of a simulator stack file (``common/stacks/
        sim.toml``), their arguments included, but free ports and a random vehicle id.
        Processes must be ``run = NAME`` entries without config files."""
        names = []
        for p in stack.process:
            if not p.run or p.config:
                raise ConfigError(
                    f"process {p.name!r}: only run = NAME entries without a config file "
                    "can be moved to free ports"
                )
            if p.run != "sim":
                names.append(p.run)
        if "sim" not in [p.run for p in stack.process]:
            raise ConfigError("the stack has no sim process")
        return cls(
            scenario=None,
            services=names,
            time_scale=stack.stack.time_scale,
            camera=camera,
            env=stack.env,
            description=stack.stack.description,
            args={p.run: list(p.args) for p in stack.process if p.args},
        )

    def _configs(self, base: Path) -> dict[str, str]:
        files = device_configs(self.ports, self.camera)
        out = {}
        for name in ("sim", *self.services):
            text = files.get(name, "") + self.extra.get(name, "")
            (base / f"{name}.toml").write_text(text)
            out[name] = f"{name}.toml"
        return out

    def stack(self, base: Path) -> Stack:
        """The stack file this SimStack runs (config files written into ``base``)."""
        cfg = self._configs(base)
        args = ["--scenario", self.scenario] if self.scenario else []
        args += self.args.get("sim", [])
        procs = [ProcessSpec(name="sim", run="sim", config=cfg["sim"], args=args)]
        procs += [
            ProcessSpec(name=s, run=s, config=cfg[s], args=self.args.get(s, []))
            for s in self.services
        ]
        return Stack(
            stack=StackSection(
                vehicle=self.vehicle,
                description=self.description,
                router=self.router,
                time_scale=self.time_scale,
                backoff_s=0.3,
                stable_s=5.0,
            ),
            env=dict(self.env),
            process=procs,
            base=base,
        )

    def __enter__(self) -> SimStack:
        self._tmp = tempfile.TemporaryDirectory(prefix="asv-simstack-")
        try:
            self._run = RunningStack(self.stack(Path(self._tmp.name))).__enter__()
        except BaseException:
            self._tmp.cleanup()
            raise
        return self

    @property
    def supervisor(self):  # noqa: ANN201 - common.supervisor.Supervisor
        assert self._run is not None and self._run.sup is not None, "stack not running"
        return self._run.sup

    def client(self, timeout: float = 30.0) -> Bus:
        """A client Bus on this stack's router, connected (closed with the stack)."""
        assert self._run is not None, "stack not running"
        return self._run.client(timeout)

    def __exit__(self, *exc: object) -> None:
        if self._run is not None:
            self._run.__exit__(*exc)
        if self._tmp is not None:
            self._tmp.cleanup()
