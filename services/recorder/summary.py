"""The summary of a recorded log: what ``asv log summary FILE`` prints.

Pure: it takes the records of a log (:class:`services.recorder.mcapfile.Record`, in log-time
order, as :func:`~services.recorder.mcapfile.iter_records` yields them) and the file's
:class:`~services.recorder.mcapfile.FileInfo`, and returns a :class:`LogSummary`, which renders
as text for the terminal (:func:`format_text`), Markdown (:func:`format_markdown`) or a JSON
object (:meth:`LogSummary.to_dict`). Nothing here reads or writes a file.

Figures (all times from the records' log time, seconds; ``t`` values are seconds since the
first record of the log):

* ``duration_s``: last log time - first log time.
* per topic (the full Zenoh key ``asv/<vehicle>/<suffix>``): ``count``, ``rate_hz`` (mean rate,
  ``(count - 1) / (last - first)``; None with fewer than two records or no time between them),
  ``largest_gap_s`` and ``largest_gap_at_s`` (the ``t`` of the record that opens the gap),
  ``gaps`` (intervals longer than ``GAP_FACTOR`` = 3 times the topic's median interval) and
  ``undecodable`` (records whose payload does not decode as their schema).
* ``events``: the mission events on ``executor/events`` (:class:`~common.messages.ExecutorEvent`:
  ``start``, ``sampled``, ``done`` ...), each with ``t``, ``stamp`` (the message's clock s),
  ``kind`` and ``text``.
* ``samples``: the executor's ``sample_logged`` events (target, name, lat, lon, depth; the
  sample log's record), or, in a log without them, its ``sampled`` events (target only).
* ``degradations``: per ``health/<service>`` message, each transition into ``degraded`` or
  ``failed`` (also a first message in that state) with its ``t``, ``status`` and ``message``,
  and ``recovered_t`` when the service later reported ``ok`` again (None while it did not).
* ``finished``: the file has its footer (a clean stop); otherwise ``unfinished`` (no footer,
  read to its last whole record) or ``salvaged`` (read with ``--salvage``: a cut-short last
  record was dropped at byte ``truncated_at``).
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from common.messages import MESSAGE_TYPES, ExecutorEvent, Health, Message, type_for_topic

GAP_FACTOR = 3.0
"""An interval longer than this many times the topic's median interval counts as a gap."""

SUMMARY_VERSION = 1

_BY_SCHEMA: dict[str, type[Message]] = {f"asv.{c.__name__}": c for c in MESSAGE_TYPES}


def message_type(schema_name: str, suffix: str) -> type[Message] | None:
    """The message class of a record: by its schema name ``asv.<ClassName>``, else by its key
    suffix (:func:`common.messages.type_for_topic`); None when neither names one."""
    return _BY_SCHEMA.get(schema_name) or type_for_topic(suffix)


def decode_message(record: Any) -> Message | None:
    """The decoded message of a ``Record`` (``schema_name``, ``suffix``, ``payload``); None
    when its type is unknown or the payload does not decode (never raises)."""
    cls = message_type(record.schema_name, record.suffix)
    if cls is None:
        return None
    try:
        return cls.decode(record.payload)
    except Exception:  # DecodeError, or a schema mismatch in a foreign file: not ours to fix
        return None


# --------------------------------------------------------------------------- result types


@dataclass(frozen=True)
class TopicStats:
    """One channel's figures (module docstring); times in seconds."""

    key: str
    schema_name: str
    count: int
    first_t: float
    last_t: float
    rate_hz: float | None
    largest_gap_s: float | None
    largest_gap_at_s: float | None
    median_interval_s: float | None
    gaps: int
    undecodable: int


@dataclass(frozen=True)
class Degradation:
    """A service's transition into ``degraded``/``failed`` at ``t`` s; ``recovered_t`` when it
    reported ``ok`` again (None if it never did within the log)."""

    service: str
    t: float
    status: str
    message: str
    recovered_t: float | None


