"""The Zenoh bus every process uses (DESIGN "Bus").

``Bus(config)`` opens an eclipse-zenoh session (client of the router by
default, multicast scouting off, explicit loopback endpoints); ``Bus.memory()``
opens an isolated in-process session (peer mode, no endpoints, no scouting)
that several nodes under test share. Keys live under ``asv/<vehicle>/``.

- ``publish(topic, msg)``: typed; QoS per ``msg.QOS`` — ``sensor`` → congestion
  control *drop*, ``reliable`` → *block*, ``realtime`` → *block* + real-time
  priority + express.
- ``subscribe(topic, callback)``: decodes by the registry type of the key;
  sensor topics keep only the latest undelivered sample (latest-value
  semantics: a slow callback sees fresh data, stale samples are dropped and
  counted as ``superseded``), other topics queue in order. Callbacks run on
  one worker thread per subscription, never on Zenoh's own threads. A payload
  that does not decode is counted (``dropped_bad``) and logged at most once a
  second per topic; it never raises into the subscriber.
- ``serve(topic, handler)`` / ``query(topic, request)``: Zenoh queryables
  answering a ``Reply`` {ok, error}.
- ``latest(topic)``: the latest-value cache of every subscribed topic.
- ``stats()``: per-topic counters (received, dropped_bad, published, ...).

Start order (any): a client ``Bus`` opens whether its router is up or not.
When the router does not answer, ``Bus()`` returns at once and a background
thread retries the connection (0.1 s, doubling to 1 s), logging "waiting for
router ENDPOINT"; subscriptions, queryables and publishers declared meanwhile
are declared on the session when it opens, and ``publish`` drops (counted as
``unconnected``) until then. After the first connection, Zenoh's own client
reconnects to a restarted router and re-declares everything (``connect/retry``
below). ``connected()`` / ``wait_connected(timeout)`` / ``link_text()`` tell
where the link stands; ``wait_matching(topic)`` waits until a subscriber of a
topic is reachable.
"""

from __future__ import annotations

import argparse
import collections
import inspect
import json
import logging
import os
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import zenoh

from common import messages
from common.messages import DecodeError, Message, MessageError, Reply

log = logging.getLogger("asv.bus")

ENV_VEHICLE = "ASV_VEHICLE"
ENV_CONNECT = "ASV_ZENOH_CONNECT"
ENV_USER = "ASV_ZENOH_USER"
ENV_PASSWORD_FILE = "ASV_ZENOH_PASSWORD_FILE"
DEFAULT_VEHICLE = "heron"
DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
ROOT = "asv"

M = TypeVar("M", bound=Message)


class BusError(RuntimeError):
    """A bus operation could not be done (bad config, wrong type for a topic, closed bus)."""


