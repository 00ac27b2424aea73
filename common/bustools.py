"""Bus inspection behind ``asv status`` and ``asv topic list|echo|hz|pub|call``.

The pure parts (table rows, rate estimates, printable views of messages, the checks of a
command's key) are plain functions; the commands only wire them to a ``Bus``.

A key given to a tool is checked before any session opens (:func:`check_topic`, raising
:class:`TopicError` with the one line to print): a Zenoh key expression under
``asv/<vehicle>/`` (no empty segment, no leading or trailing ``/``, none of ``# ? $`` or
spaces; ``*`` / ``**`` only as whole segments, and only where a pattern makes sense), a
registered message type for what ``echo`` decodes and ``pub`` builds, and the right verb
for the key: the queryables (:data:`REQUEST_TYPES`) are asked with ``call``, never
published to or echoed (nothing is published on them).
"""

from __future__ import annotations

import collections
import json
import math
import shlex
import sys
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import zenoh

from common import clock, messages
from common.bus import Bus
from common.messages import (
    ExecutorCommand,
    Health,
    Message,
    MessageError,
    ReplanRequest,
    SimFault,
    VehicleCommand,
)

REQUEST_TYPES: tuple[type[Message], ...] = (
    VehicleCommand,
    ExecutorCommand,
    ReplanRequest,
    SimFault,
)
"""The request types of the queryables (the "(queryable)" keys of the topic table):
answered with a ``Reply`` by the service serving them, never published."""
QUERYABLES: dict[str, type[Message]] = {c.TOPIC: c for c in REQUEST_TYPES if c.TOPIC}
TOPIC_RULE = (
    "a topic is '/'-separated segments under asv/<vehicle>/, e.g. nav/odom or health/*, "
    "without # ? $ or spaces"
)


class TopicError(ValueError):
    """A key a tool was given was refused; the text (one line) says which and why."""


def _syntax_error(topic: str, wildcards: bool) -> str:
    """Why ``topic`` is not a valid key suffix ("" when it is)."""
    if not topic.strip():
        return "it is empty"
    if topic.startswith("/"):
        return "it starts with '/' (topics are relative to asv/<vehicle>/)"
    if topic.endswith("/"):
        return "it ends with '/'"
    segments = topic.split("/")
    if "" in segments:
        return "it has an empty segment ('//')"
    for seg in segments:
        bad = sorted({c for c in seg if c in "#?$" or c.isspace()})
        if bad:
            return f"segment {seg!r} has {' '.join(repr(c) for c in bad)}"
        if "*" in seg and (seg not in ("*", "**") or not wildcards):
            if not wildcards:
                return f"segment {seg!r} is a wildcard; this command needs one exact key"
            return f"segment {seg!r} mixes '*' with text ('*' and '**' are whole segments)"
    if "**/**" in topic:
        return "'**/**' is written '**'"
    try:
        zenoh.KeyExpr(f"asv/v/{topic}")
    except Exception as e:  # noqa: BLE001 - zenoh.ZError: a rule Zenoh has beyond the above
        return str(e).split(" at /", 1)[0]
    return ""


def _intersects(pattern: str, key: str) -> bool:
    """True when key expressions ``pattern`` and ``key`` (both valid) share a key."""
    return zenoh.KeyExpr(f"asv/v/{pattern}").intersects(zenoh.KeyExpr(f"asv/v/{key}"))


def check_topic(command: str, topic: str, fields_json: str = "<JSON>") -> None:
    """Refuse (:class:`TopicError`) a ``topic`` that ``asv topic COMMAND`` cannot use:
    not a key expression (:data:`TOPIC_RULE`; wildcards only for ``echo`` and ``hz``),
    a key with no registered message type (``echo``, ``pub``), a queryable published to or
    echoed (``pub`` is pointed to ``call``), or a ``call`` of a key that is no queryable."""
    why = _syntax_error(topic, wildcards=command in ("echo", "hz"))
    if why:
        raise TopicError(f"bad topic {topic!r}: {why}; {TOPIC_RULE}")
    request = QUERYABLES.get(topic)
    if command == "call":
        if request is None:
            raise TopicError(
                f"{topic} is not a queryable (queryables: {', '.join(sorted(QUERYABLES))}); "
                f"publish to a topic with: asv topic pub {topic} {shlex.quote(fields_json)}"
            )
        return
    if request is not None and command == "pub":
        raise TopicError(
            f"{topic} is a queryable ({request.__name__} requests, answered with a Reply), "
            f"not a topic: nothing subscribes to it; send the request with: "
            f"asv topic call {topic} {shlex.quote(fields_json)}"
        )
    if request is not None and command == "echo":
        raise TopicError(
            f"{topic} is a queryable ({request.__name__} requests, answered with a Reply): "
            "nothing is published on it to echo"
        )
    typed = sorted(k for k in messages.TOPIC_TYPES if k not in QUERYABLES)
    if command in ("echo", "pub") and not any(_intersects(k, topic) for k in typed):
        raise TopicError(
            f"no message type is registered for {topic!r}, so {command} cannot "
            f"{'decode' if command == 'echo' else 'build'} its messages; typed topics: "
            f"{', '.join(typed)} (asv topic hz counts the samples of any key)"
        )