@dataclass(frozen=True)
class LogSummary:
    """Everything ``asv log summary`` reports (module docstring)."""

    path: str
    state: str  # "finished" | "unfinished" | "salvaged"
    truncated_at: int | None
    vehicle: str | None
    start_ns: int | None
    end_ns: int | None
    duration_s: float
    messages: int
    topics: list[TopicStats]
    events: list[dict[str, Any]]
    samples: list[dict[str, Any]]
    degradations: list[Degradation]
    warnings: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """The summary as a JSON-able object (``--json``)."""
        return {
            "version": SUMMARY_VERSION,
            "path": self.path,
            "state": self.state,
            "finished": self.state == "finished",
            "truncated_at": self.truncated_at,
            "vehicle": self.vehicle,
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "duration_s": self.duration_s,
            "messages": self.messages,
            "topics": [vars(t) for t in self.topics],
            "events": list(self.events),
            "samples": list(self.samples),
            "degradations": [vars(d) for d in self.degradations],
            "warnings": list(self.warnings),
        }


# --------------------------------------------------------------------------- summarising


class _Topic:
    def __init__(self, key: str, schema_name: str) -> None:
        self.key, self.schema_name = key, schema_name
        self.times: list[int] = []
        self.undecodable = 0


def _topic_stats(tp: _Topic, t0: int) -> TopicStats:
    ts = tp.times
    n = len(ts)
    if n == 0:  # a channel the file declares without a message
        return TopicStats(tp.key, tp.schema_name, 0, 0.0, 0.0, None, None, None, None, 0, 0)
    rel = [(t - t0) / 1e9 for t in ts]
    span = (ts[-1] - ts[0]) / 1e9
    rate = (n - 1) / span if n >= 2 and span > 0 else None
    gap = gap_at = median = None
    gaps = 0
    if n >= 2:
        iv = [(b - a) / 1e9 for a, b in zip(ts, ts[1:], strict=False)]
        i = max(range(len(iv)), key=iv.__getitem__)
        gap, gap_at = iv[i], rel[i]
        median = statistics.median(iv)
        gaps = sum(1 for x in iv if x > GAP_FACTOR * median) if median > 0 else 0
    return TopicStats(
        key=tp.key,
        schema_name=tp.schema_name,
        count=n,
        first_t=rel[0],
        last_t=rel[-1],
        rate_hz=rate,
        largest_gap_s=gap,
        largest_gap_at_s=gap_at,
        median_interval_s=median,
        gaps=gaps,
        undecodable=tp.undecodable,
    )


def finite_or_none(x: Any) -> Any:
    """``x`` unless it is a non-finite float (event data may carry NaN; JSON has none)."""
    return None if isinstance(x, float) and not math.isfinite(x) else x


def _sample(ev: ExecutorEvent, t: float) -> dict[str, Any]:
    d = ev.data
    out: dict[str, Any] = {"t": t, "stamp": ev.stamp, "target_id": d.get("target_id")}
    for k in ("name", "lat", "lon", "depth_m", "distance_m"):
        out[k] = finite_or_none(d.get(k))
    return out


