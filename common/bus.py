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
"""

from __future__ import annotations

import collections
import inspect
import json
import logging
import os
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, TypeVar

import zenoh

from common import messages
from common.messages import DecodeError, Message, MessageError, Reply

log = logging.getLogger("asv.bus")

ENV_VEHICLE = "ASV_VEHICLE"
ENV_CONNECT = "ASV_ZENOH_CONNECT"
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
    ``$ASV_ZENOH_CONNECT`` (comma-separated) or the local router.
    """

    mode: str = "client"
    connect: list[str] = field(default_factory=list)
    listen: list[str] = field(default_factory=list)
    vehicle: str = ""
    multicast_scouting: bool = False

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
        return BusConfig(self.mode, connect, list(self.listen), vehicle, self.multicast_scouting)


def zenoh_config(cfg: BusConfig) -> zenoh.Config:
    """The eclipse-zenoh config for a resolved ``BusConfig``."""
    zc = zenoh.Config()
    zc.insert_json5("mode", json.dumps(cfg.mode))
    zc.insert_json5("connect/endpoints", json.dumps(cfg.connect))
    zc.insert_json5("listen/endpoints", json.dumps(cfg.listen))
    zc.insert_json5("scouting/multicast/enabled", json.dumps(cfg.multicast_scouting))
    if not cfg.multicast_scouting:
        zc.insert_json5(
            "scouting/gossip/enabled", json.dumps(cfg.mode != "peer" or bool(cfg.connect))
        )
    return zc


@dataclass
class TopicStats:
    """Counters for one topic (or one subscription)."""

    received: int = 0
    dropped_bad: int = 0
    published: int = 0
    superseded: int = 0
    callback_errors: int = 0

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
        self._sub = bus._session.declare_subscriber(bus.key(topic), self._on_sample)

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
        try:
            mtype = self._type or messages.type_for_topic(suffix)
            if mtype is None:
                raise DecodeError("<topic>", f"no message type for key {suffix!r}")
            msg = mtype.decode(payload)
        except MessageError as e:
            self.stats.dropped_bad += 1
            _badlog.warn(f"{self.bus.vehicle}/{suffix}", f"dropped bad payload: {e}")
            return None
        self.stats.received += 1
        self.bus._cache[suffix] = msg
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
        if self._closed:
            return
        try:
            self._sub.undeclare()
        except Exception:  # noqa: BLE001 - the session may already be closed
            pass
        with self._cv:
            self._closed = True
            self._cv.notify_all()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout=2.0)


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
        try:
            self._session = zenoh.open(zenoh_config(self.config))
        except Exception as e:  # zenoh raises ZError with the endpoint problem
            raise BusError(f"cannot open Zenoh session ({self.config}): {e}") from e
        self._lock = threading.Lock()
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._subs: list[Subscription] = []
        self._queryables: list[Any] = []
        self._stats: dict[str, TopicStats] = collections.defaultdict(TopicStats)
        self._cache: dict[str, Message] = {}
        self._closed = False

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
        """The cached Zenoh publisher of a topic with the QoS of its message type."""
        pub = self._publishers.get(topic)
        if pub is None:
            with self._lock:
                pub = self._publishers.get(topic)
                if pub is None:
                    pub = self._session.declare_publisher(self.key(topic), **_qos(qos))
                    self._publishers[topic] = pub
        return pub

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
        payload = msg.encode()
        self.publisher_for(topic, type(msg).QOS).put(payload)
        self._count(topic, "published")

    def publish_raw(self, topic: str, payload: bytes, qos: str = "reliable") -> None:
        """Put raw bytes on a topic (for tools and fault-injection tests)."""
        self._check_open()
        self.publisher_for(topic, qos).put(payload)
        self._count(topic, "published")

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

        q = self._session.declare_queryable(self.key(topic), on_query)
        self._queryables.append(q)
        return q

    def query(self, topic: str, request: Message, timeout: float = 2.0) -> Reply:
        """Send ``request`` to the queryable on ``topic``; the first reply, or an error Reply."""
        self._check_open()
        expected = messages.type_for_topic(topic)
        if expected is not None and not isinstance(request, expected):
            raise BusError(f"{topic} takes {expected.__name__}, not {type(request).__name__}")
        self._count(topic, "published")
        replies = self._session.get(
            self.key(topic),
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
        info = self._session.info
        yield from (str(z) for z in info.routers_zid())
        yield from (str(z) for z in info.peers_zid())

    # -- lifecycle -----------------------------------------------------------
    def close(self) -> None:
        """Stop every subscription and close the session (idempotent)."""
        if self._closed:
            return
        self._closed = True
        for s in self._subs:
            s.close()
        for q in self._queryables:
            try:
                q.undeclare()
            except Exception:  # noqa: BLE001
                pass
        try:
            self._session.close()
        except Exception:  # noqa: BLE001
            pass

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