# -- pure helpers --------------------------------------------------------------
def printable(value: Any, max_items: int = 8) -> Any:
    """A JSON-friendly view of a decoded message field (arrays summarised)."""
    if isinstance(value, Message):
        return {k: printable(v, max_items) for k, v in vars(value).items()}
    if isinstance(value, np.ndarray):
        view: dict[str, Any] = {"dtype": str(value.dtype), "shape": list(value.shape)}
        if value.size and value.dtype.kind in "fiu":
            finite = value[np.isfinite(value)] if value.dtype.kind == "f" else value
            if finite.size:
                view |= {"min": float(finite.min()), "max": float(finite.max())}
        if value.size <= max_items:
            view["values"] = value.tolist()
        return view
    if isinstance(value, bytes):
        return f"<{len(value)} bytes>"
    if isinstance(value, dict):
        return {str(k): printable(v, max_items) for k, v in value.items()}
    if isinstance(value, list | tuple):
        items = [printable(v, max_items) for v in value[:max_items]]
        return items + [f"... {len(value) - max_items} more"] if len(value) > max_items else items
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value


@dataclass
class RateWindow:
    """Arrival times of one topic; rate over a sliding window of clock seconds."""

    window_s: float = 5.0
    times: collections.deque[float] = field(default_factory=collections.deque)
    count: int = 0

    def add(self, t: float) -> None:
        self.times.append(t)
        self.count += 1
        while self.times and t - self.times[0] > self.window_s:
            self.times.popleft()

    def hz(self, now: float | None = None) -> float:
        ts = self.times
        if len(ts) < 2:
            return 0.0
        if now is not None and now - ts[-1] > self.window_s:
            return 0.0
        return (len(ts) - 1) / (ts[-1] - ts[0]) if ts[-1] > ts[0] else 0.0


@dataclass
class HealthRow:
    service: str
    status: str
    age_s: float
    loop_hz: float
    latency_ms: float
    dropped_bad: int
    message: str


def health_rows(
    latest: dict[str, tuple[float, Health]], now: float, stale_s: float = 3.0
) -> list[HealthRow]:
    """Table rows from the latest heartbeat per service; a silent service shows ``stale``."""
    rows = []
    for svc, (t, h) in sorted(latest.items()):
        age = max(0.0, now - t)
        bad = sum(v for k, v in h.counters.items() if k.endswith("dropped_bad"))
        rows.append(
            HealthRow(
                svc,
                h.status if age <= stale_s else "stale",
                age,
                h.loop_hz,
                h.latency_ms,
                bad,
                h.message,
            )
        )
    return rows


def parse_pub_fields(topic: str, text: str) -> Message:
    """Build the topic's message (or a queryable's request) from JSON fields named as in
    Python (``stamp`` defaults to now; arrays as nested lists); raises ``MessageError``
    naming the bad field."""
    mtype = messages.type_for_topic(topic)
    if mtype is None:
        raise MessageError("<topic>", f"no message type registered for {topic!r}", message_type="?")
    try:
        fields = json.loads(text)
    except json.JSONDecodeError as e:
        raise MessageError("<json>", f"not JSON: {e}", message_type=mtype.__name__) from e
    if not isinstance(fields, dict):
        raise MessageError(
            "<json>", "expected a JSON object of fields", message_type=mtype.__name__
        )
    fields.setdefault("stamp", clock.now())
    try:
        msg = mtype(**fields)
    except TypeError as e:
        raise MessageError("<json>", str(e), message_type=mtype.__name__) from e
    msg.validate()
    return msg


# -- commands --------------------------------------------------------------------
def _render_table(rows: Iterable[HealthRow]) -> Any:
    from rich.table import Table

    colour = {"ok": "green", "degraded": "yellow", "failed": "red", "stale": "magenta"}
    table = Table(title="asv status  (health/*)")
    for col in ("service", "status", "age s", "loop Hz", "latency ms", "bad msgs", "message"):
        table.add_column(
            col, justify="left" if col in ("service", "status", "message") else "right"
        )
    for r in rows:
        table.add_row(
            r.service,
            f"[{colour.get(r.status, 'white')}]{r.status}[/]",
            f"{r.age_s:.1f}",
            f"{r.loop_hz:.1f}",
            f"{r.latency_ms:.2f}",
            str(r.dropped_bad),
            r.message,
        )
    return table


def wait_for_health(bus: Bus, names: Iterable[str], timeout: float) -> set[str]:
    """Block until every service in ``names`` has published ``health/<name>`` once, or
    ``timeout`` wall seconds passed; returns the names still silent (empty = all up)."""
    want = set(names)
    seen: set[str] = set()
    done = threading.Event()

    def on_health(topic: str, _h: Health) -> None:
        seen.add(topic.split("/", 1)[1])
        if want <= seen:
            done.set()

    sub = bus.subscribe("health/*", on_health)
    try:
        done.wait(timeout)
    finally:
        sub.close()
    return want - seen


