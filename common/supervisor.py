"""``asv up --stack FILE``: start a stack's processes as supervised children.

A stack file is TOML (documented in ``docs/architecture.md``, example in
``common/stacks/local.toml``)::

    [stack]
    vehicle = "heron"                   # ASV_VEHICLE for every child
    description = "heron"               # ASV_VEHICLE_DESCRIPTION (common/vehicles/heron.toml)
    router = "tcp/127.0.0.1:7447"       # the router listens here, children connect here
    start_router = true                 # start `asv run router` first
    listen = []                         # the router's endpoints (default [router]; must
                                        # include it): e.g. loopback + Ethernet + Wi-Fi
    time_scale = 1.0                    # ASV_TIME_SCALE; ASV_EPOCH is set for all
    backoff_s = 0.5                     # first restart delay, doubled per quick crash
    backoff_max_s = 30.0
    stable_s = 10.0                     # a child up this long resets its backoff
    max_quick_failures = 5              # this many quick crashes in a row: given up
    watchdog_s = 15.0                   # no health/<name> for this long (wall s): restart

    [env]                               # extra environment for every child
    OMP_NUM_THREADS = "1"

    [[process]]
    name = "planner"                    # unique, used in logs
    run = "planner"                     # `asv run planner` ... or:
    # cmd = ["python", "-m", "x"]       # any command instead of `run`
    config = "planner.toml"             # --config, relative to the stack file
    args = []                           # extra arguments
    env = {}                            # extra environment for this child
    host = "atom"                       # started only by `asv up --host atom` (or no --host)
    restart = "always"                  # always | on-failure | never

An ``asv run NAME`` child runs as ``asv run NAME --vehicle V --connect ROUTER [--config
ABS] ARGS``, the router as ``asv run router --vehicle V --listen EP ...``, with the stack's
environment (:func:`launches`, :func:`stack_env`: the one definition ``asv systemd
install`` writes into units too, ``common.systemd``). ``NOTIFY_SOCKET`` (and the watchdog
variables) of a supervisor systemd started are not passed on.

Children run in their own process group, their output is prefixed with their
name, a child that exits is restarted with exponential backoff (what is left of
its process group is killed first), and SIGINT or SIGTERM stops them all
(SIGTERM to each process group, then SIGKILL after ``stop_timeout_s``). On Linux
a child gets SIGTERM when the supervisor dies (``PR_SET_PDEATHSIG``), so a killed
``asv up`` leaves no orphans. Start order does not matter to the services (they
wait for their router, ``common.bus``); the supervisor starts the router first
and waits until its port accepts (``router_wait_s``) so the others find it at once.

A child that cannot be started (its ``cmd`` does not exist), that exits 2 (it refused its
configuration or arguments: it would every time) or that crashes ``max_quick_failures``
times in a row, each within ``stable_s`` of its start, is given up: the reason is logged,
the stack is stopped and :meth:`Supervisor.run` (``asv up``) returns 1. A service (a
``run = NAME`` child, or a ``cmd`` child named NAME) heard on ``health/NAME`` that falls
silent for ``watchdog_s`` wall s (alive but hung) is killed and restarted, as systemd's
``WatchdogSec`` would (only while others are heard: a router outage restarts nobody). One
supervisor per vehicle id at a time: a second one is refused
(:class:`StackRunningError`; a lock file per vehicle in the supervisor's state folder,
released by the kernel when its holder dies), and so is a stack whose router address is
already taken.
"""

from __future__ import annotations

import ctypes
import fcntl
import json
import logging
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Literal

from common import clock
from common.bus import DEFAULT_ROUTER, DEFAULT_VEHICLE, ENV_CONNECT, ENV_VEHICLE
from common.config import ConfigError, from_dict, read_toml
from common.fileio import atomic_write_text
from common.vehicle import DEFAULT_DESCRIPTION, ENV_DESCRIPTION

log = logging.getLogger("asv.supervisor")

Restart = Literal["always", "on-failure", "never"]


@dataclass
class ProcessSpec:
    """One child of a stack."""

    name: str
    run: str = ""
    cmd: list[str] = field(default_factory=list)
    config: str = ""
    args: list[str] = field(default_factory=list)
    env: dict[str, str] = field(default_factory=dict)
    host: str = ""
    restart: Restart = "always"

    def __post_init__(self) -> None:
        if bool(self.run) == bool(self.cmd):
            raise ValueError(f"process {self.name!r}: give exactly one of run or cmd")


