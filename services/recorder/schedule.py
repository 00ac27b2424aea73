"""The pure core of ``asv replay``: which recorded messages go back on the bus, when, and
with which ``stamp``.

Source: issue 23 ("asv replay": recorded messages back on the bus with their original
spacing, scaled, stamps shifted to now) and DESIGN "Bus" (msgpack maps with ``v`` and
``stamp``, clock seconds).

A replay started at replay-clock time ``t0`` (``common.clock`` seconds) takes the selected
records in log-time order; the first of them, at log time ``ref``, is the replay's origin:

* record ``r`` is due at ``t0 + (r.log_time - ref) / scale`` (``scale`` 2 = twice as fast);
* its ``stamp`` is shifted by ``t0 - ref`` (the same for every message, so the spacing of
  stamps, and each stamp's offset from its log time, are kept): :func:`shift_stamp`. Only
  a payload that decodes as the registered message of its key is re-encoded, with that one
  map value changed (everything else byte-identical, the map order kept); any other
  payload (unknown key, undecodable, foreign schema version) is passed on unchanged.

At ``scale`` 1 on a clock of the recording's time scale every message reaches its
subscribers as old (now − stamp) as it was when it was recorded. With ``scale`` ≠ 1 the
stamps keep their recorded spacing while the messages come faster (or slower), so stamps
run ahead of (behind) the replay clock by ``(1 − 1/scale)`` of the elapsed log time;
consumers that judge freshness by stamp (the mapper's ``stale_s``) should then run on a
clock of that scale instead (``ASV_TIME_SCALE`` / ``ASV_EPOCH`` for the replay and the
consumers alike, replay ``--scale 1``).

What is not replayed (:class:`Selection`):

* ``<key>/meta`` channels, ever: the recorder's metadata-only records of the camera frames
  it throttled (no image: published on the bus they would look like broken frames);
* ``health/**`` unless ``with_health`` (a replayed health would impersonate the services);
* ``sim/**`` unless ``with_sim`` (``sim/truth`` would impersonate the simulator, e.g. to a
  mission watch counting collisions, and ``sim/fault`` would inject faults into a running
  simulator);
* ``control/thrust`` unless ``with_thrust`` (it would drive a listening vehicle bridge).

A ``topics`` pattern whose first segment is ``health`` or ``sim``, or that is exactly
``control/thrust``, asks for that group explicitly.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Protocol

import msgpack
import zenoh

from common import messages
from common.messages import MessageError

NS = 1_000_000_000
"""Nanoseconds per second (log times are ns)."""
GROUPS = {"health": "health/**", "sim": "sim/**", "thrust": "control/thrust"}
"""The key expressions left out unless asked for (``with_<group>``)."""


class RecordLike(Protocol):
    """What the schedule needs of a ``services.recorder.mcapfile.Record``."""

    suffix: str
    log_time_ns: int
    payload: bytes


@functools.lru_cache(maxsize=1024)
def _matches(pattern: str, suffix: str) -> bool:
    """True when key expression ``pattern`` (under ``asv/<vehicle>/``) includes ``suffix``."""
    return zenoh.KeyExpr(f"asv/v/{pattern}").includes(zenoh.KeyExpr(f"asv/v/{suffix}"))


def is_meta(suffix: str) -> bool:
    """True for the recorder's metadata-only channels (``camera/left/meta``)."""
    return suffix.rsplit("/", 1)[-1] == "meta"