def status(bus: Bus, once: float | None = None) -> int:
    """Live table of ``health/*``; with ``once`` listen that long, print once, exit.

    Returns 0 when at least one heartbeat was seen (``once`` mode), else 1.
    """
    from rich.console import Console
    from rich.live import Live

    latest: dict[str, tuple[float, Health]] = {}
    lock = threading.Lock()

    def on_health(topic: str, h: Health) -> None:
        with lock:
            latest[topic.split("/", 1)[1]] = (clock.now(), h)

    bus.subscribe("health/*", on_health)
    console = Console(file=sys.stdout)
    if once is not None:
        time.sleep(once)
        with lock:
            rows = health_rows(latest, clock.now())
        console.print(_render_table(rows))
        return 0 if rows else 1
    with Live(_render_table([]), console=console, refresh_per_second=2) as live:
        try:
            while True:
                time.sleep(0.5)
                with lock:
                    live.update(_render_table(health_rows(latest, clock.now())))
        except KeyboardInterrupt:
            pass
    return 0


def topic_list(bus: Bus, duration: float = 2.0) -> int:
    """Listen on every key of this vehicle for ``duration`` s; print key, type, count, Hz."""
    seen: dict[str, RateWindow] = collections.defaultdict(lambda: RateWindow(window_s=duration))
    bad: collections.Counter[str] = collections.Counter()
    lock = threading.Lock()

    def on_raw(topic: str, payload: bytes) -> None:
        mtype = messages.type_for_topic(topic)
        ok = True
        if mtype is not None:
            try:
                mtype.decode(payload)
            except MessageError:
                ok = False
        with lock:
            seen[topic].add(time.monotonic())
            if not ok:
                bad[topic] += 1

    bus.subscribe_raw("**", on_raw)
    time.sleep(duration)
    with lock:
        for topic in sorted(seen):
            mtype = messages.type_for_topic(topic)
            w = seen[topic]
            print(
                f"{topic:32s} {mtype.__name__ if mtype else '?':16s} "
                f"{w.count:6d} msgs {w.hz():7.1f} Hz  {bad[topic]} bad"
            )
    if not seen:
        print(f"no traffic under asv/{bus.vehicle}/ in {duration:g} s", file=sys.stderr)
    return 0


def topic_echo(bus: Bus, topic: str, count: int = 0, timeout: float | None = None) -> int:
    """Print decoded messages of ``topic`` as JSON lines (``count`` 0 = forever)."""
    done = threading.Event()
    n = 0

    def on_msg(t: str, msg: Message) -> None:
        nonlocal n
        if done.is_set():
            return
        print(json.dumps({"topic": t, **printable(msg)}, default=str), flush=True)
        n += 1
        if count and n >= count:
            done.set()

    bus.subscribe(topic, on_msg, latest_only=False)
    try:
        done.wait(timeout)
    except KeyboardInterrupt:
        pass
    return 0 if n or not count else 1


def topic_hz(bus: Bus, topic: str, window: float = 5.0, duration: float | None = None) -> int:
    """Print the receive rate of ``topic`` once a second."""
    w = RateWindow(window_s=window)
    lock = threading.Lock()

    def on_raw(_t: str, _p: bytes) -> None:
        with lock:
            w.add(time.monotonic())

    bus.subscribe_raw(topic, on_raw)
    t_end = None if duration is None else time.monotonic() + duration
    try:
        while t_end is None or time.monotonic() < t_end:
            time.sleep(1.0)
            with lock:
                print(f"{topic}: {w.hz(time.monotonic()):.2f} Hz ({w.count} msgs)", flush=True)
    except KeyboardInterrupt:
        pass
    return 0


def topic_pub(
    bus: Bus,
    topic: str,
    fields_json: str,
    rate: float = 0.0,
    count: int = 1,
    match_timeout: float = 2.0,
) -> int:
    """Publish a message built from JSON fields, ``count`` times at ``rate`` Hz.

    Waits (up to ``match_timeout`` s) until a subscriber of the topic is reachable, so
    the first message is not sent into the void; closing the bus flushes the last."""
    msg = parse_pub_fields(topic, fields_json)
    if not bus.wait_matching(topic, match_timeout, type(msg).QOS):
        print(
            f"asv topic pub: no subscriber of {topic} within {match_timeout:g} s; "
            "publishing anyway",
            file=sys.stderr,
        )
    r = clock.Rate(rate) if rate > 0 else None
    for i in range(count):
        if i:
            msg.stamp = clock.now()
        bus.publish(topic, msg)
        if r is not None and i + 1 < count:
            r.sleep()
    return 0


def topic_call(bus: Bus, topic: str, fields_json: str, timeout: float = 5.0) -> int:
    """Send the request built from JSON fields to the queryable ``topic``; print its
    ``Reply`` as a JSON line. 0 when the reply is ok, 1 when refused or unanswered."""
    reply = bus.query(topic, parse_pub_fields(topic, fields_json), timeout=timeout)
    print(json.dumps({"topic": topic, **printable(reply)}, default=str), flush=True)
    if not reply.ok:
        print(f"asv topic call: {topic}: {reply.error}", file=sys.stderr)
    return 0 if reply.ok else 1