@dataclass
class StackSection:
    vehicle: str = DEFAULT_VEHICLE
    """The bus id (``asv/<vehicle>/``)."""
    description: str = DEFAULT_DESCRIPTION
    """The vehicle description (``common/vehicles/<name>.toml``, ``common.vehicle``) every
    child reads its geometry from (``ASV_VEHICLE_DESCRIPTION``)."""
    router: str = DEFAULT_ROUTER
    """The endpoint every child connects to (``--connect``, ``ASV_ZENOH_CONNECT``)."""
    start_router: bool = True
    listen: list[str] = field(default_factory=list)
    """The started router's listen endpoints (``--listen`` each); empty = ``[router]``.
    When given it must include ``router`` (the children connect there)."""
    time_scale: float = 1.0
    backoff_s: float = 0.5
    backoff_max_s: float = 30.0
    stable_s: float = 10.0
    stop_timeout_s: float = 5.0
    router_wait_s: float = 10.0
    auth: bool = False
    """Zenoh user/password authentication and access control on the router
    (``common.acl``): every process its own user, allowed only its declared ports."""
    credentials: str = ""
    """With ``auth``: the folder (relative to the stack file, or absolute) of the password
    files, the router's dictionary and ``acl.json``; "" = ``$XDG_STATE_HOME/asv-nav/
    credentials/<vehicle>``. Made (0700/0600) by the ``asv up`` that starts the router; a
    host without the router (the Jetson) needs a copy of it."""
    max_quick_failures: int = 5
    """Crashes in a row, each within ``stable_s`` of the start, before a child is given up."""
    watchdog_s: float = 15.0
    """Wall s without ``health/<name>`` from a service heard before: killed and restarted
    (0 = no watchdog)."""


@dataclass
class Stack:
    """A parsed stack file; ``base`` is the folder relative paths are resolved against."""

    stack: StackSection = field(default_factory=StackSection)
    env: dict[str, str] = field(default_factory=dict)
    process: list[ProcessSpec] = field(default_factory=list)
    base: Path = Path(".")

    def __post_init__(self) -> None:
        names = [p.name for p in self.process]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"duplicate process names {dup}")
        if "router" in names and self.stack.start_router:
            raise ValueError("a process is named 'router' while start_router = true")
        st = self.stack
        if not (math.isfinite(st.time_scale) and st.time_scale > 0):
            raise ValueError(f"stack.time_scale must be a finite number > 0, got {st.time_scale}")
        for name in ("backoff_s", "backoff_max_s", "stable_s", "stop_timeout_s", "router_wait_s"):
            v = getattr(st, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"stack.{name} must be a finite number > 0, got {v}")
        if not (math.isfinite(st.watchdog_s) and st.watchdog_s >= 0):
            raise ValueError(f"stack.watchdog_s must be >= 0 (0 = off), got {st.watchdog_s}")
        if st.max_quick_failures < 1:
            raise ValueError(f"stack.max_quick_failures must be >= 1, got {st.max_quick_failures}")
        if self.stack.listen and self.stack.router not in self.stack.listen:
            raise ValueError(
                f"stack.listen {self.stack.listen} does not include stack.router "
                f"{self.stack.router!r}, where the children connect"
            )


def load_stack(path: str | Path) -> Stack:
    """Read and validate a stack TOML; ``ConfigError`` names what is wrong."""
    p = Path(path)
    data = read_toml(p)
    try:
        st = from_dict(Stack, data)
    except ConfigError as e:
        raise ConfigError(f"stack file {p}: {e}") from e
    st.base = p.resolve().parent
    for proc in st.process:
        if proc.config and not (st.base / proc.config).is_file():
            raise ConfigError(
                f"stack file {p}: process {proc.name!r} config "
                f"{st.base / proc.config} does not exist"
            )
    return st


def asv_command(*args: str) -> list[str]:
    """The command line of ``asv ARGS`` with this interpreter (works without PATH)."""
    return [sys.executable, "-m", "asv_cli", *args]


