"""The mission's sample log (DESIGN "Files": JSON lines, one per sample, fsynced).

One line per water sample taken, a JSON object::

    {"v": 1, "target_id": 3, "name": "T3", "stamp": 1234.5, "lat": 43.7, "lon": -79.4,
     "distance_m": 1.2, "depth_m": 2.31}

``target_id``: the target's node id in the mission graph; ``name``: its name; ``stamp``:
clock seconds (``common.clock``) when the sample was triggered; ``lat``, ``lon``: WGS84
degrees of the boat then; ``distance_m``: metres from the boat to the target; ``depth_m``:
water depth from ``sonar/depth`` in metres, ``null`` when none was known.

:meth:`SampleLog.append` writes one whole line with a single ``write`` and fsyncs it
before returning, so a record that was acknowledged survives a crash or power cut. A
target is never sampled twice: appending a target already in the log raises
:class:`DuplicateSampleError`, and a :class:`SampleLog` opened on an existing file knows
its targets, so this holds across restarts. :func:`load` refuses a corrupt line with a
:class:`SampleLogError` naming the file and line number; only a truncated **last** line
(no trailing newline and not a valid record: what a crash in the middle of a write
leaves) is dropped with a warning. Opening a :class:`SampleLog` on such a file cuts the
partial line off (so the next record starts on a line of its own).
"""

from __future__ import annotations

import json
import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from common.fileio import fsync_dir, read_if_exists

SAMPLE_LOG_VERSION = 1

log = logging.getLogger("asv.executor")

_FIELDS = ("v", "target_id", "name", "stamp", "lat", "lon", "distance_m", "depth_m")


class SampleLogError(ValueError):
    """A sample log that cannot be read or a record that cannot be written; the message
    names the file (and line)."""


class DuplicateSampleError(SampleLogError):
    """The target is already in the sample log (a target is never sampled twice)."""


@dataclass(frozen=True)
class SampleRecord:
    """One sample: ``target_id`` (graph node id), ``name``, ``stamp`` (clock s), ``lat``,
    ``lon`` (WGS84 deg), ``distance_m`` (m from the boat to the target, >= 0), ``depth_m``
    (water depth in m from ``sonar/depth``, None when unknown)."""

    target_id: int
    name: str
    stamp: float
    lat: float
    lon: float
    distance_m: float
    depth_m: float | None = None

    def __post_init__(self) -> None:
        problem = _problem(self)
        if problem:
            raise ValueError(problem)

    def to_dict(self) -> dict[str, Any]:
        """The record as its JSON object (with the version ``v``)."""
        return {
            "v": SAMPLE_LOG_VERSION,
            "target_id": self.target_id,
            "name": self.name,
            "stamp": self.stamp,
            "lat": self.lat,
            "lon": self.lon,
            "distance_m": self.distance_m,
            "depth_m": self.depth_m,
        }

    @classmethod
    def from_dict(cls, d: Any) -> SampleRecord:
        """Parse one JSON object; raises ValueError saying what is wrong with it."""
        if not isinstance(d, dict):
            raise ValueError(f"a record must be a JSON object, got {type(d).__name__}")
        if d.get("v") != SAMPLE_LOG_VERSION:
            raise ValueError(f"unknown record version v={d.get('v')!r} (known: 1)")
        missing = [k for k in _FIELDS if k not in d]
        extra = sorted(set(d) - set(_FIELDS))
        if missing or extra:
            raise ValueError(f"missing fields {missing}, unknown fields {extra}")
        num = {}
        for k in ("stamp", "lat", "lon", "distance_m", "depth_m"):
            x = d[k]
            if x is None and k == "depth_m":
                num[k] = None
            elif isinstance(x, bool) or not isinstance(x, int | float):
                raise ValueError(f"{k} must be a number, got {x!r}")
            else:
                num[k] = float(x)
        return cls(target_id=d["target_id"], name=d["name"], **num)


def _finite(x: object) -> bool:
    return isinstance(x, float | int) and not isinstance(x, bool) and math.isfinite(x)


def _problem(r: SampleRecord) -> str:
    """What is wrong with ``r`` ("" when nothing)."""
    if isinstance(r.target_id, bool) or not isinstance(r.target_id, int) or r.target_id < 0:
        return f"target_id must be an integer >= 0, got {r.target_id!r}"
    if not isinstance(r.name, str):
        return f"name must be a string, got {r.name!r}"
    if not _finite(r.stamp):
        return f"stamp must be a finite number of seconds, got {r.stamp!r}"
    if not (_finite(r.lat) and -90.0 <= r.lat <= 90.0):
        return f"lat must be in [-90, 90], got {r.lat!r}"
    if not (_finite(r.lon) and -180.0 <= r.lon <= 180.0):
        return f"lon must be in [-180, 180], got {r.lon!r}"
    if not (_finite(r.distance_m) and r.distance_m >= 0.0):
        return f"distance_m must be finite and >= 0, got {r.distance_m!r}"
    if r.depth_m is not None and not (_finite(r.depth_m) and r.depth_m >= 0.0):
        return f"depth_m must be null or finite and >= 0, got {r.depth_m!r}"
    return ""


