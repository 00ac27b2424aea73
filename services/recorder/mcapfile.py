"""The recorder's log files: MCAP (zstd chunks), one channel per key, msgpack payloads as
they came (DESIGN "Files": "Logs: MCAP (zstd), one channel per key, msgpack payloads as
sent"). Pure file code: no Zenoh session (Zenoh's ``KeyExpr`` only matches key filters).

Layout of a file written by :class:`McapLog`:

- header: profile ``""``, library ``"asv-nav recorder"``; a metadata record ``asv``
  {vehicle, schema_version}.
- one schema per message type: name ``asv.<ClassName>`` (``asv.Odom``), encoding
  ``jsonschema``, data = a JSON Schema of the msgpack map (``title`` ``"asv.Odom v1"``,
  ``"x-asv-schema-version"``). Keys without a message type get schema id 0. The metadata
  of a throttled camera frame (``camera/left/meta`` ...) has schema ``asv.FrameMeta``.
- one channel per key: topic = the full Zenoh key ``asv/<vehicle>/<suffix>``,
  message_encoding ``msgpack``, metadata {vehicle, suffix, schema_version}.
- messages: data = the payload bytes exactly as received; log_time = receive time (ns of
  ``common.clock``); publish_time = the payload's ``stamp`` (ns) when it decodes, else
  log_time; sequence counts per channel from 1.
- chunks (schemas and channels travel inside them, so every complete chunk prefix is
  self-describing) are closed at ``chunk_bytes`` or ``flush_s`` wall seconds, then the file
  is flushed and fsynced: a process killed with -9 loses at most the open chunk.
- a file being written is ``*.mcap.part``, renamed to ``*.mcap`` by :meth:`McapLog.close`.

Reading (:func:`iter_records`, :func:`info`) walks the file record by record with the
``mcap`` library's record parsers (``StreamReader`` on each framed record, CRCs checked,
``breakup_chunk`` for chunks), keeping the byte offset of each record. Strictness:

- a malformed file (empty, bad magic, unknown opcode, a record that does not parse, a
  CRC mismatch, a chunk that does not decompress, a message on an unknown channel, bytes
  after the closing magic) → :class:`McapFormatError` naming the byte offset;
- a file ending cleanly on a record boundary without footer (a recorder killed between
  chunks) is *unfinished*: readable, ``FileInfo.finished`` False, no error;
- a file whose last record is cut short (killed mid-write, or truncated) →
  :class:`McapFormatError` naming the offset, unless ``salvage=True``: then everything up
  to the last complete record (so: complete chunks) is read and ``truncated_at`` is set.
  (A length field corrupted into one past the end of the file looks the same: strict
  reading names it; ``salvage`` reads up to it.)

Messages come in file order with each chunk's messages sorted by log time; the recorder
writes in receive order, so that is log-time order unless the clock stepped back.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import os
import struct
import time
import types
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, Literal, Union, get_args, get_origin, get_type_hints

import msgpack
import numpy as np
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Footer, Message, Schema
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from common import messages
from common.schema import SCHEMA_VERSION, Arr, Num

__all__ = [
    "FRAME_KEYS",
    "LIBRARY",
    "META_SUFFIX",
    "ChannelInfo",
    "FileInfo",
    "McapFormatError",
    "McapLog",
    "Record",
    "frame_meta",
    "info",
    "iter_records",
    "json_schema",
    "schema_name_for",
]

LIBRARY = "asv-nav recorder"
MAGIC = b"\x89MCAP0\r\n"
MESSAGE_ENCODING = "msgpack"
SCHEMA_ENCODING = "jsonschema"
FRAME_KEYS: dict[str, str] = {
    "camera/left": "jpeg",
    "camera/right": "jpeg",
    "camera/depth": "depth",
}
"""Throttled frame suffixes → the pixel field left out of their ``/meta`` record."""
META_SUFFIX = "/meta"
FRAME_META = "asv.FrameMeta"
DEFAULT_CHUNK_BYTES = 512 * 1024
DEFAULT_FLUSH_S = 1.0
_VALID_OPCODES = {int(o) for o in Opcode}
_HDR = struct.Struct("<BQ")


# --- records and errors ------------------------------------------------------------------


class McapFormatError(ValueError):
    """A malformed or truncated MCAP file: ``path``, ``offset`` (byte offset of the bad
    record) and ``truncated`` (the file ends inside a record)."""

    def __init__(self, path: str | Path, offset: int, detail: str, truncated: bool = False):
        self.path = str(path)
        self.offset = offset
        self.detail = detail
        self.truncated = truncated
        super().__init__(f"{Path(path).name}: {detail}")


@dataclass(frozen=True)
class Record:
    """One recorded message. ``key``: full Zenoh key; ``suffix``: under ``asv/<vehicle>/``;
    times in ns of ``common.clock``; ``payload``: the msgpack bytes as received;
    ``schema_name``: ``asv.Odom`` ... or ``""``; ``sequence``: per channel, from 1."""

    key: str
    suffix: str
    vehicle: str
    log_time_ns: int
    publish_time_ns: int
    payload: bytes
    schema_name: str
    sequence: int


@dataclass
class ChannelInfo:
    """One channel of a file: its key, suffix, schema name and message count."""

    key: str
    suffix: str
    schema_name: str
    count: int = 0


@dataclass
class FileInfo:
    """What :func:`info` found: ``finished`` (footer present), message count, first/last
    log time (ns, None when empty), channels by key, ``truncated_at`` (byte offset of the
    cut record when read with ``salvage``)."""

    path: str
    finished: bool = False
    messages: int = 0
    start_ns: int | None = None
    end_ns: int | None = None
    channels: dict[str, ChannelInfo] = field(default_factory=dict)
    truncated_at: int | None = None


# --- JSON schemas -----------------------------------------------------------------------


def schema_name_for(suffix: str) -> str:
    """``asv.<ClassName>`` of a key suffix, ``asv.FrameMeta`` for ``<frame key>/meta``, else
    ``""`` (no message type: schema id 0)."""
    if suffix.endswith(META_SUFFIX) and suffix[: -len(META_SUFFIX)] in FRAME_KEYS:
        return FRAME_META
    cls = messages.type_for_topic(suffix)
    return f"asv.{cls.__name__}" if cls is not None else ""


def _num_bounds(spec: Num | Arr | None, out: dict[str, Any]) -> dict[str, Any]:
    if spec is not None:
        if spec.ge is not None:
            out["minimum"] = spec.ge
        if spec.le is not None:
            out["maximum"] = spec.le
        if getattr(spec, "gt", None) is not None:
            out["exclusiveMinimum"] = spec.gt
    return out


_BYTES: dict[str, Any] = {
    "type": "string",
    "contentEncoding": "base64",
    "description": "msgpack bin (base64 when shown as JSON)",
}


def _type_schema(tp: Any, spec: Any) -> dict[str, Any]:
    origin = get_origin(tp)
    if origin in (Union, types.UnionType):
        inner = [a for a in get_args(tp) if a is not type(None)]
        return {"anyOf": [_type_schema(inner[0], spec), {"type": "null"}]}
    if tp is Any:
        return {}
    if origin is Literal:
        return {"enum": list(get_args(tp))}
    if origin is list:
        return {"type": "array", "items": _type_schema(get_args(tp)[0], spec)}
    if origin is dict:
        return {"type": "object", "additionalProperties": _type_schema(get_args(tp)[1], spec)}
    if tp is bool:
        return {"type": "boolean"}
    if tp is int:
        return _num_bounds(spec, {"type": "integer"})
    if tp is float:
        return _num_bounds(spec, {"type": "number"})
    if tp is str:
        return {"type": "string"}
    if tp is bytes:
        return dict(_BYTES)
    if tp is np.ndarray and isinstance(spec, Arr):
        return {
            "type": "object",
            "description": f"numpy array, shape {list(spec.shape)}, little-endian C order",
            "properties": {
                "dtype": {"const": spec.dtype.str},
                "shape": {"type": "array", "items": {"type": "integer", "minimum": 0}},
                "data": dict(_BYTES),
            },
            "required": ["dtype", "shape", "data"],
            "additionalProperties": False,
        }
    return {}


def _fields(cls: type[messages.Message]) -> list[tuple[str, Any, Any]]:
    """(wire key, annotation, spec) of a message class's fields (``common.schema``'s
    metadata keys ``asv.key`` / ``asv.spec``)."""
    hints = get_type_hints(cls)
    return [
        (f.metadata.get("asv.key", f.name), hints[f.name], f.metadata.get("asv.spec"))
        for f in dataclasses.fields(cls)
    ]


def json_schema(name: str) -> dict[str, Any]:
    """The JSON Schema of the msgpack map of schema ``name`` (``asv.Odom``, ``asv.FrameMeta``)."""
    props: dict[str, Any] = {"v": {"const": SCHEMA_VERSION, "description": "schema version"}}
    required = ["v"]
    if name == FRAME_META:
        props.update(
            {
                "stamp": {"anyOf": [{"type": "number"}, {"type": "null"}]},
                "bytes": {"type": "integer", "minimum": 0, "description": "full payload size"},
                "shape": {"type": "array", "items": {"type": "integer"}},
            }
        )
        required += ["stamp", "bytes"]
        extra: bool = True  # the frame's other fields (width, height, fx, ...)
        desc = "a throttled camera frame: its fields without the pixel array, plus its size"
    else:
        cls = next(c for c in messages.MESSAGE_TYPES if f"asv.{c.__name__}" == name)
        for key, tp, spec in _fields(cls):
            s = _type_schema(tp, spec)
            if key == "stamp":
                s["description"] = "common.clock seconds"
            props[key] = s
            required.append(key)
        extra = False
        desc = (cls.__doc__ or "").strip().splitlines()[0]
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": f"{name} v{SCHEMA_VERSION}",
        "description": desc,
        "x-asv-schema-version": SCHEMA_VERSION,
        "type": "object",
        "properties": props,
        "required": required,
        "additionalProperties": extra,
    }


# --- payload helpers -----------------------------------------------------------------------


def _unpack(payload: bytes) -> Any:
    try:
        return msgpack.unpackb(payload)
    except Exception:  # noqa: BLE001 - any garbage: not a map
        return None


def _stamp_ns(d: Any) -> int | None:
    if isinstance(d, dict):
        s = d.get("stamp")
        if isinstance(s, int | float) and not isinstance(s, bool) and math.isfinite(s):
            if abs(s) < 9e9:  # fits int64 ns
                return int(round(s * 1e9))
    return None


def frame_meta(suffix: str, payload: bytes) -> bytes:
    """The ``asv.FrameMeta`` payload of a throttled frame on ``suffix`` (a ``FRAME_KEYS``
    key): the frame's fields without its pixel array, plus ``bytes`` (its payload size)
    and, for a depth image, ``shape``. A payload that is not a msgpack map gives
    {v, stamp: None, bytes}."""
    d = _unpack(payload)
    out: dict[str, Any] = {"v": SCHEMA_VERSION, "stamp": None}
    if isinstance(d, dict):
        pixels = FRAME_KEYS.get(suffix, "")
        px = d.get(pixels)
        out.update({k: v for k, v in d.items() if k != pixels and isinstance(k, str)})
        if isinstance(px, dict) and isinstance(px.get("shape"), list):
            out["shape"] = px["shape"]
    out["bytes"] = len(payload)
    return msgpack.packb(out, use_bin_type=True)


def _split_key(key: str) -> tuple[str, str]:
    """(vehicle, suffix) of ``asv/<vehicle>/<suffix>``; ValueError otherwise."""
    parts = key.split("/", 2)
    if len(parts) != 3 or parts[0] != "asv" or not parts[1] or not parts[2]:
        raise ValueError(f"key {key!r} is not asv/<vehicle>/<suffix>")
    return parts[1], parts[2]


# --- writing ----------------------------------------------------------------------------------


def _fsync(f: BinaryIO) -> None:
    f.flush()
    os.fsync(f.fileno())


class McapLog:
    """Writes one self-contained MCAP file (a context manager).

    ``path``: the finished file's name (``.mcap``); it is written as ``<path>.part`` and
    renamed on :meth:`close` (a ``path`` given with ``.part`` is written as is and renamed
    to the name without it). ``vehicle``: the id recorded in the file's metadata.
    ``chunk_bytes``: uncompressed bytes after which a chunk is closed; ``flush_s``: wall
    seconds after which the open chunk is closed at the next :meth:`write` or
    :meth:`maybe_flush`. Every closed chunk is flushed and fsynced.
    """

    def __init__(
        self,
        path: str | Path,
        vehicle: str,
        chunk_bytes: int = DEFAULT_CHUNK_BYTES,
        flush_s: float = DEFAULT_FLUSH_S,
    ) -> None:
        p = Path(path)
        if p.name.endswith(".part"):
            self.part_path, self.path = p, p.with_name(p.name[: -len(".part")])
        else:
            self.part_path, self.path = p.with_name(p.name + ".part"), p
        if chunk_bytes <= 0 or flush_s <= 0:
            raise ValueError("chunk_bytes and flush_s must be > 0")
        self.vehicle = vehicle
        self.chunk_bytes = int(chunk_bytes)
        self.flush_s = float(flush_s)
        self.messages = 0
        """Messages written (in closed or open chunks)."""
        self.payload_bytes = 0
        """Payload bytes written."""
        self.chunks = 0
        """Chunks closed (and fsynced)."""
        self.synced_messages = 0
        """Messages in fsynced chunks: what a ``kill -9`` now would leave readable."""
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, tuple[int, list[int]]] = {}  # key → (id, [sequence])
        self._pending = 0  # bytes in the open chunk (approx. uncompressed)
        self._opened = time.monotonic()
        self._last_flush = self._opened
        self._closed = False
        self.part_path.parent.mkdir(parents=True, exist_ok=True)
        self._f: BinaryIO = open(self.part_path, "wb")  # noqa: SIM115 - closed in close()
        try:
            # The writer's own chunk limit is only a backstop: this class closes chunks.
            self._w = Writer(
                self._f,
                chunk_size=4 * self.chunk_bytes,
                compression=CompressionType.ZSTD,
            )
            self._w.start(profile="", library=LIBRARY)
            self._w.add_metadata("asv", {"vehicle": vehicle, "schema_version": str(SCHEMA_VERSION)})
            self._w.flush()
            _fsync(self._f)
        except BaseException:
            self._f.close()
            raise

    def __enter__(self) -> McapLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def file_bytes(self) -> int:
        """Bytes in the file so far (closed chunks and the records before them)."""
        return self._f.tell() if not self._f.closed else self.path.stat().st_size

    def _channel(self, key: str) -> tuple[int, list[int]]:
        ch = self._channels.get(key)
        if ch is None:
            vehicle, suffix = _split_key(key)
            name = schema_name_for(suffix)
            schema_id = 0
            if name:
                schema_id = self._schemas.get(name, 0)
                if not schema_id:
                    data = json.dumps(json_schema(name), sort_keys=True).encode()
                    schema_id = self._w.register_schema(name, SCHEMA_ENCODING, data)
                    self._schemas[name] = schema_id
            cid = self._w.register_channel(
                key,
                MESSAGE_ENCODING,
                schema_id,
                {"vehicle": vehicle, "suffix": suffix, "schema_version": str(SCHEMA_VERSION)},
            )
            ch = self._channels[key] = (cid, [0])
        return ch

    def write(self, key: str, payload: bytes, log_time_ns: int) -> None:
        """Append one message of full Zenoh ``key`` (``asv/<vehicle>/<suffix>``) received at
        ``log_time_ns``; closes the chunk when it is full or older than ``flush_s``.
        ValueError on a key not under ``asv/<vehicle>/``; OSError on a write error."""
        if self._closed:
            raise ValueError(f"{self.part_path}: closed")
        cid, seq = self._channel(key)
        seq[0] += 1
        stamp = _stamp_ns(_unpack(payload))
        self._w.add_message(
            channel_id=cid,
            log_time=int(log_time_ns),
            data=bytes(payload),
            publish_time=stamp if stamp is not None and stamp >= 0 else int(log_time_ns),
            sequence=seq[0],
        )
        self.messages += 1
        self.payload_bytes += len(payload)
        self._pending += len(payload) + 31 + len(key)
        if self._pending >= self.chunk_bytes:
            self.flush()
        else:
            self.maybe_flush()

    def maybe_flush(self, now_mono: float | None = None) -> bool:
        """Close the open chunk if it is older than ``flush_s`` (wall seconds, monotonic);
        True when it did."""
        t = time.monotonic() if now_mono is None else now_mono
        if self._pending and t - self._last_flush >= self.flush_s:
            self.flush()
            return True
        return False

    def flush(self) -> None:
        """Close the open chunk (if any), flush and fsync the file."""
        if self._closed:
            return
        if self._pending:
            self.chunks += 1
        self._w.flush()
        _fsync(self._f)
        self._pending = 0
        self._last_flush = time.monotonic()
        self.synced_messages = self.messages

    def age_s(self) -> float:
        """Wall seconds since the file was opened."""
        return time.monotonic() - self._opened

    def abandon(self) -> Path:
        """Stop writing after a write error: close the file as it is (the chunks fsynced so
        far stay readable, ``salvage`` reads past a cut one); returns the ``.part`` path."""
        if not self._closed:
            self._closed = True
            try:
                self._f.close()
            except OSError:
                pass
        return self.part_path

    def close(self, finish: bool = True) -> Path:
        """Finish the file (last chunk, summary, footer), fsync it and rename ``.part`` →
        ``.mcap``; returns the final path. ``finish=False`` only flushes the closed chunks and
        leaves an unfinished ``.part`` (as a killed recorder would; for tests). Idempotent."""
        if self._closed:
            return self.path if self.path.exists() else self.part_path
        self._closed = True
        try:
            if finish:
                self._w.finish()
            else:
                self._w.flush()
            _fsync(self._f)
        finally:
            self._f.close()
        if not finish:
            return self.part_path
        os.replace(self.part_path, self.path)
        try:
            dfd = os.open(self.path.parent, os.O_RDONLY)
        except OSError:
            return self.path
        try:
            os.fsync(dfd)
        except OSError:
            pass
        finally:
            os.close(dfd)
        return self.path


# --- reading ----------------------------------------------------------------------------------


@dataclass
class _Chan:
    key: str
    suffix: str
    vehicle: str
    schema_name: str
    match: bool


class _Walker:
    """Walks one file record by record (offset bookkeeping around the mcap parsers)."""

    def __init__(self, path: str | Path, keys: Sequence[str] | None, salvage: bool) -> None:
        self.path = Path(path)
        self.salvage = salvage
        self.finished = False
        self.truncated_at: int | None = None
        self.schemas: dict[int, str] = {}
        self.channels: dict[int, _Chan] = {}
        self._keyexprs: list[Any] | None = None
        if keys is not None:
            import zenoh  # KeyExpr only: matching, no session

            try:
                self._keyexprs = [zenoh.KeyExpr(k) for k in keys]
            except Exception as e:  # zenoh.ZError
                raise ValueError(f"bad key expression in {list(keys)!r}: {e}") from None

    def _err(self, offset: int, detail: str, truncated: bool = False) -> McapFormatError:
        return McapFormatError(self.path, offset, detail, truncated)

    def _matches(self, key: str) -> bool:
        if self._keyexprs is None:
            return True
        import zenoh

        try:
            k = zenoh.KeyExpr(key)
        except Exception:  # noqa: BLE001 - a topic that is no key expression never matches
            return False
        return any(e.intersects(k) for e in self._keyexprs)

    def _truncated(self, offset: int, detail: str) -> bool:
        """Handle a cut last record: True (stop) with salvage, else raise."""
        if self.salvage:
            self.truncated_at = offset
            return True
        raise self._err(offset, detail, truncated=True)

    def _parse(self, offset: int, opcode: int, length: int, body: bytes) -> Any:
        """One framed record through the mcap library's StreamReader (CRCs checked)."""
        framed = io.BytesIO(_HDR.pack(opcode, length) + body)
        reader = StreamReader(framed, skip_magic=True, emit_chunks=True, validate_crcs=True)
        try:
            return next(iter(reader.records), None)
        except Exception as e:  # noqa: BLE001 - any parser failure is a malformed record
            raise self._err(
                offset, f"invalid record at byte {offset} (opcode 0x{opcode:02x}): {e!r}"
            ) from None

    def _chunk(self, offset: int, chunk: Chunk) -> list[Message]:
        try:
            inner = breakup_chunk(chunk, validate_crc=True)
        except CRCValidationError as e:
            raise self._err(offset, f"CRC mismatch in chunk at byte {offset} ({e})") from None
        except Exception as e:  # noqa: BLE001 - zstd errors, cut inner records, ...
            raise self._err(
                offset, f"chunk at byte {offset} does not decompress or parse: {e!r}"
            ) from None
        out: list[Message] = []
        for r in inner:
            if isinstance(r, Message):
                out.append(r)
            else:
                self._define(offset, r)
        return out

    def _define(self, offset: int, r: Any) -> None:
        if isinstance(r, Schema):
            self.schemas[r.id] = r.name
        elif isinstance(r, Channel):
            if r.schema_id and r.schema_id not in self.schemas:
                raise self._err(
                    offset,
                    f"channel {r.topic!r} at byte {offset} names unknown schema {r.schema_id}",
                )
            meta = r.metadata or {}
            try:
                vehicle, suffix = _split_key(r.topic)
            except ValueError:
                vehicle, suffix = meta.get("vehicle", ""), meta.get("suffix", r.topic)
            self.channels[r.id] = _Chan(
                r.topic, suffix, vehicle, self.schemas.get(r.schema_id, ""), self._matches(r.topic)
            )

    def messages(self) -> Iterator[tuple[int, _Chan, Message]]:
        """(offset of the containing record, channel, message) in file order; the messages
        of one chunk sorted by log time."""
        try:
            f = open(self.path, "rb")  # noqa: SIM115
        except OSError as e:
            raise McapFormatError(self.path, 0, f"cannot open: {e.strerror or e}") from None
        with f:
            size = os.fstat(f.fileno()).st_size
            head = f.read(len(MAGIC))
            if size == 0:
                raise self._err(0, "empty file (no MCAP magic at byte 0)")
            if head != MAGIC:
                if MAGIC.startswith(head):
                    if self._truncated(0, f"truncated magic at byte 0 ({size} bytes)"):
                        return
                raise self._err(0, f"bad magic at byte 0 (not an MCAP file): {head[:8]!r}")
            pos = len(MAGIC)
            while True:
                if pos == size:
                    return  # clean end on a record boundary: unfinished, not broken
                if size - pos < _HDR.size:
                    if self._truncated(
                        pos, f"truncated record header at byte {pos} ({size - pos} of 9 bytes)"
                    ):
                        return
                opcode, length = _HDR.unpack(f.read(_HDR.size))
                if opcode not in _VALID_OPCODES:
                    raise self._err(pos, f"unknown record opcode 0x{opcode:02x} at byte {pos}")
                end = pos + _HDR.size + length
                if end > size:
                    if self._truncated(
                        pos,
                        f"truncated record at byte {pos} (opcode 0x{opcode:02x}, length "
                        f"{length} past the end at {size})",
                    ):
                        return
                body = f.read(length)
                rec = self._parse(pos, opcode, length, body)
                if isinstance(rec, Chunk):
                    for m in sorted(self._chunk(pos, rec), key=lambda m: m.log_time):
                        yield pos, self._channel_of(pos, m), m
                elif isinstance(rec, Message):
                    yield pos, self._channel_of(pos, rec), rec
                elif isinstance(rec, Footer):
                    tail = f.read(len(MAGIC))
                    if tail != MAGIC:
                        if end + len(tail) == size and MAGIC.startswith(tail):
                            if self._truncated(end, f"truncated closing magic at byte {end}"):
                                return
                        raise self._err(end, f"bad closing magic at byte {end}")
                    if end + len(MAGIC) != size:
                        raise self._err(
                            end + len(MAGIC),
                            f"{size - end - len(MAGIC)} bytes after the closing magic at "
                            f"byte {end + len(MAGIC)}",
                        )
                    self.finished = True
                    return
                else:
                    self._define(pos, rec)
                pos = end

    def _channel_of(self, offset: int, m: Message) -> _Chan:
        ch = self.channels.get(m.channel_id)
        if ch is None:
            raise self._err(
                offset, f"message on unknown channel {m.channel_id} in record at byte {offset}"
            )
        return ch