# The service manager's notification variables (``common.sdnotify``): they belong to the
# process systemd started (``asv up`` itself), never to its children.
_NOT_INHERITED = ("NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID")


@dataclass
class Launch:
    """One process of a stack as it is started, by the supervisor (which lays ``env`` over
    its own inherited environment) or by a systemd unit (``common.systemd``)."""

    spec: ProcessSpec
    argv: list[str]
    env: dict[str, str]
    """What the stack sets (``[env]``, the clock, vehicle, description, router, the
    process's own ``env``): the environment on top of the inherited one."""


def stack_env(stack: Stack, epoch: float | None) -> dict[str, str]:
    """The environment a stack gives every child: its ``[env]``, then ``ASV_EPOCH``
    (``epoch``, Unix s; left out when None), ``ASV_TIME_SCALE``, ``ASV_VEHICLE``,
    ``ASV_VEHICLE_DESCRIPTION``, ``ASV_ZENOH_CONNECT`` (the router) and
    ``PYTHONUNBUFFERED=1`` unless ``[env]`` sets it."""
    s = stack.stack
    env = dict(stack.env)
    if epoch is not None:
        env[clock.ENV_EPOCH] = repr(float(epoch))
    env[clock.ENV_SCALE] = repr(float(s.time_scale))
    env[ENV_VEHICLE] = s.vehicle
    env[ENV_DESCRIPTION] = s.description
    env[ENV_CONNECT] = s.router
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


ACL_FILE = "acl.json"


def credentials_dir(stack: Stack) -> Path:
    """The stack's credentials folder (absolute)."""
    from common.fileio import state_dir

    if not stack.stack.credentials:
        return state_dir("credentials") / stack.stack.vehicle
    return (stack.base / stack.stack.credentials).resolve()


def user_of(spec: ProcessSpec) -> str:
    """The bus user of a process: its service name (``run``), else its process name."""
    return spec.run or spec.name


def prepare_auth(stack: Stack, ports: Mapping[str, Mapping[str, Any]]) -> Path:
    """On the router's host: credentials for every process of ``stack`` and every service
    ``ports`` names (service name → its declared ports, as ``Service.ports()`` gives them),
    the router and the operator, and the router's ``acl.json``; elsewhere: check that this
    host's password files are there (ConfigError naming them). Returns the folder."""
    from common.acl import OPERATOR, access_control, ensure_credentials, password_path

    folder = credentials_dir(stack)
    mine = {user_of(p) for p in stack.process} | {OPERATOR}
    if not stack.stack.start_router:  # the router's host owns the credentials
        missing = sorted(u for u in mine if not password_path(folder, u).is_file())
        if missing:
            raise ConfigError(
                f"stack.auth: no password files for {missing} in {folder}: copy the "
                "credentials folder from the host that runs the router"
            )
        return folder
    # Every service the ports name (the other hosts' too: perception on the Jetson).
    users = mine | set(ports) | {"router"}
    ensure_credentials(folder, users)
    rules = access_control(stack.stack.vehicle, {u: ports.get(u, {}) for u in users - {OPERATOR}})
    atomic_write_text(folder / ACL_FILE, json.dumps(rules, indent=1) + "\n", mode=0o600)
    return folder


def router_listen(stack: Stack) -> list[str]:
    """The started router's listen endpoints: ``stack.listen``, else ``[stack.router]``."""
    return list(stack.stack.listen) or [stack.stack.router]


