"""The runtime every onboard service uses (DESIGN "Bus", "Commands").

A service is a ``Service`` subclass: a typed config (a ``ServiceConfig``
subclass with the paper's values as defaults, overridable from TOML), a
``setup()`` that declares subscriptions, timers and queryables, and its
algorithm in plain modules. The runtime adds:

- ``timer(hz, fn)``: a thread calling ``fn`` at ``hz`` clock-Hz (``common.clock``),
  measuring the rate it achieves and how long each call takes; an exception
  in ``fn`` is logged and counted, never fatal.
- the 1 Hz ``health/<service>`` heartbeat: status (ok/degraded/failed),
  message, measured loop rate of the main timer, counters (the service's own
  plus its subscriptions' received/dropped_bad; ``loops`` and ``loop_overruns``, the main
  timer's calls and those that overran their period: whether the machine keeps up; not
  for a loop whose work paces it, ``timer(..., hz_is_limit=True)``: the sonar's, the
  planner's),
  latency of the main loop (ms).
- clean shutdown on SIGINT/SIGTERM; logging with service name and time.
- systemd notification (``common.sdnotify``, when ``$NOTIFY_SOCKET`` is set, as in a
  ``Type=notify`` unit of ``asv systemd install``): ``READY=1`` once started,
  ``WATCHDOG=1`` with ``STATUS=`` the health after every heartbeat published (so
  ``WatchdogSec=`` restarts a service whose heartbeat stopped), ``STOPPING=1`` on stop.
- start order: a service started before its router runs (its timers, devices
  and failsafes work) and joins the bus when the router comes; while it has no
  router, and again while a restarted router is away, its health says
  ``waiting for router ENDPOINT`` (degraded) and the log says so once per
  outage (``router_outages`` counts them).

A node is constructed with a ``Bus``, so tests hand several nodes one shared
``Bus.memory()`` and drive them without processes.

Declared inputs and outputs (as dora-rs nodes declare theirs): every service names, as
class attributes mapping a key (under ``asv/<vehicle>/``; ``*`` matches one segment, ``**``
any number: the recorder's one input ``**`` → ``Message``, subscribed ``raw``) to its
message type, what it ``inputs`` (subscribes to), ``outputs`` (publishes; its own
``health/<name>`` is implicit), ``serves`` (queryables it answers, request type) and
``calls`` (queryables it queries). The runtime refuses to wire an undeclared key
(``UndeclaredKeyError``), so the declarations are what the node really does;
``tests/test_node_ports.py`` checks them against the topic table, and ``asv topic graph``
draws them.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal, TypeVar

from common import clock
from common.bus import Bus, BusConfig, BusError, Subscription, add_bus_args
from common.config import ConfigError, load
from common.messages import Health, Message, MessageError, Reply
from common.sdnotify import Notifier

Status = Literal["ok", "degraded", "failed"]
Ports = dict[str, type[Message]]
S = TypeVar("S", bound="Service")
LOG_FORMAT = "%(asctime)s.%(msecs)03d %(levelname)-7s %(name)s: %(message)s"
LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")


@dataclass
class ServiceConfig:
    """Settings every service has; services subclass this and add their own sections."""

    bus: BusConfig = field(default_factory=BusConfig)
    health_hz: float = 1.0
    log_level: str = "INFO"


class Timer:
    """Calls ``fn()`` at ``hz`` clock-Hz on its own thread; measures rate and call time."""

    def __init__(self, name: str, hz: float, fn: Callable[[], None], service: Service) -> None:
        self.name = name
        self.rate = clock.Rate(hz)
        self.fn = fn
        self.service = service
        self.calls = 0
        self.hz_is_limit = False
        self.errors = 0
        self.last_ms = 0.0
        self.mean_ms = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=self._run, name=f"{service.name}:{name}", daemon=True
        )

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            t0 = time.perf_counter()
            try:
                self.fn()
            except Exception:  # noqa: BLE001 - a loop bug is counted, the service lives on
                self.errors += 1
                self.service.count(f"{self.name}_errors")
                self.service.log.exception("timer %s raised", self.name)
            self.last_ms = (time.perf_counter() - t0) * 1e3
            self.mean_ms += (self.last_ms - self.mean_ms) * (0.2 if self.calls else 1.0)
            self.calls += 1
            self.rate.sleep(self._stop.wait)

    def stop(self) -> None:
        self._stop.set()
        if threading.current_thread() is not self._thread and self._thread.is_alive():
            self._thread.join(timeout=2.0)


class UndeclaredKeyError(RuntimeError):
    """A service wired a key its class does not declare (a programming error)."""


def key_matches(pattern: str, key: str) -> bool:
    """True when ``key`` matches ``pattern`` segment by segment (``*`` = one segment, ``**``
    = any number of segments, as in Zenoh: the recorder's input ``**`` is every key)."""
    pat, parts = pattern.split("/"), key.split("/")
    if "**" not in pat:
        return len(pat) == len(parts) and all(
            p == k or (p == "*" and k != "") for p, k in zip(pat, parts, strict=True)
        )
    return _match_segments(pat, parts)


def _match_segments(pat: list[str], parts: list[str]) -> bool:
    if not pat:
        return not parts
    if pat[0] == "**":
        return any(_match_segments(pat[1:], parts[i:]) for i in range(len(parts) + 1))
    return (
        bool(parts)
        and (pat[0] == parts[0] or (pat[0] == "*" and parts[0] != ""))
        and (_match_segments(pat[1:], parts[1:]))
    )


class Service:
    """Base of every onboard process; subclasses set ``name``, ``Config`` and their ports."""

    name: ClassVar[str] = "service"
    Config: ClassVar[type[ServiceConfig]] = ServiceConfig
    inputs: ClassVar[Ports] = {}
    """Keys it subscribes to → message type."""
    outputs: ClassVar[Ports] = {}
    """Keys it publishes → message type (``health/<name>`` is implicit)."""
    serves: ClassVar[Ports] = {}
    """Queryables it answers → request type."""
    calls: ClassVar[Ports] = {}
    """Queryables it queries → request type."""

    @classmethod
    def ports(cls) -> dict[str, Ports]:
        """The declared ports by kind (inputs, outputs, serves, calls)."""
        return {
            "inputs": dict(cls.inputs),
            "outputs": {**cls.outputs, f"health/{cls.name}": Health},
            "serves": dict(cls.serves),
            "calls": dict(cls.calls),
        }

    def _declared(self, kind: str, key: str) -> None:
        if key in self.wired[kind]:
            return
        if not any(key_matches(p, key) for p in self.ports()[kind]):
            raise UndeclaredKeyError(
                f"{type(self).__name__} ({self.name}) uses {key!r} but does not declare it "
                f"in {kind} (declared: {sorted(self.ports()[kind])})"
            )
        self.wired[kind].add(key)

    def __init__(self, bus: Bus, config: ServiceConfig | None = None) -> None:
        self.bus = bus
        self.config = config if config is not None else self.Config()
        self.log = logging.getLogger(f"asv.{self.name}")
        self.counters: collections.Counter[str] = collections.Counter()
        self.status: Status = "ok"
        self.message = ""
        self._subs: list[Subscription] = []
        self._timers: list[Timer] = []
        self._main: Timer | None = None
        self._latency_ms: float | None = None
        self._started = False
        self._stopped = threading.Event()
        self._link_lost: float | None = None  # monotonic time the router went away
        self._notify = Notifier()  # $NOTIFY_SOCKET, read at construction; off when unset
        self.wired: dict[str, set[str]] = {
            k: set() for k in ("inputs", "outputs", "serves", "calls")
        }
        """The keys this instance really wired, by kind (each one declared)."""
        self.setup()

    # -- hooks for subclasses ------------------------------------------------
    def setup(self) -> None:
        """Declare subscriptions, timers and queryables (called from ``__init__``)."""

    def teardown(self) -> None:
        """Release resources (called once from ``stop``)."""

    # -- wiring -----------------------------------------------------------------
    def subscribe(
        self, topic: str, callback: Callable[..., None], *, raw: bool = False, **kw: Any
    ) -> Subscription:
        """A declared input (``Bus.subscribe``); ``raw=True``: undecoded,
        ``callback(suffix, payload_bytes)`` (``Bus.subscribe_raw``: the recorder's ``**``)."""
        self._declared("inputs", topic)
        if raw:
            sub = self.bus.subscribe_raw(topic, callback, **kw)
        else:
            sub = self.bus.subscribe(topic, callback, **kw)
        self._subs.append(sub)
        return sub

    def publish(self, topic: str, msg: Message) -> None:
        self._declared("outputs", topic)
        self.bus.publish(topic, msg)
        self.counters[f"{topic}.published"] += 1

    def serve(self, topic: str, handler: Callable[[Any], Reply], **kw: Any) -> None:
        self._declared("serves", topic)
        self.bus.serve(topic, handler, **kw)

    def query(
        self, topic: str, request: Message, timeout: float = 2.0, vehicle: str | None = None
    ) -> Reply:
        """Query a declared queryable (``Bus.query``; another ``vehicle``'s with its id)."""
        self._declared("calls", topic)
        return self.bus.query(topic, request, timeout=timeout, vehicle=vehicle)

    def subscribe_fleet(
        self, topic: str, callback: Callable[[str, str, Any], None], **kw: Any
    ) -> Subscription:
        """A declared input of every vehicle (``Bus.subscribe_fleet``: ``asv/*/<topic>``)."""
        self._declared("inputs", topic)
        sub = self.bus.subscribe_fleet(topic, callback, **kw)
        self._subs.append(sub)
        return sub

    def timer(
        self,
        hz: float,
        fn: Callable[[], None],
        name: str = "",
        main: bool = False,
        hz_is_limit: bool = False,
    ) -> Timer:
        """A timer at ``hz`` clock-Hz; the first (or ``main=True``) one is reported in health.
        ``hz_is_limit``: ``hz`` only bounds a loop that its work paces (e.g. a device's
        replies), so its overruns are no sign of a machine falling behind and health leaves
        ``loop_overruns`` out."""
        t = Timer(name or getattr(fn, "__name__", "timer"), hz, fn, self)
        t.hz_is_limit = hz_is_limit
        self._timers.append(t)
        if main or self._main is None:
            self._main = t
        if self._started:
            t.start()
        return t

    def count(self, key: str, n: int = 1) -> None:
        self.counters[key] += n

    def set_status(self, status: Status, message: str = "") -> None:
        if (status, message) != (self.status, self.message) and status != "ok":
            self.log.warning("status %s: %s", status, message)
        self.status, self.message = status, message

    # -- health -------------------------------------------------------------------
    def health(self) -> Health:
        """The heartbeat message: status, loop rate, counters, loop latency."""
        counters: dict[str, int] = {k: int(v) for k, v in self.counters.items() if v >= 0}
        counters["pid"] = os.getpid()
        for s in self._subs:
            counters[f"{s.topic}.received"] = s.stats.received
            counters[f"{s.topic}.dropped_bad"] = s.stats.dropped_bad
            if s.stats.superseded:
                counters[f"{s.topic}.superseded"] = s.stats.superseded
            if s.stats.callback_errors:
                counters[f"{s.topic}.callback_errors"] = s.stats.callback_errors
        status, message = self.status, self.message
        waiting = self.bus.link_text()
        if waiting:
            status = "failed" if status == "failed" else "degraded"
            message = f"{waiting}; {message}" if message else waiting
        main = self._main
        if main is not None:  # whether the machine keeps up with the loop (clock.Rate)
            counters["loops"] = main.calls
            if not main.hz_is_limit:
                counters["loop_overruns"] = main.rate.overruns
        loop_ms = float(main.mean_ms) if main else 0.0
        latency = loop_ms
        if self._latency_ms is not None:  # a service measuring end-to-end latency itself
            counters["loop_ms"] = int(round(loop_ms))
            latency = max(0.0, self._latency_ms)
        return Health(
            status=status,
            message=message,
            loop_hz=float(main.rate.achieved_hz) if main else 0.0,
            counters=counters,
            latency_ms=latency,
        )

    def report_latency(self, ms: float, smoothing: float = 0.2) -> None:
        """Report a measured latency (ms, e.g. sensor stamp → publish): ``health`` then
        carries its moving average as ``latency_ms`` and the main loop's time as the
        ``loop_ms`` counter."""
        prev = self._latency_ms
        self._latency_ms = ms if prev is None else prev + smoothing * (ms - prev)

    def _beat(self) -> None:
        self._watch_link()
        h = self.health()
        self.bus.publish(f"health/{self.name}", h)
        # Only after a heartbeat really went out: a hung heartbeat starves systemd's watchdog.
        self._notify.watchdog(f"{h.status}: {h.message}" if h.message else h.status)

    def _watch_link(self) -> None:
        """Log (once per outage) when the router goes away and when it is back."""
        up = self.bus.connected()
        if not up and self._link_lost is None:
            self._link_lost = time.monotonic()
            self.count("router_outages")
            self.log.warning("%s", self.bus.link_text())
        elif up and self._link_lost is not None:
            self.log.info(
                "router %s reached after %.1f s",
                self.bus.router_text(),
                time.monotonic() - self._link_lost,
            )
            self._link_lost = None

    # -- lifecycle ----------------------------------------------------------------
    def start(self) -> None:
        """Start the timers and the heartbeat."""
        if self._started:
            return
        self._started = True
        for t in self._timers:
            t.start()
        self._notify.ready(f"started (vehicle {self.bus.vehicle})")  # before any WATCHDOG=1
        hb = Timer("health", self.config.health_hz, self._beat, self)
        self._timers.append(hb)
        hb.start()

    def stop(self) -> None:
        """Stop timers and subscriptions, then ``teardown`` (idempotent)."""
        if self._stopped.is_set():
            return
        self._stopped.set()
        self._notify.stopping()
        for t in self._timers:
            t.stop()
        for s in self._subs:
            s.close()
        try:
            self.teardown()
        except Exception:  # noqa: BLE001
            self.log.exception("teardown failed")
        self._notify.close()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until ``stop()``; True when stopped."""
        return self._stopped.wait(timeout)

    def run_forever(self) -> None:
        """Start, then block until SIGINT/SIGTERM; stop cleanly."""

        def on_signal(signum: int, _frame: object) -> None:
            self.log.info("received %s, stopping", signal.Signals(signum).name)
            self._stopped.set()

        signal.signal(signal.SIGINT, on_signal)
        signal.signal(signal.SIGTERM, on_signal)
        self.start()
        self.log.info("running (vehicle %s, %s)", self.bus.vehicle, self.bus.config.mode)
        while not self._stopped.wait(0.5):
            pass
        self._stopped.clear()
        self.stop()


def log_level(text: str) -> str:
    """The logging level named ``text`` (any case), upper-cased; ``ConfigError`` naming the
    allowed ones otherwise (``--log-level`` and a config's ``log_level`` alike)."""
    level = text.upper()
    if level not in LOG_LEVELS:
        raise ConfigError(
            f"log_level (--log-level) must be one of {', '.join(LOG_LEVELS)}, got {text!r}"
        )
    return level


def setup_logging(name: str, level: str = "INFO") -> None:
    """Log lines with time, level, service name; clock time appended when scaled."""
    level = log_level(level)
    fmt = LOG_FORMAT
    if clock.scale() != 1.0:
        fmt = fmt.replace("%(name)s", f"%(name)s[x{clock.scale():g}]")
    logging.basicConfig(level=level, format=fmt, datefmt="%H:%M:%S", stream=sys.stderr, force=True)
    logging.getLogger("asv").info("%s: logging at %s", name, level)


def service_argparser(name: str, description: str | None = None) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=f"asv run {name}", description=description)
    ap.add_argument("--config", type=Path, default=None, help="TOML file overriding defaults")
    add_bus_args(ap, wait=False)  # a service waits for its router as long as it takes
    ap.add_argument("--log-level", default=None, help=f"one of {', '.join(LOG_LEVELS)}")
    return ap


def run_service(
    cls: type[Service],
    argv: list[str] | None = None,
    argparser: argparse.ArgumentParser | None = None,
    overrides: Callable[[argparse.Namespace], dict[str, Any]] | None = None,
) -> int:
    """The process entry point of a service: config, clock, bus, run until a signal.

    ``argparser`` may add service flags; ``overrides(args)`` turns them into a
    config override dict (applied over the TOML file). Returns a process exit
    code: 0 after a clean stop, 2 on a refused config (any ``*_hz`` rate not > 0:
    ``common.config``; an unknown log level) or clock environment (with the reason on
    stderr, before the bus is opened), 1 when the bus cannot open.
    """
    ap = argparser or service_argparser(
        cls.name, (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else None
    )
    args = ap.parse_args(argv)
    ov: dict[str, Any] = overrides(args) if overrides else {}
    bus_ov = dict(ov.get("bus", {}))
    if args.vehicle:
        bus_ov["vehicle"] = args.vehicle
    if args.connect:
        bus_ov["connect"] = args.connect
    if bus_ov:
        ov["bus"] = bus_ov
    if args.log_level:
        ov["log_level"] = args.log_level
    try:
        clock.configure()
        cfg = load(cls.Config, args.config, ov)
        log_level(cfg.log_level)
    except (clock.ClockError, ConfigError) as e:
        print(f"asv run {cls.name}: {e}", file=sys.stderr)
        return 2
    setup_logging(cls.name, cfg.log_level)
    logging.getLogger("asv").debug("config %s", dataclasses.asdict(cfg))
    try:
        bus = Bus(cfg.bus)
    except BusError as e:
        print(f"asv run {cls.name}: {e}", file=sys.stderr)
        return 1
    try:
        svc = cls(bus, cfg)
        svc.run_forever()
    except (MessageError, BusError, ConfigError) as e:
        logging.getLogger(f"asv.{cls.name}").error("fatal: %s", e)
        return 1
    finally:
        bus.close()
    return 0