@dataclass(frozen=True)
class Selection:
    """Which records a replay takes.

    ``topics``: key expressions under ``asv/<vehicle>/`` (``nav/odom``, ``sonar/*``); empty =
    every key. ``start_s`` / ``end_s``: seconds from the log's start (log time), None = its
    start / end. ``with_*``: include the groups of :data:`GROUPS`."""

    topics: tuple[str, ...] = ()
    start_s: float | None = None
    end_s: float | None = None
    with_health: bool = False
    with_sim: bool = False
    with_thrust: bool = False

    def __post_init__(self) -> None:
        for name in ("start_s", "end_s"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be finite seconds >= 0, got {v}")
        if self.start_s is not None and self.end_s is not None and self.end_s <= self.start_s:
            raise ValueError(f"end_s ({self.end_s:g}) must be after start_s ({self.start_s:g})")

    def excluded(self) -> tuple[str, ...]:
        """The key expressions left out (the groups not asked for)."""
        asked = {
            "health": self.with_health or any(t.split("/")[0] == "health" for t in self.topics),
            "sim": self.with_sim or any(t.split("/")[0] == "sim" for t in self.topics),
            "thrust": self.with_thrust or "control/thrust" in self.topics,
        }
        return tuple(GROUPS[g] for g, yes in asked.items() if not yes)

    def keys(self) -> list[str] | None:
        """Full-key expressions for ``mcapfile.iter_records(keys=...)`` (any vehicle), or
        None for every key."""
        return [f"asv/*/{t}" for t in self.topics] or None

    def window_ns(self, log_start_ns: int) -> tuple[int | None, int | None]:
        """(start_ns, end_ns) log times of the window, for ``iter_records``."""
        start = None if self.start_s is None else log_start_ns + round(self.start_s * NS)
        end = None if self.end_s is None else log_start_ns + round(self.end_s * NS)
        return start, end

    def keeps(self, suffix: str) -> bool:
        """True when a record of key ``suffix`` is replayed (topics, exclusions, meta)."""
        if is_meta(suffix):
            return False
        if self.topics and not any(_matches(t, suffix) for t in self.topics):
            return False
        return not any(_matches(x, suffix) for x in self.excluded())


def shift_stamp(suffix: str, payload: bytes, shift_s: float) -> bytes:
    """``payload`` with its ``stamp`` moved by ``shift_s`` seconds when it decodes as the
    registered message of ``suffix`` (validated); otherwise ``payload`` unchanged."""
    mtype = messages.type_for_topic(suffix)
    if mtype is None or shift_s == 0:
        return payload
    try:
        d = msgpack.unpackb(payload)
        mtype.from_dict(d)  # validation only; ``d`` itself is re-packed
    except (MessageError, ValueError, TypeError, msgpack.ExtraData, msgpack.UnpackException):
        return payload
    d["stamp"] = float(d["stamp"]) + shift_s
    return msgpack.packb(d, use_bin_type=True)


def qos_of(suffix: str) -> str:
    """The bus QoS of a key (its registered message's, else reliable)."""
    mtype = messages.type_for_topic(suffix)
    return mtype.QOS if mtype is not None else "reliable"


@dataclass(frozen=True)
class Scheduled:
    """One message to put back on the bus.

    ``delay_s``: replay-clock seconds after the replay's start ``t0`` when it is due.
    ``at_s``: that time on the replay clock (``t0 + delay_s``). ``log_s``: its log time,
    seconds after the replay's origin (the first selected record). ``payload``: stamp
    shifted by ``shift_s`` seconds (:func:`shift_stamp`; the same for the whole replay).
    ``qos``: the key's bus QoS (:func:`qos_of`)."""

    delay_s: float
    at_s: float
    log_s: float
    suffix: str
    payload: bytes
    qos: str
    shift_s: float


def schedule(
    records: Iterable[RecordLike],
    t0: float,
    scale: float = 1.0,
    selection: Selection | None = None,
) -> Iterator[Scheduled]:
    """The replay of ``records`` (log-time order) started at replay-clock time ``t0`` (s)
    at ``scale`` (log seconds per replay-clock second): what is due when, stamps shifted by
    ``t0 - ref`` where ``ref`` is the first kept record's log time. Records ``selection``
    does not keep are skipped (``selection.keeps``); lazy, one record at a time."""
    if not (math.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be a finite number > 0, got {scale}")
    sel = selection or Selection()
    ref_ns: int | None = None
    shift = 0.0
    for r in records:
        if not sel.keeps(r.suffix):
            continue
        if ref_ns is None:
            ref_ns = r.log_time_ns
            shift = t0 - ref_ns / NS
        log_s = (r.log_time_ns - ref_ns) / NS
        delay = log_s / scale
        yield Scheduled(
            delay_s=delay,
            at_s=t0 + delay,
            log_s=log_s,
            suffix=r.suffix,
            payload=shift_stamp(r.suffix, r.payload, shift),
            qos=qos_of(r.suffix),
            shift_s=shift,
        )