def launches(
    stack: Stack, host: str = "", epoch: float | None = None, asv: list[str] | None = None
) -> list[Launch]:
    """Every process the stack starts (on ``host``: its processes and the host-less ones;
    "" = all), the router first when ``start_router``: its command line and environment.

    ``asv`` is the command prefix of ``asv`` (default :func:`asv_command`'s, this
    interpreter; a systemd unit gives the absolute path of the ``asv`` executable). An
    ``asv run NAME`` process gets ``--vehicle`` and ``--connect`` (the stack's router),
    then ``--config`` (absolute) and its ``args``; the router ``--vehicle`` and one
    ``--listen`` per endpoint; a ``cmd`` process runs as written."""
    prefix = list(asv) if asv is not None else asv_command()
    s = stack.stack
    env = stack_env(stack, epoch)
    out: list[Launch] = []
    creds = credentials_dir(stack) if s.auth else None

    def auth_env(user: str) -> dict[str, str]:
        if creds is None:
            return {}
        from common.acl import password_path
        from common.bus import ENV_PASSWORD_FILE, ENV_USER

        return {ENV_USER: user, ENV_PASSWORD_FILE: str(password_path(creds, user))}

    if s.start_router:
        argv = [*prefix, "run", "router", "--vehicle", s.vehicle]
        for ep in router_listen(stack):
            argv += ["--listen", ep]
        if creds is not None:
            from common.acl import DICTIONARY

            argv += ["--auth-dictionary", str(creds / DICTIONARY), "--acl", str(creds / ACL_FILE)]
        out.append(Launch(ProcessSpec(name="router", run="router"), argv, dict(env)))
    for p in stack.process:
        if host and p.host and p.host != host:
            continue
        if p.cmd:
            argv = list(p.cmd)
        else:
            argv = [*prefix, "run", p.run, "--vehicle", s.vehicle, "--connect", s.router]
        if p.config:
            argv += ["--config", str(stack.base / p.config)]
        argv += p.args
        out.append(Launch(p, argv, {**env, **auth_env(user_of(p)), **p.env}))
    return out


_PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    """In the forked child: SIGTERM when the parent thread dies (Linux; no-op elsewhere)."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


def tcp_address(endpoint: str) -> tuple[str, int] | None:
    """(host, port) of a ``tcp/HOST:PORT`` Zenoh endpoint, else None."""
    if not endpoint.startswith("tcp/"):
        return None
    host, _, port = endpoint[4:].split("#")[0].rpartition(":")
    try:
        return host.strip("[]"), int(port)
    except ValueError:
        return None


def wait_listening(endpoint: str, timeout: float, alive: Callable[[], bool] = lambda: True) -> bool:
    """Block until a TCP endpoint accepts a connection (``timeout`` s; False if not, or
    as soon as ``alive()`` turns false). Non-TCP endpoints are not probed (True)."""
    addr = tcp_address(endpoint)
    if addr is None:
        return True
    t_end = time.monotonic() + timeout
    delay = 0.01
    while alive():
        try:
            with socket.create_connection(addr, timeout=0.5):
                return True
        except OSError:
            pass
        if time.monotonic() + delay > t_end:
            return False
        time.sleep(delay)  # polling the port: the event itself has no notification
        delay = min(0.2, delay * 2)
    return False


class Child:
    """A supervised child process with its restart bookkeeping."""

    def __init__(self, spec: ProcessSpec, argv: list[str], env: dict[str, str]) -> None:
        self.spec = spec
        self.argv = argv
        self.env = env
        self.proc: subprocess.Popen[bytes] | None = None
        self.started_at = 0.0
        self.restarts = 0
        self.quick_failures = 0
        self.next_start = 0.0
        self.hold_until = 0.0  # no restart before this (monotonic s; Supervisor.kill)
        self.done = False
        self.failed = ""  # why it was given up ("" = it was not)
        self.heard = 0.0  # monotonic s of its latest health/<name> since its start (0 = none)

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc else None

    def start(self) -> None:
        """Start the process (OSError when it cannot be: no such command, not executable)."""
        self.heard = 0.0
        self.proc = subprocess.Popen(
            self.argv,
            env=self.env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            preexec_fn=die_with_parent,
        )
        self.started_at = time.monotonic()
        threading.Thread(
            target=_relay, args=(self.spec.name, self.proc.stdout), daemon=True
        ).start()
        log.info("started %s (pid %d): %s", self.spec.name, self.proc.pid, " ".join(self.argv))

    def signal(self, sig: int) -> None:
        """Signal the child's whole process group (also after the leader exited: what it
        left behind in its group gets the signal too)."""
        if self.proc is None:
            return
        try:
            os.killpg(self.proc.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass


def _relay(name: str, stream: IO[bytes] | None) -> None:
    """Copy a child's output to ours, each line prefixed with its name."""
    if stream is None:
        return
    out = sys.stderr
    for line in iter(stream.readline, b""):
        out.write(f"[{name}] {line.decode(errors='replace')}")
        out.flush()