def summarise(
    records: Iterable[Any],  # mcapfile.Record
    info: Any = None,  # mcapfile.FileInfo, or None
    *,
    path: str = "",
    salvaged: bool = False,
) -> LogSummary:
    """The :class:`LogSummary` of ``records`` (in log-time order). ``info`` (the file's
    ``FileInfo``) gives the finished state and the truncation offset; ``salvaged``: the records
    were read with ``salvage=True``."""
    topics: dict[str, _Topic] = {}
    first: int | None = None
    last: int | None = None
    vehicle: str | None = None
    raw_events: list[tuple[int, ExecutorEvent]] = []
    health: list[tuple[int, str, Health]] = []
    warnings: list[str] = []
    n = 0
    for rec in records:
        n += 1
        first = rec.log_time_ns if first is None else min(first, rec.log_time_ns)
        last = rec.log_time_ns if last is None else max(last, rec.log_time_ns)
        vehicle = vehicle or rec.vehicle
        tp = topics.get(rec.key)
        if tp is None:
            tp = topics[rec.key] = _Topic(rec.key, rec.schema_name)
        tp.times.append(rec.log_time_ns)
        if rec.suffix == ExecutorEvent.TOPIC or rec.suffix.startswith("health/"):
            msg = decode_message(rec)
            if isinstance(msg, ExecutorEvent):
                raw_events.append((rec.log_time_ns, msg))
            elif isinstance(msg, Health):
                health.append((rec.log_time_ns, rec.suffix.split("/", 1)[1], msg))
            else:
                tp.undecodable += 1
    t0 = first if first is not None else 0
    for key, ch in (getattr(info, "channels", None) or {}).items():
        topics.setdefault(key, _Topic(key, ch.schema_name))

    def rel(t: int) -> float:
        return (t - t0) / 1e9

    for tp in topics.values():
        tp.times.sort()  # log-time order is promised; a summary should not depend on it
    events = [
        {"t": rel(t), "stamp": e.stamp, "kind": e.kind, "text": e.text} for t, e in raw_events
    ]
    logged = [_sample(e, rel(t)) for t, e in raw_events if e.kind == "sample_logged"]
    samples = logged or [_sample(e, rel(t)) for t, e in raw_events if e.kind == "sampled"]
    degradations: list[Degradation] = []
    status: dict[str, str] = {}
    open_: dict[str, int] = {}  # service → index in degradations of its open episode
    for t, svc, h in health:
        prev = status.get(svc)
        status[svc] = h.status
        if h.status == prev:
            continue
        if h.status in ("degraded", "failed"):
            if svc in open_:  # degraded → failed (or back): close the earlier, open a new
                i = open_[svc]
                degradations[i] = _recovered(degradations[i], rel(t))
            open_[svc] = len(degradations)
            degradations.append(Degradation(svc, rel(t), h.status, h.message, None))
        elif svc in open_:
            i = open_.pop(svc)
            degradations[i] = _recovered(degradations[i], rel(t))
    for tp in topics.values():
        if tp.undecodable:
            warnings.append(f"{tp.key}: {tp.undecodable} record(s) do not decode")
    finished = bool(getattr(info, "finished", False))
    truncated_at = getattr(info, "truncated_at", None)
    state = "finished" if finished else ("salvaged" if salvaged and truncated_at else "unfinished")
    return LogSummary(
        path=path or str(getattr(info, "path", "")),
        state=state,
        truncated_at=truncated_at,
        vehicle=vehicle,
        start_ns=first,
        end_ns=last,
        duration_s=0.0 if first is None or last is None else (last - first) / 1e9,
        messages=n,
        topics=[_topic_stats(topics[k], t0) for k in sorted(topics)],
        events=events,
        samples=samples,
        degradations=degradations,
        warnings=warnings,
    )


def _recovered(d: Degradation, t: float) -> Degradation:
    return Degradation(d.service, d.t, d.status, d.message, t)


# --------------------------------------------------------------------------- rendering


def _num(x: float | None, fmt: str = ".1f") -> str:
    return "–" if x is None else format(x, fmt)


def _clock(t: float) -> str:
    """Seconds as ``h:mm:ss.s`` (``mm:ss.s`` under an hour)."""
    m, s = divmod(round(t, 1), 60.0)  # rounded first: 59.97 s is 01:00.0, not 00:60.0
    h, m = divmod(int(m), 60)
    return f"{h}:{m:02d}:{s:04.1f}" if h else f"{m:02d}:{s:04.1f}"


def _prefix(key: str) -> str:
    parts = key.split("/", 2)
    return parts[2] if len(parts) == 3 and parts[0] == "asv" else key


def _state_line(s: LogSummary) -> str:
    if s.state == "finished":
        return "finished (footer present)"
    if s.state == "salvaged":
        return f"salvaged (cut short at byte {s.truncated_at}; the partial record was dropped)"
    return "unfinished (no footer: recording stopped without closing the file)"