def _parse(path: Path, data: bytes) -> tuple[list[SampleRecord], int]:
    """Records of the log's bytes and the byte length of its valid part (less than
    ``len(data)`` when a truncated last line was dropped)."""
    records: list[SampleRecord] = []
    seen: dict[int, int] = {}
    lines = data.split(b"\n")
    # data ends with "\n" -> the last element is b"" (no partial line)
    tail = lines.pop()
    offset = 0
    for i, raw in enumerate(lines, start=1):
        rec = _parse_line(path, i, raw)
        if rec.target_id in seen:
            raise SampleLogError(
                f"{path}:{i}: target {rec.target_id} was already sampled on line "
                f"{seen[rec.target_id]}"
            )
        seen[rec.target_id] = i
        records.append(rec)
        offset += len(raw) + 1
    if tail:
        i = len(lines) + 1
        try:
            rec = _parse_line(path, i, tail)
        except SampleLogError as exc:
            log.warning(
                "%s: dropping a truncated last line %d (%d bytes): %s", path, i, len(tail), exc
            )
            return records, offset
        if rec.target_id in seen:
            raise SampleLogError(
                f"{path}:{i}: target {rec.target_id} was already sampled on line "
                f"{seen[rec.target_id]}"
            )
        records.append(rec)
        offset += len(tail)
    return records, offset


def _parse_line(path: Path, i: int, raw: bytes) -> SampleRecord:
    try:
        d = json.loads(raw.decode("utf-8"))
        return SampleRecord.from_dict(d)
    except (UnicodeDecodeError, ValueError, TypeError) as exc:
        raise SampleLogError(f"{path}:{i}: corrupt sample record: {exc}") from exc


def load(path: str | Path) -> list[SampleRecord]:
    """The records of the sample log at ``path`` in file order ([] when it does not exist).
    Raises :class:`SampleLogError` naming the line of a corrupt record or of a target
    sampled twice; a truncated last line is dropped with a warning (logger
    ``asv.executor``). Read-only."""
    p = Path(path)
    try:
        data = read_if_exists(p)
    except OSError as exc:
        raise SampleLogError(f"cannot read the sample log {p}: {exc}") from exc
    return [] if data is None else _parse(p, data)[0]


class SampleLog:
    """An append-only sample log at ``path`` (created on the first append). Opening it
    reads the existing records (:func:`load`'s refusals apply) and cuts off a truncated
    last line, or ends a complete last line lacking its newline, so appends stay one
    record per line."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            data = self.path.read_bytes()
        except FileNotFoundError:
            data = b""
        except OSError as exc:
            raise SampleLogError(f"cannot read the sample log {self.path}: {exc}") from exc
        records, valid = _parse(self.path, data)
        if valid < len(data):
            with self.path.open("r+b") as f:
                f.truncate(valid)
                f.flush()
                os.fsync(f.fileno())
        elif data and not data.endswith(b"\n"):
            self._write(b"\n")
        self._records = records
        self._ids = {r.target_id for r in records}

    @property
    def records(self) -> list[SampleRecord]:
        """The records in the log, oldest first (a copy)."""
        return list(self._records)

    def sampled_ids(self) -> set[int]:
        """Target ids already sampled (a copy)."""
        return set(self._ids)

    def __contains__(self, target_id: object) -> bool:
        return target_id in self._ids

    def append(self, record: SampleRecord) -> None:
        """Write ``record`` as one line and fsync it. Raises :class:`DuplicateSampleError`
        when its target is already in the log (nothing written)."""
        if record.target_id in self._ids:
            first = next(r for r in self._records if r.target_id == record.target_id)
            raise DuplicateSampleError(
                f"{self.path}: target {record.target_id} ({first.name!r}) was already "
                f"sampled at stamp {first.stamp}; a target is never sampled twice"
            )
        line = json.dumps(record.to_dict(), allow_nan=False, separators=(",", ":")) + "\n"
        self._write(line.encode("utf-8"))
        self._records.append(record)
        self._ids.add(record.target_id)

    def _write(self, data: bytes) -> None:
        created = not self.path.exists()
        if created:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
        try:
            view = memoryview(data)
            while view:
                n = os.write(fd, view)
                view = view[n:]
            os.fsync(fd)
        finally:
            os.close(fd)
        if created:
            fsync_dir(self.path.parent)