def client_config(stack: Stack, user: str = ""):  # noqa: ANN201 - common.bus.BusConfig
    """A client BusConfig on ``stack``'s router; on an authenticated stack as ``user``
    (default the read-only operator) with that user's password file."""
    from common.acl import OPERATOR, password_path
    from common.bus import BusConfig

    s = stack.stack
    if not s.auth:
        return BusConfig(mode="client", connect=[s.router], vehicle=s.vehicle)
    who = user or OPERATOR
    pw = str(password_path(credentials_dir(stack), who))
    return BusConfig(
        mode="client", connect=[s.router], vehicle=s.vehicle, user=who, password_file=pw
    )


class StackRunningError(RuntimeError):
    """The stack (its vehicle id, or its router's address) is already running."""


def stack_lock(vehicle: str) -> int:
    """Take the per-vehicle supervisor lock (an ``flock`` on
    ``state_dir("supervisor")/<vehicle>.lock``, which holds the holder's pid); returns the
    open descriptor (the lock lives as long as it, or the process); StackRunningError
    naming the holder when another process has it."""
    from common.fileio import state_dir

    path = state_dir("supervisor") / f"{vehicle}.lock"
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
        os.close(fd)
        raise StackRunningError(
            f"the stack of vehicle {vehicle!r} is already running (supervisor pid {holder}, "
            f"lock {path}); stop it first"
        ) from None
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    return fd


def router_taken(endpoint: str) -> bool:
    """Whether something already accepts connections on a TCP router endpoint."""
    addr = tcp_address(endpoint)
    if addr is None:
        return False
    try:
        with socket.create_connection(addr, timeout=0.5):
            return True
    except OSError:
        return False