@dataclass
class BusConfig:
    """How to join the Zenoh network.

    ``mode``: ``client`` (every service: connects to the router), ``peer``, or
    ``router`` (``asv run router``). ``connect``/``listen``: Zenoh endpoints
    such as ``tcp/127.0.0.1:7447``. ``vehicle``: the id under ``asv/``; empty
    means ``$ASV_VEHICLE`` or ``heron``. ``connect`` empty in client mode means
    ``$ASV_ZENOH_CONNECT`` (comma-separated) or the local router. ``user`` /
    ``password_file``: Zenoh user/password authentication to the router (``common.acl``;
    empty = ``$ASV_ZENOH_USER`` / ``$ASV_ZENOH_PASSWORD_FILE``, else none). A router's
    ``auth_dictionary`` (``user:password`` lines) makes it refuse any other client, and its
    ``acl_file`` (JSON: Zenoh's ``access_control``) filters what each user may send.
    """

    mode: str = "client"
    connect: list[str] = field(default_factory=list)
    listen: list[str] = field(default_factory=list)
    vehicle: str = ""
    multicast_scouting: bool = False
    user: str = ""
    password_file: str = ""
    auth_dictionary: str = ""
    acl_file: str = ""

    def resolved(self) -> BusConfig:
        """A copy with the environment defaults filled in, validated."""
        if self.mode not in ("client", "peer", "router"):
            raise BusError(f"bus.mode must be client, peer or router, got {self.mode!r}")
        vehicle = self.vehicle or os.environ.get(ENV_VEHICLE, "") or DEFAULT_VEHICLE
        if not vehicle or any(c in vehicle for c in "/*$?# "):
            raise BusError(f"vehicle id {vehicle!r} must be one non-empty key segment")
        connect = list(self.connect)
        if not connect and self.mode == "client":
            env = os.environ.get(ENV_CONNECT, "")
            connect = [e.strip() for e in env.split(",") if e.strip()] or [DEFAULT_ROUTER]
        client = self.mode == "client"  # the environment's credentials are a client's
        user = self.user or (os.environ.get(ENV_USER, "") if client else "")
        password_file = self.password_file or (
            os.environ.get(ENV_PASSWORD_FILE, "") if client else ""
        )
        if bool(user) != bool(password_file):
            raise BusError("bus.user and bus.password_file go together (Zenoh user/password)")
        return BusConfig(
            self.mode,
            connect,
            list(self.listen),
            vehicle,
            self.multicast_scouting,
            user,
            password_file,
            self.auth_dictionary,
            self.acl_file,
        )