def format_text(s: LogSummary) -> str:
    """The summary for a terminal: header, topic table, events, samples, degradations."""
    lines = [
        f"{s.path}: {_state_line(s)}",
        f"vehicle {s.vehicle or '–'}, {s.messages} messages over {_clock(s.duration_s)} "
        f"({s.duration_s:.1f} s)",
        "",
        f"{'topic':<28} {'count':>7} {'rate Hz':>8} {'max gap s':>10} {'at':>9} {'gaps':>5}",
    ]
    for t in s.topics:
        at = "–" if t.largest_gap_at_s is None else _clock(t.largest_gap_at_s)
        bad = f"  ({t.undecodable} undecodable)" if t.undecodable else ""
        lines.append(
            f"{_prefix(t.key):<28} {t.count:>7} {_num(t.rate_hz):>8} "
            f"{_num(t.largest_gap_s, '.2f'):>10} {at:>9} {t.gaps:>5}{bad}"
        )
    lines += ["", f"mission events ({len(s.events)}):"]
    lines += [f"  {_clock(e['t'])}  {e['kind']}: {e['text']}" for e in s.events] or ["  none"]
    lines += ["", f"samples ({len(s.samples)}):"]
    for p in s.samples:
        where = (
            f" at {p['lat']:.6f}, {p['lon']:.6f}"
            if p["lat"] is not None and p["lon"] is not None
            else ""
        )
        depth = f", depth {p['depth_m']:.2f} m" if p.get("depth_m") is not None else ""
        lines.append(f"  {_clock(p['t'])}  {p.get('name') or p['target_id']}{where}{depth}")
    if not s.samples:
        lines.append("  none")
    lines += ["", f"health degradations ({len(s.degradations)}):"]
    for d in s.degradations:
        until = "not recovered" if d.recovered_t is None else f"ok again at {_clock(d.recovered_t)}"
        lines.append(f"  {_clock(d.t)}  {d.service} {d.status}: {d.message} ({until})")
    if not s.degradations:
        lines.append("  none")
    if s.warnings:
        lines += ["", "warnings:", *(f"  {w}" for w in s.warnings)]
    return "\n".join(lines) + "\n"


def format_markdown(s: LogSummary) -> str:
    """The summary as Markdown (tables of topics, events, samples, degradations)."""
    lines = [
        f"# Log summary: `{s.path}`",
        "",
        f"{_state_line(s)}; vehicle {s.vehicle or '–'}; {s.messages} messages over "
        f"{s.duration_s:.1f} s.",
        "",
        "| topic | count | rate (Hz) | largest gap (s) | at | gaps > 3× median |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for t in s.topics:
        at = "–" if t.largest_gap_at_s is None else _clock(t.largest_gap_at_s)
        lines.append(
            f"| `{_prefix(t.key)}` | {t.count} | {_num(t.rate_hz)} | "
            f"{_num(t.largest_gap_s, '.2f')} | {at} | {t.gaps} |"
        )
    lines += ["", "## Mission events", ""]
    lines += [f"- {_clock(e['t'])} **{e['kind']}**: {e['text']}" for e in s.events] or ["none"]
    lines += ["", "## Samples", ""]
    lines += [
        f"- {_clock(p['t'])} {p.get('name') or p['target_id']}"
        + (
            f" ({p['lat']:.6f}, {p['lon']:.6f})"
            if p["lat"] is not None and p["lon"] is not None
            else ""
        )
        for p in s.samples
    ] or ["none"]
    lines += ["", "## Health degradations", ""]
    lines += [
        f"- {_clock(d.t)} `{d.service}` {d.status}: {d.message}"
        + ("" if d.recovered_t is None else f" (ok again at {_clock(d.recovered_t)})")
        for d in s.degradations
    ] or ["none"]
    return "\n".join(lines) + "\n"


def counts(summary: LogSummary) -> Mapping[str, int]:
    """Topic key → record count (a convenience for callers and tests)."""
    return {t.key: t.count for t in summary.topics}