class Supervisor:
    """Starts a stack's children, restarts them with backoff, stops them all."""

    def __init__(
        self,
        stack: Stack,
        host: str = "",
        epoch: float | None = None,
        ports: Mapping[str, Mapping[str, Any]] | None = None,
    ) -> None:
        self.stack = stack
        self.ports = ports
        env_epoch = os.environ.get(clock.ENV_EPOCH)
        self.epoch = epoch if epoch is not None else float(env_epoch or time.time())
        inherited = {k: v for k, v in os.environ.items() if k not in _NOT_INHERITED}
        self.children: list[Child] = [
            Child(ln.spec, ln.argv, {**inherited, **ln.env})
            for ln in launches(stack, host=host, epoch=self.epoch)
        ]
        self._stop = threading.Event()
        self._lock_fd: int | None = None
        self._bus = None  # the watchdog's health subscription (common.bus.Bus)
        self._heard_any = 0.0  # monotonic s of the latest health/* of anyone

    def child(self, name: str) -> Child:
        return next(c for c in self.children if c.spec.name == name)

    @property
    def failed(self) -> list[Child]:
        """The children given up."""
        return [c for c in self.children if c.failed]

    def _give_up(self, c: Child, why: str) -> None:
        c.failed, c.done = why, True
        log.error("%s given up: %s", c.spec.name, why)

    def _launch(self, c: Child) -> bool:
        """Start ``c``; a command that cannot be started is given up (False)."""
        try:
            c.start()
        except OSError as e:
            self._give_up(c, f"cannot start {c.argv[0]!r}: {e.strerror or e}")
            return False
        return True

    def start(self) -> None:
        """Refuse a stack already running (StackRunningError), then start every child;
        after the router, wait until it listens (bounded); then the health watchdog."""
        s = self.stack.stack
        if s.auth and self.ports is None:
            raise ConfigError("stack.auth needs the services' declared ports (asv up has them)")
        self._lock_fd = stack_lock(s.vehicle)
        if s.auth:
            assert self.ports is not None
            prepare_auth(self.stack, self.ports)
        if s.start_router and any(c.spec.name == "router" for c in self.children):
            taken = [ep for ep in router_listen(self.stack) if router_taken(ep)]
            if taken:
                self._release()
                raise StackRunningError(
                    f"something already listens on {', '.join(taken)} (another stack's "
                    "router?); stop it or give this stack another router address"
                )
        for c in self.children:
            if not self._launch(c):
                continue
            if c.spec.name == "router" and c.spec.run == "router":
                ep, proc = self.stack.stack.router, c.proc
                assert proc is not None
                wait_s = self.stack.stack.router_wait_s
                up = wait_listening(ep, wait_s, lambda p=proc: p.poll() is None)
                if not up:
                    log.warning(
                        "router not listening on %s after %.0f s (exit code %s); "
                        "starting the others anyway, they wait for it",
                        ep,
                        wait_s,
                        proc.poll(),
                    )
        if s.watchdog_s > 0 and any(c.spec.name != "router" for c in self.children):
            self._watch_health()

    def _watch_health(self) -> None:
        """Subscribe to ``health/*`` on the stack's router: each arrival marks its service
        heard (wall time) for the watchdog."""
        from common.bus import Bus
        from common.messages import Health

        # health/<service>: a `run = NAME` child's NAME, a `cmd` child's process name
        by_run = {c.spec.run or c.spec.name: c for c in self.children if c.spec.name != "router"}

        def heard(topic: str, m: Health) -> None:
            self._heard_any = time.monotonic()
            c = by_run.get(topic.split("/", 1)[1])
            if c is not None and c.pid is not None and m.counters.get("pid") == c.pid:
                c.heard = time.monotonic()  # this process's own beat, not its predecessor's

        self._bus = Bus(client_config(self.stack))
        self._bus.subscribe("health/*", heard, msg_type=Health)

    def _release(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    def poll(self) -> None:
        """Reap exited children and (re)start the due ones; call periodically."""
        s = self.stack.stack
        now = time.monotonic()
        for c in self.children:
            if c.done or c.proc is None:
                continue
            rc = c.proc.poll()
            if rc is None:
                if now - c.started_at >= s.stable_s:
                    c.quick_failures = 0
                # Silent while others (the router's own beat at least) are heard: hung. When
                # nobody is heard (the router or this supervisor's link down) nobody is killed.
                silent = now - c.heard > s.watchdog_s and self._heard_any - c.heard > s.watchdog_s
                if s.watchdog_s > 0 and c.heard and silent:
                    log.error(
                        "%s: no health for %.0f s (hung?): killing it for a restart",
                        c.spec.name,
                        now - c.heard,
                    )
                    c.heard = 0.0
                    c.signal(signal.SIGKILL)
                continue
            if c.next_start == 0.0:
                c.signal(signal.SIGKILL)  # whatever the child left in its process group
                up = now - c.started_at
                if rc == 2:
                    self._give_up(c, "exited 2: it refused its configuration or arguments")
                    continue
                restart = c.spec.restart == "always" or (c.spec.restart == "on-failure" and rc != 0)
                if not restart:
                    log.warning(
                        "%s exited with %s; not restarted (restart=%s)",
                        c.spec.name,
                        rc,
                        c.spec.restart,
                    )
                    c.done = True
                    continue
                c.quick_failures = c.quick_failures + 1 if up < s.stable_s else 1
                if c.quick_failures >= s.max_quick_failures:
                    self._give_up(
                        c,
                        f"exited with {rc} {c.quick_failures} times in a row, each within "
                        f"{s.stable_s:g} s of its start",
                    )
                    continue
                delay = min(s.backoff_max_s, s.backoff_s * 2 ** (c.quick_failures - 1))
                c.next_start = max(now + delay, c.hold_until)
                log.warning(
                    "%s exited with %s after %.1f s; restarting in %.1f s",
                    c.spec.name,
                    rc,
                    up,
                    delay,
                )
            elif now >= c.next_start:
                c.next_start = 0.0
                c.restarts += 1
                self._launch(c)

    def kill(self, name: str, sig: int = signal.SIGKILL, down_s: float = 0.0) -> int:
        """Send ``sig`` to child ``name``'s process group (a fault drill: ``kill -9``) and
        keep it down at least ``down_s`` wall s before the usual restart (e.g. the router
        gone for 5 s). Returns the pid signalled; ValueError for an unknown name, a child
        not running or a negative ``down_s``."""
        if not down_s >= 0:
            raise ValueError(f"down_s must be >= 0, got {down_s}")
        c = next((c for c in self.children if c.spec.name == name), None)
        if c is None:
            raise ValueError(f"no process {name!r} in the stack")
        if c.proc is None or c.proc.poll() is not None:
            raise ValueError(f"{name} is not running")
        c.hold_until = time.monotonic() + down_s
        pid = c.proc.pid
        c.signal(sig)
        log.warning("%s (pid %d) sent %s; down at least %.1f s", name, pid, sig, down_s)
        return pid

    def stop(self) -> None:
        """SIGTERM every child (router last), SIGKILL what is left after the timeout."""
        self._stop.set()
        if self._bus is not None:
            self._bus.close()
            self._bus = None
        order = [c for c in self.children if c.spec.name != "router"]
        order += [c for c in self.children if c.spec.name == "router"]
        for c in order:
            c.signal(signal.SIGTERM)
        deadline = time.monotonic() + self.stack.stack.stop_timeout_s
        for c in order:
            if c.proc is None:
                continue
            try:
                c.proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                log.warning("%s did not stop in time; killing", c.spec.name)
                c.signal(signal.SIGKILL)
                c.proc.wait(timeout=5)
        self._release()
        log.info("all children stopped")

    def request_stop(self) -> None:
        """Ask ``run`` to stop the stack (thread-safe)."""
        self._stop.set()

    def run(self, duration: float | None = None) -> int:
        """Start, supervise until SIGINT/SIGTERM (or ``duration`` s, or a child given up),
        stop all. Returns 0, or 1 when a child was given up (each one's reason logged)."""

        def on_signal(signum: int, _frame: object) -> None:
            log.info("received %s; stopping the stack", signal.Signals(signum).name)
            self._stop.set()

        signal.signal(signal.SIGINT, on_signal)
        signal.signal(signal.SIGTERM, on_signal)
        t_end = None if duration is None else time.monotonic() + duration
        try:
            self.start()
            while not self.failed and not self._stop.wait(0.2):
                self.poll()
                if t_end is not None and time.monotonic() >= t_end:
                    break
        finally:
            self.stop()
        for c in self.failed:
            log.error("stack stopped: %s was given up (%s)", c.spec.name, c.failed)
        return 1 if self.failed else 0


class RunningStack:
    """A stack supervised from a background thread for the life of a ``with`` block:

        with RunningStack(stack) as rs:
            bus = rs.client()          # a client Bus on the stack's router, connected
            ...

    This process's clock is set to the children's (same scale and epoch) meanwhile, and
    on exit (also after an exception) every child's process group is stopped."""

    def __init__(
        self,
        stack: Stack,
        epoch: float | None = None,
        host: str = "",
        ports: Mapping[str, Mapping[str, Any]] | None = None,
    ) -> None:
        self.stack = stack
        self.epoch = time.time() if epoch is None else epoch
        self.host = host
        self.ports = ports
        self.sup: Supervisor | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._buses: list = []
        self._saved_clock: clock.ClockConfig | None = None

    @property
    def router(self) -> str:
        return self.stack.stack.router

    @property
    def vehicle(self) -> str:
        return self.stack.stack.vehicle

    def __enter__(self) -> RunningStack:
        self.sup = Supervisor(self.stack, host=self.host, epoch=self.epoch, ports=self.ports)
        self._saved_clock = clock.current()
        clock.configure(clock.ClockConfig(scale=self.stack.stack.time_scale, epoch=self.epoch))
        try:
            self.sup.start()
        except BaseException:
            self.__exit__()
            raise
        self._thread = threading.Thread(target=self._poll, name="stack:poll", daemon=True)
        self._thread.start()
        return self

    def _poll(self) -> None:
        while not self._stop.wait(0.2):  # the supervision cadence, not a synchronisation
            assert self.sup is not None
            self.sup.poll()

    def client(self, timeout: float = 30.0, user: str = ""):  # noqa: ANN201 - common.bus.Bus
        """A client Bus on the stack's router, connected within ``timeout`` wall seconds
        (``BusError`` naming the router otherwise); closed with the stack. On an
        authenticated stack it is ``user``'s (default the read-only operator)."""
        from common.bus import Bus

        bus = Bus(client_config(self.stack, user))
        self._buses.append(bus)
        bus.require_connected(timeout)
        return bus

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(2.0)
        for b in self._buses:
            b.close()
        if self.sup is not None:
            self.sup.stop()
        if self._saved_clock is not None:
            clock.configure(self._saved_clock)