def zenoh_config(cfg: BusConfig) -> zenoh.Config:
    """The eclipse-zenoh config for a resolved ``BusConfig``."""
    zc = zenoh.Config()
    zc.insert_json5("mode", json.dumps(cfg.mode))
    zc.insert_json5("connect/endpoints", json.dumps(cfg.connect))
    zc.insert_json5("listen/endpoints", json.dumps(cfg.listen))
    zc.insert_json5("scouting/multicast/enabled", json.dumps(cfg.multicast_scouting))
    # One quick attempt per open (the Bus retries in the background, see the module
    # docstring); after a lost link Zenoh retries every 0.1 s, doubling to 1 s.
    zc.insert_json5("connect/timeout_ms", json.dumps({"client": 0, "peer": -1, "router": -1}))
    zc.insert_json5(
        "connect/retry",
        json.dumps({"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}),
    )
    if not cfg.multicast_scouting:
        zc.insert_json5(
            "scouting/gossip/enabled", json.dumps(cfg.mode != "peer" or bool(cfg.connect))
        )
    auth: dict[str, str] = {}
    if cfg.user:
        from common.acl import read_password
        from common.config import ConfigError

        try:
            auth = {"user": cfg.user, "password": read_password(cfg.password_file)}
        except ConfigError as e:
            raise BusError(str(e)) from e
    if cfg.auth_dictionary:
        if not Path(cfg.auth_dictionary).is_file():
            raise BusError(f"bus.auth_dictionary {cfg.auth_dictionary}: no such file")
        auth["dictionary_file"] = str(cfg.auth_dictionary)
    if auth:
        zc.insert_json5("transport/auth/usrpwd", json.dumps(auth))
    if cfg.acl_file:
        try:
            acl = json.loads(Path(cfg.acl_file).read_text())
        except (OSError, ValueError) as e:
            raise BusError(f"bus.acl_file {cfg.acl_file}: {e}") from e
        zc.insert_json5("access_control", json.dumps(acl))
    return zc


@dataclass
class TopicStats:
    """Counters for one topic (or one subscription)."""

    received: int = 0
    dropped_bad: int = 0
    published: int = 0
    superseded: int = 0
    callback_errors: int = 0
    unconnected: int = 0

    def add(self, other: TopicStats) -> None:
        for k, v in vars(other).items():
            setattr(self, k, getattr(self, k) + v)


class _RateLimitedLog:
    """Logs a warning at most once per ``period`` seconds per key, counting what it skipped."""

    def __init__(self, period: float = 1.0) -> None:
        self.period = period
        self._last: dict[str, float] = {}
        self._skipped: collections.Counter[str] = collections.Counter()
        self._lock = threading.Lock()

    def warn(self, key: str, text: str) -> None:
        t = time.monotonic()
        with self._lock:
            if t - self._last.get(key, -1e9) < self.period:
                self._skipped[key] += 1
                return
            skipped = self._skipped.pop(key, 0)
            self._last[key] = t
        more = f" (+{skipped} more since last report)" if skipped else ""
        log.warning("%s: %s%s", key, text, more)


_badlog = _RateLimitedLog()


def _qos(qos: str) -> dict[str, Any]:
    if qos == "sensor":
        return {"congestion_control": zenoh.CongestionControl.DROP}
    if qos == "realtime":
        return {
            "congestion_control": zenoh.CongestionControl.BLOCK,
            "priority": zenoh.Priority.REAL_TIME,
            "express": True,
        }
    return {"congestion_control": zenoh.CongestionControl.BLOCK}


class Subscription:
    """One typed subscription: a Zenoh subscriber feeding a worker thread.

    ``latest_only`` (sensor topics) keeps one pending sample; otherwise samples
    queue in arrival order. ``stats`` counts this subscription alone.
    """

    def __init__(
        self,
        bus: Bus,
        topic: str,
        callback: Callable[..., None],
        msg_type: type[Message] | None,
        latest_only: bool | None,
        raw: bool = False,
    ) -> None:
        self.bus = bus
        self.topic = topic
        self.stats = TopicStats()
        self._cb = callback
        self._with_topic = _arity(callback) >= 2
        self._type = msg_type
        self._raw = raw
        self._exact = "*" not in topic
        if latest_only is None:
            latest_only = msg_type is not None and msg_type.QOS == "sensor"
        self._pending: collections.deque[tuple[str, Any]] = collections.deque(
            maxlen=1 if latest_only else None
        )
        self._cv = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=f"sub:{topic}", daemon=True)
        self._thread.start()
        self._sub: Any = None
        bus._when_open(self._declare)

    def _declare(self, session: zenoh.Session) -> None:
        if not self._closed:
            self._sub = session.declare_subscriber(self.bus.key(self.topic), self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        """Zenoh's thread: hand the raw sample to the worker. Never raises."""
        try:
            suffix = self.topic if self._exact else self.bus.suffix(str(sample.key_expr))
            item = (suffix, sample.payload.to_bytes())
        except Exception as e:  # noqa: BLE001 - nothing may raise into Zenoh's thread
            self.stats.dropped_bad += 1
            _badlog.warn(f"{self.bus.vehicle}/{self.topic}", f"unreadable sample: {e!r}")
            return
        with self._cv:
            if self._pending.maxlen == 1 and self._pending:
                self.stats.superseded += 1  # latest-value: the older one is never decoded
            was_empty = not self._pending
            self._pending.append(item)
            if was_empty:
                self._cv.notify()

    def _decode(self, suffix: str, payload: bytes) -> Any:
        """Decode one payload, counting it; None when it was dropped as bad."""
        if self._raw:
            self.stats.received += 1
            return payload
        msg = self._decode_typed(self.bus.vehicle, suffix, payload)
        if msg is not None:
            self.bus._cache[suffix] = msg
        return msg

    def _decode_typed(self, vehicle: str, suffix: str, payload: bytes) -> Message | None:
        """The message of ``payload`` on ``vehicle``'s ``suffix`` (this subscription's type
        or the registry's), counted received; None when it was dropped (counted, logged
        at most once a second per key)."""
        try:
            mtype = self._type or messages.type_for_topic(suffix)
            if mtype is None:
                raise DecodeError("<topic>", f"no message type for key {suffix!r}")
            msg = mtype.decode(payload)
        except MessageError as e:
            self.stats.dropped_bad += 1
            _badlog.warn(f"{vehicle}/{suffix}", f"dropped bad payload: {e}")
            return None
        self.stats.received += 1
        return msg

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._pending and not self._closed:
                    self._cv.wait()
                if self._closed:
                    return
                batch = list(self._pending)
                self._pending.clear()
            for suffix, payload in batch:
                item = self._decode(suffix, payload)
                if item is None or self._closed:
                    continue
                try:
                    if self._with_topic:
                        self._cb(suffix, item)
                    else:
                        self._cb(item)
                except Exception:  # noqa: BLE001 - a callback bug must not kill the subscription
                    self.stats.callback_errors += 1
                    log.exception("callback for %s raised", suffix)

    def close(self) -> None:
        """Undeclare the subscriber and stop the worker (pending samples are dropped)."""
        with self.bus._open_lock:  # not while a deferred _declare runs
            if self._closed:
                return
            with self._cv:
                self._closed = True
                self._cv.notify_all()
            sub, self._sub = self._sub, None
        if sub is not None:
            try:
                sub.undeclare()
            except Exception:  # noqa: BLE001 - the session may already be closed
                pass
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout=2.0)


class FleetSubscription(Subscription):
    """A typed subscription to one topic of *every* vehicle: ``asv/*/<topic>``.

    ``callback(vehicle, suffix, msg)`` per sample, on the worker thread. ``latest_only``
    (the sensor topics' default) keeps the latest undelivered sample per key (per vehicle
    and topic), so one boat's camera stream never supersedes another's; other topics queue
    in arrival order. Nothing goes into the bus's ``latest`` cache (that is its own
    vehicle's)."""

    def __init__(
        self,
        bus: Bus,
        topic: str,
        callback: Callable[[str, str, Any], None],
        msg_type: type[Message] | None,
        latest_only: bool | None,
    ) -> None:
        self._keyed: collections.OrderedDict[str, tuple[str, str, bytes]] = (
            collections.OrderedDict()
        )
        self._queue: collections.deque[tuple[str, str, bytes]] = collections.deque()
        super().__init__(bus, topic, callback, msg_type, latest_only)
        self._latest_only = self._pending.maxlen == 1

    def _declare(self, session: zenoh.Session) -> None:
        if not self._closed:
            self._sub = session.declare_subscriber(f"{ROOT}/*/{self.topic}", self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        try:
            key = str(sample.key_expr)
            _root, vehicle, suffix = key.split("/", 2)
            item = (vehicle, suffix, sample.payload.to_bytes())
        except Exception as e:  # noqa: BLE001 - nothing may raise into Zenoh's thread
            self.stats.dropped_bad += 1
            _badlog.warn(f"*/{self.topic}", f"unreadable sample: {e!r}")
            return
        with self._cv:
            if self._latest_only:
                if key in self._keyed:
                    self.stats.superseded += 1
                    self._keyed.move_to_end(key)
                self._keyed[key] = item
            else:
                self._queue.append(item)
            self._cv.notify()

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._keyed and not self._queue and not self._closed:
                    self._cv.wait()
                if self._closed:
                    return
                batch = list(self._queue) + list(self._keyed.values())
                self._queue.clear()
                self._keyed.clear()
            for vehicle, suffix, payload in batch:
                msg = self._decode_typed(vehicle, suffix, payload)
                if msg is None or self._closed:
                    continue
                try:
                    self._cb(vehicle, suffix, msg)
                except Exception:  # noqa: BLE001 - a callback bug must not kill the subscription
                    self.stats.callback_errors += 1
                    log.exception("callback for %s/%s raised", vehicle, suffix)


def _short(e: BaseException) -> str:
    """The first line of a Zenoh error, without its source location."""
    text = str(e).splitlines()[0] if str(e) else type(e).__name__
    return text.split(" at /")[0].strip()


def _arity(fn: Callable[..., Any]) -> int:
    try:
        params = inspect.signature(fn).parameters.values()
    except (TypeError, ValueError):
        return 1
    return sum(
        p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD) and p.default is p.empty
        for p in params
    )


class Bus:
    """A typed, counted view of one Zenoh session under ``asv/<vehicle>/``."""

    def __init__(self, config: BusConfig | None = None) -> None:
        self.config = (config or BusConfig()).resolved()
        self.vehicle = self.config.vehicle
        self._prefix = f"{ROOT}/{self.vehicle}/"
        self._lock = threading.Lock()
        self._open_lock = threading.RLock()  # guards _session and _on_open
        self._session: zenoh.Session | None = None
        self._on_open: list[Callable[[zenoh.Session], None]] = []
        self._opened = threading.Event()
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._subs: list[Subscription] = []
        self._queryables: list[Any] = []
        self._stats: dict[str, TopicStats] = collections.defaultdict(TopicStats)
        self._cache: dict[str, Message] = {}
        self._closed = False
        self._stop = threading.Event()
        self._connector: threading.Thread | None = None
        self._t_created = time.monotonic()
        try:
            session = zenoh.open(zenoh_config(self.config))
        except Exception as e:  # zenoh raises ZError with the endpoint problem
            if self.config.mode != "client" or "nable to connect" not in str(e):
                raise BusError(f"cannot open Zenoh session ({self.config}): {e}") from e
            log.warning("waiting for router %s (%s)", self.router_text(), _short(e))
            self._connector = threading.Thread(
                target=self._connect_loop, name="bus:connect", daemon=True
            )
            self._connector.start()
        else:
            self._attach(session)

    def router_text(self) -> str:
        """The router endpoint(s) this bus connects to, for messages."""
        return ", ".join(self.config.connect) or "(none)"

    def _attach(self, session: zenoh.Session) -> None:
        """Adopt an open session and declare everything asked for before it opened."""
        with self._open_lock:
            if self._closed:
                session.close()
                return
            self._session = session
            pending, self._on_open = self._on_open, []
            for fn in pending:
                try:
                    fn(session)
                except Exception:  # noqa: BLE001 - one bad declaration must not stop the rest
                    log.exception("deferred declaration failed")
            self._opened.set()

    def _connect_loop(self) -> None:
        """Background retry of a client session until the router answers (or close)."""
        delay, last_log = 0.1, time.monotonic()
        while not self._stop.wait(delay):
            try:
                session = zenoh.open(zenoh_config(self.config))
            except Exception as e:  # noqa: BLE001 - keep trying until closed
                if time.monotonic() - last_log >= 10.0:
                    last_log = time.monotonic()
                    log.warning(
                        "still waiting for router %s after %.0f s (%s)",
                        self.router_text(),
                        last_log - self._t_created,
                        _short(e),
                    )
                delay = min(1.0, delay * 2)
                continue
            log.info(
                "connected to router %s after %.1f s",
                self.router_text(),
                time.monotonic() - self._t_created,
            )
            self._attach(session)
            return

    def _when_open(self, fn: Callable[[zenoh.Session], None]) -> None:
        """Run ``fn(session)`` now if the session is open, else as soon as it opens."""
        with self._open_lock:
            if self._session is not None:
                fn(self._session)
            else:
                self._on_open.append(fn)

    # -- link state ----------------------------------------------------------
    def connected(self) -> bool:
        """True when the session is open and (client mode) linked to a router."""
        session = self._session
        if session is None or self._closed:
            return False
        if self.config.mode != "client":
            return True
        try:
            return any(True for _ in session.info.routers_zid())
        except Exception:  # noqa: BLE001 - a closing session
            return False

    def link_text(self) -> str:
        """ "" when connected, else what the link waits for (``waiting for router EP``)."""
        return "" if self.connected() else f"waiting for router {self.router_text()}"

    def wait_connected(self, timeout: float) -> bool:
        """Block until ``connected()`` or ``timeout`` wall seconds; returns ``connected()``."""
        t_end = time.monotonic() + timeout
        if not self._opened.wait(timeout):
            return False
        while not self.connected():
            left = t_end - time.monotonic()
            if left <= 0 or self._stop.wait(min(0.05, left)):
                return self.connected()
        return True

    def require_connected(self, timeout: float) -> None:
        """``wait_connected`` or raise ``BusError`` naming the unreachable router."""
        if not self.wait_connected(timeout):
            raise BusError(f"router {self.router_text()} unreachable after {timeout:g} s")

    def wait_matching(self, topic: str, timeout: float, qos: str = "reliable") -> bool:
        """Block until a subscriber of ``topic`` is reachable (Zenoh matching status)."""
        t_end = time.monotonic() + timeout
        if not self.wait_connected(timeout):
            return False
        while not self.has_subscriber(topic, qos):
            left = t_end - time.monotonic()
            if left <= 0 or self._stop.wait(min(0.02, left)):
                return self.has_subscriber(topic, qos)
        return True

    def has_subscriber(self, topic: str, qos: str = "reliable") -> bool:
        """Whether a subscriber of ``topic`` is reachable now (Zenoh matching status; no
        wait): a publisher whose message is costly to make (the simulator's right camera
        image) makes it only for someone. False while not connected."""
        if self._session is None:
            return False
        return bool(self.publisher_for(topic, qos).matching_status.matching)

    @classmethod
    def memory(cls, vehicle: str | None = None) -> Bus:
        """An isolated in-process bus: peer mode, no endpoints, no scouting."""
        return cls(BusConfig(mode="peer", vehicle=vehicle or DEFAULT_VEHICLE))

    # -- keys -------------------------------------------------------------
    def key(self, topic: str) -> str:
        """Full Zenoh key of a topic suffix (``nav/odom`` → ``asv/heron/nav/odom``)."""
        topic = topic.strip("/")
        if not topic:
            raise BusError("empty topic")
        return self._prefix + topic

    def suffix(self, key: str) -> str:
        """Topic suffix of a full key under this vehicle (the key itself if foreign)."""
        return key[len(self._prefix) :] if key.startswith(self._prefix) else key

    # -- counters -------------------------------------------------------------
    def _count(self, topic: str, what: str) -> None:
        with self._lock:
            st = self._stats[topic]
            setattr(st, what, getattr(st, what) + 1)

    def stats(self) -> dict[str, TopicStats]:
        """A snapshot of per-topic counters (subscriptions keyed by their topic pattern)."""
        with self._lock:
            snap = {t: TopicStats(**vars(s)) for t, s in self._stats.items()}
        for sub in list(self._subs):
            snap.setdefault(sub.topic, TopicStats()).add(sub.stats)
        return snap

    # -- publish / subscribe -------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise BusError("bus is closed")

    def publisher_for(self, topic: str, qos: str) -> zenoh.Publisher:
        """The cached Zenoh publisher of a topic with the QoS of its message type.

        Raises ``BusError`` while the session is not open yet (no router so far)."""
        pub = self._publishers.get(topic)
        if pub is None:
            with self._lock:
                pub = self._publishers.get(topic)
                if pub is None:
                    session = self._session
                    if session is None:
                        raise BusError(f"not connected: {self.link_text()}")
                    pub = session.declare_publisher(self.key(topic), **_qos(qos))
                    self._publishers[topic] = pub
        return pub

    def _put(self, topic: str, payload: bytes, qos: str) -> None:
        if self._session is None:  # no router yet: nobody could receive it
            self._count(topic, "unconnected")
            return
        self.publisher_for(topic, qos).put(payload)
        self._count(topic, "published")

    def publish(self, topic: str, msg: Message) -> None:
        """Encode ``msg`` (validating it) and put it on ``topic``.

        Raises ``BusError`` when the topic's registered type differs from
        ``type(msg)`` and ``MessageError`` when the message is invalid: both are
        bugs in the publisher, not bad input from the network.
        """
        self._check_open()
        expected = messages.type_for_topic(topic)
        if expected is not None and not isinstance(msg, expected):
            raise BusError(f"{topic} carries {expected.__name__}, not {type(msg).__name__}")
        self._put(topic, msg.encode(), type(msg).QOS)

    def publish_raw(self, topic: str, payload: bytes, qos: str = "reliable") -> None:
        """Put raw bytes on a topic (for tools and fault-injection tests)."""
        self._check_open()
        self._put(topic, payload, qos)

    def subscribe(
        self,
        topic: str,
        callback: Callable[[M], None] | Callable[[str, M], None],
        msg_type: type[M] | None = None,
        *,
        latest_only: bool | None = None,
    ) -> Subscription:
        """Typed subscription; ``callback(msg)`` or ``callback(topic, msg)``.

        ``topic`` may contain ``*`` (one key segment) or ``**``; the type is taken
        from the registry per received key unless ``msg_type`` is given.
        """
        self._check_open()
        if msg_type is None and "*" not in topic and messages.type_for_topic(topic) is None:
            raise BusError(f"no message type registered for {topic!r}; pass msg_type")
        if msg_type is None and "*" not in topic:
            msg_type = messages.type_for_topic(topic)
        sub = Subscription(self, topic, callback, msg_type, latest_only)
        self._subs.append(sub)
        return sub

    def subscribe_fleet(
        self,
        topic: str,
        callback: Callable[[str, str, Any], None],
        msg_type: type[M] | None = None,
        *,
        latest_only: bool | None = None,
    ) -> FleetSubscription:
        """Typed subscription to ``topic`` of every vehicle (``asv/*/<topic>``; ``topic``
        may contain ``*``): ``callback(vehicle, suffix, msg)``. See :class:`FleetSubscription`."""
        self._check_open()
        if msg_type is None and "*" not in topic:
            msg_type = messages.type_for_topic(topic)
            if msg_type is None:
                raise BusError(f"no message type registered for {topic!r}; pass msg_type")
        sub = FleetSubscription(self, topic, callback, msg_type, latest_only)
        self._subs.append(sub)
        return sub

    def subscribe_raw(self, topic: str, callback: Callable[[str, bytes], None]) -> Subscription:
        """Undecoded subscription: ``callback(topic, payload_bytes)`` (for tools)."""
        self._check_open()
        sub = Subscription(self, topic, callback, None, latest_only=False, raw=True)
        sub._with_topic = True
        self._subs.append(sub)
        return sub

    def latest(self, topic: str) -> Message | None:
        """The last good message received on ``topic`` by any subscription, or None."""
        return self._cache.get(topic)

    # -- requests -------------------------------------------------------------
    def serve(
        self,
        topic: str,
        handler: Callable[[M], Reply],
        request_type: type[M] | None = None,
    ) -> Any:
        """Answer requests on ``topic`` with ``handler(request) -> Reply``.

        A request that does not decode gets ``Reply(ok=False, error=...)`` and is
        counted as ``dropped_bad``; a handler exception becomes an error reply.
        """
        self._check_open()
        rtype = request_type or messages.type_for_topic(topic)
        if rtype is None:
            raise BusError(f"no request type registered for {topic!r}; pass request_type")

        def on_query(query: zenoh.Query) -> None:
            try:
                raw = query.payload.to_bytes() if query.payload is not None else b""
                req = rtype.decode(raw)
            except MessageError as e:
                self._count(topic, "dropped_bad")
                _badlog.warn(f"{self.vehicle}/{topic}", f"bad request: {e}")
                reply = Reply(ok=False, error=f"bad request: {e}")
            else:
                self._count(topic, "received")
                try:
                    reply = handler(req)
                    if not isinstance(reply, Reply):
                        raise TypeError(f"handler returned {type(reply).__name__}, not Reply")
                except Exception as e:  # noqa: BLE001 - answer, don't crash Zenoh's thread
                    log.exception("handler for %s raised", topic)
                    reply = Reply(ok=False, error=f"{type(e).__name__}: {e}")
            try:
                query.reply(query.key_expr, reply.encode())
            except Exception as e:  # noqa: BLE001
                log.warning("could not reply on %s: %s", topic, e)

        def declare(session: zenoh.Session) -> None:
            self._queryables.append(session.declare_queryable(self.key(topic), on_query))

        self._when_open(declare)

    def query(
        self, topic: str, request: Message, timeout: float = 2.0, vehicle: str | None = None
    ) -> Reply:
        """Send ``request`` to the queryable on ``topic`` (of ``vehicle``, default this bus's
        own); the first reply, or an error Reply."""
        self._check_open()
        expected = messages.type_for_topic(topic)
        if expected is not None and not isinstance(request, expected):
            raise BusError(f"{topic} takes {expected.__name__}, not {type(request).__name__}")
        session = self._session
        if session is None:
            self._count(topic, "unconnected")
            return Reply(ok=False, error=f"no reply on {topic}: {self.link_text()}")
        self._count(topic, "published")
        if vehicle is not None and (not vehicle or any(c in vehicle for c in "/*$?# ")):
            raise BusError(f"vehicle id {vehicle!r} must be one non-empty key segment")
        key = self.key(topic) if vehicle in (None, self.vehicle) else f"{ROOT}/{vehicle}/{topic}"
        replies = session.get(
            key,
            payload=request.encode(),
            timeout=timeout,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        for r in replies:
            if r.ok is None:
                continue
            try:
                return Reply.decode(r.ok.payload.to_bytes())
            except MessageError as e:
                self._count(topic, "dropped_bad")
                return Reply(ok=False, error=f"malformed reply from {topic}: {e}")
        return Reply(ok=False, error=f"no reply on {topic} within {timeout:g} s")

    # -- discovery ------------------------------------------------------------
    def peers(self) -> Iterator[str]:
        """Zenoh ids of the routers and peers this session is connected to."""
        if self._session is None:
            return
        info = self._session.info
        yield from (str(z) for z in info.routers_zid())
        yield from (str(z) for z in info.peers_zid())

    # -- lifecycle -----------------------------------------------------------
    def close(self) -> None:
        """Stop every subscription and close the session (idempotent)."""
        with self._open_lock:
            if self._closed:
                return
            self._closed = True
            session = self._session
        self._stop.set()
        for s in self._subs:
            s.close()
        for q in self._queryables:
            try:
                q.undeclare()
            except Exception:  # noqa: BLE001
                pass
        if session is not None:
            try:
                session.close()
            except Exception:  # noqa: BLE001
                pass
        if self._connector is not None and self._connector is not threading.current_thread():
            self._connector.join(timeout=5.0)

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# -- command-line options (every process and tool that joins the bus) -------------------
def add_bus_args(ap: argparse.ArgumentParser, wait: bool = True) -> None:
    """``--vehicle``, ``--connect`` (repeatable) and, for tools, ``--wait S``: the one
    definition of the bus options (services via ``common.service``, tools via
    :func:`client_from_args`)."""
    ap.add_argument("--vehicle", default="", help="vehicle id (default $ASV_VEHICLE or heron)")
    ap.add_argument(
        "--connect",
        action="append",
        default=None,
        help=f"Zenoh endpoint (repeatable; default ${ENV_CONNECT} or the local router "
        f"{DEFAULT_ROUTER})",
    )
    if wait:
        ap.add_argument(
            "--wait",
            type=float,
            default=5.0,
            metavar="S",
            help="wait up to S seconds for the router, then say it is unreachable (exit 2)",
        )


def client_from_args(args: argparse.Namespace) -> Bus:
    """A client Bus from :func:`add_bus_args` options, connected to its router within
    ``--wait`` seconds; ``BusError`` naming the router otherwise."""
    bus = Bus(BusConfig(mode="client", connect=args.connect or [], vehicle=args.vehicle))
    try:
        bus.require_connected(getattr(args, "wait", 5.0))
    except BusError:
        bus.close()
        raise
    return bus