def iter_records(
    path: str | Path,
    *,
    keys: Sequence[str] | None = None,
    start_ns: int | None = None,
    end_ns: int | None = None,
    salvage: bool = False,
) -> Iterator[Record]:
    """The messages of one file in log-time order (per chunk; the recorder writes chunks in
    time order). ``keys``: Zenoh key expressions (``"asv/*/nav/odom"``, ``"**/camera/**"``)
    a record's key must intersect (None = all); ``start_ns <= log_time_ns < end_ns``.
    ``salvage``: read a cut file up to its last complete record instead of raising.
    Raises :class:`McapFormatError` (see the module docstring), ValueError on a bad key
    expression."""
    walker = _Walker(path, keys, salvage)
    for _off, ch, m in walker.messages():
        if not ch.match:
            continue
        if start_ns is not None and m.log_time < start_ns:
            continue
        if end_ns is not None and m.log_time >= end_ns:
            continue
        yield Record(
            key=ch.key,
            suffix=ch.suffix,
            vehicle=ch.vehicle,
            log_time_ns=m.log_time,
            publish_time_ns=m.publish_time,
            payload=bytes(m.data),
            schema_name=ch.schema_name,
            sequence=m.sequence,
        )


def info(path: str | Path, salvage: bool = False) -> FileInfo:
    """Walk a whole file (strictly, as :func:`iter_records`) and summarise it."""
    walker = _Walker(path, None, salvage)
    out = FileInfo(path=str(path))
    for _off, ch, m in walker.messages():
        c = out.channels.get(ch.key)
        if c is None:
            c = out.channels[ch.key] = ChannelInfo(ch.key, ch.suffix, ch.schema_name)
        c.count += 1
        out.messages += 1
        out.start_ns = m.log_time if out.start_ns is None else min(out.start_ns, m.log_time)
        out.end_ns = m.log_time if out.end_ns is None else max(out.end_ns, m.log_time)
    for ch in walker.channels.values():  # channels without messages too
        out.channels.setdefault(ch.key, ChannelInfo(ch.key, ch.suffix, ch.schema_name))
    out.finished = walker.finished
    out.truncated_at = walker.truncated_at
    return out
