"""services.recorder.mcapfile: the recorder's MCAP files, written and read back strictly."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import jsonschema
import msgpack
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader

from common.messages import CameraImage, DepthImage, Health, OccupancyGrid, Odom
from services.recorder import mcapfile as mf

V = "heron"
NS = 1_000_000_000


def odom(i: int) -> Odom:
    return Odom(
        lat=47.0, lon=8.0, x=float(i), y=-1.0, yaw=0.1, v=1.5, omega=0.0, fix_ok=True, hdop=0.9,
        stamp=100.0 + i * 0.1,
    )  # fmt: skip


def camera(i: int) -> CameraImage:
    jpeg = bytes(np.random.default_rng(i).integers(0, 256, 3000, dtype=np.uint8))
    return CameraImage(
        jpeg=jpeg, width=64, height=48, fx=50.0, fy=50.0, cx=32.0, cy=24.0, baseline_m=0.12,
        stamp=100.0 + i * 0.2,
    )  # fmt: skip


def grid(i: int) -> OccupancyGrid:
    prob = np.full((20, 30), 128, np.uint8)
    prob[i % 20, :] = 255
    return OccupancyGrid(
        origin_x=-10.0, origin_y=-5.0, resolution=0.5, width=30, height=20, prob=prob,
        stamp=100.0 + i * 0.1,
    )  # fmt: skip


def depth(i: int) -> DepthImage:
    d = np.full((12, 16), 3.0, np.float16)
    d[0, 0] = np.nan
    return DepthImage(depth=d, stamp=100.0 + i)


def sample_messages(n: int = 60) -> list[tuple[str, bytes, int]]:
    """(key, payload, log_time_ns) in log-time order: several types plus an untyped key."""
    out: list[tuple[str, bytes, int]] = []
    for i in range(n):
        t = (100 + i) * NS // 10 * 10
        out.append((f"asv/{V}/nav/odom", odom(i).encode(), t))
        if i % 2 == 0:
            out.append((f"asv/{V}/camera/left", camera(i).encode(), t + 1))
            out.append((f"asv/{V}/map/occupancy", grid(i).encode(), t + 2))
        if i % 10 == 0:
            h = Health(status="ok", message="", loop_hz=1.0, counters={"a": i}, latency_ms=0.0)
            out.append((f"asv/{V}/health/mapper", h.encode(), t + 3))
            out.append((f"asv/{V}/camera/depth", depth(i).encode(), t + 4))
            out.append((f"asv/{V}/custom/thing", b"\x01not msgpack map", t + 5))
    return out


def write(path: Path, msgs: list[tuple[str, bytes, int]], chunk_bytes: int = 20_000) -> Path:
    with mf.McapLog(path, V, chunk_bytes=chunk_bytes, flush_s=3600.0) as log:
        for key, payload, t in msgs:
            log.write(key, payload, t)
    return path


def record_offsets(data: bytes) -> list[tuple[int, int, int]]:
    """(offset, opcode, length) of every record, framing parsed independently."""
    out, pos = [], 8
    while pos < len(data) - 8:
        opcode, length = struct.unpack_from("<BQ", data, pos)
        out.append((pos, opcode, length))
        pos += 9 + length
    return out


CHUNK = 0x06


@pytest.fixture
def msgs() -> list[tuple[str, bytes, int]]:
    return sample_messages()


@pytest.fixture
def log_file(tmp_path: Path, msgs: list[tuple[str, bytes, int]]) -> Path:
    return write(tmp_path / "lake.mcap", msgs)


# --- round trip -------------------------------------------------------------------------------


def test_round_trip_payloads_identical(log_file: Path, msgs: list) -> None:
    assert log_file.exists() and not log_file.with_name("lake.mcap.part").exists()
    recs = list(mf.iter_records(log_file))
    assert [(r.key, r.payload, r.log_time_ns) for r in recs] == msgs
    r0 = recs[0]
    assert (r0.vehicle, r0.suffix, r0.schema_name, r0.sequence) == (V, "nav/odom", "asv.Odom", 1)
    assert r0.publish_time_ns == round(odom(0).stamp * 1e9)
    untyped = [r for r in recs if r.suffix == "custom/thing"]
    assert untyped and all(r.schema_name == "" for r in untyped)
    assert all(r.publish_time_ns == r.log_time_ns for r in untyped)  # no stamp: log time
    seqs = [r.sequence for r in recs if r.suffix == "camera/left"]
    assert seqs == list(range(1, len(seqs) + 1))
    assert OccupancyGrid.decode(next(r for r in recs if r.suffix == "map/occupancy").payload)


def test_info_of_a_finished_file(log_file: Path, msgs: list) -> None:
    fi = mf.info(log_file)
    assert fi.finished and fi.truncated_at is None
    assert fi.messages == len(msgs)
    assert (fi.start_ns, fi.end_ns) == (msgs[0][2], msgs[-1][2])
    odom_ch = fi.channels[f"asv/{V}/nav/odom"]
    assert (odom_ch.suffix, odom_ch.schema_name, odom_ch.count) == ("nav/odom", "asv.Odom", 60)
    assert fi.channels[f"asv/{V}/custom/thing"].schema_name == ""


def test_the_mcap_library_reads_it_as_specified(log_file: Path, msgs: list) -> None:
    with log_file.open("rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        assert (header.profile, header.library) == ("", "asv-nav recorder")
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == len(msgs)
        assert len(summary.chunk_indexes) > 3  # small chunk_bytes: many chunks
        assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
        got = []
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            got.append((channel.topic, message.data, message.log_time))
            assert channel.message_encoding == "msgpack"
            vehicle, suffix = channel.topic.split("/", 2)[1:]
            assert channel.metadata == {"vehicle": V, "suffix": suffix, "schema_version": "1"}
            if suffix == "custom/thing":
                assert channel.schema_id == 0 and schema is None
                continue
            assert schema is not None and schema.encoding == "jsonschema"
            js = json.loads(schema.data)
            assert js["title"] == f"{schema.name} v1" and js["x-asv-schema-version"] == 1
            jsonschema.Draft202012Validator.check_schema(js)
            as_json = _jsonable(msgpack.unpackb(message.data))
            jsonschema.validate(as_json, js)
        assert got == msgs
        names = {s.name for s in summary.schemas.values()}
        assert names == {"asv.Odom", "asv.CameraImage", "asv.OccupancyGrid", "asv.Health",
                         "asv.DepthImage"}  # fmt: skip


def _jsonable(x: object) -> object:
    """msgpack value → JSON form (bin as text, as the schema's contentEncoding says)."""
    if isinstance(x, bytes):
        return x.hex()
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_jsonable(v) for v in x]
    return x


def test_every_message_type_has_a_valid_schema() -> None:
    from common.messages import MESSAGE_TYPES

    for cls in MESSAGE_TYPES:
        js = mf.json_schema(f"asv.{cls.__name__}")
        jsonschema.Draft202012Validator.check_schema(js)
        assert js["title"] == f"asv.{cls.__name__} v1"
    jsonschema.Draft202012Validator.check_schema(mf.json_schema("asv.FrameMeta"))


def test_frame_meta_drops_the_pixels_and_keeps_the_size() -> None:
    cam = camera(3).encode()
    meta = msgpack.unpackb(mf.frame_meta("camera/left", cam))
    assert "jpeg" not in meta and meta["bytes"] == len(cam)
    assert (meta["width"], meta["height"], meta["stamp"]) == (64, 48, camera(3).stamp)
    jsonschema.validate(meta, mf.json_schema("asv.FrameMeta"))
    d = depth(1).encode()
    dmeta = msgpack.unpackb(mf.frame_meta("camera/depth", d))
    assert "depth" not in dmeta and dmeta["shape"] == [12, 16] and dmeta["bytes"] == len(d)
    assert msgpack.unpackb(mf.frame_meta("camera/left", b"\xc1"))["bytes"] == 1
    assert mf.schema_name_for("camera/left/meta") == "asv.FrameMeta"
    assert mf.schema_name_for("camera/left") == "asv.CameraImage"
    assert mf.schema_name_for("nav/odom/meta") == ""


def test_bad_key_is_refused(tmp_path: Path) -> None:
    with mf.McapLog(tmp_path / "a.mcap", V) as log, pytest.raises(ValueError, match="asv/"):
        log.write("nav/odom", odom(0).encode(), 1)


# --- filters -----------------------------------------------------------------------------------


def test_key_filtering(log_file: Path, msgs: list) -> None:
    only = list(mf.iter_records(log_file, keys=["asv/*/nav/odom"]))
    assert only and {r.suffix for r in only} == {"nav/odom"}
    assert len(only) == sum(k.endswith("nav/odom") for k, _, _ in msgs)
    cams = list(mf.iter_records(log_file, keys=["**/camera/**"]))
    assert {r.suffix for r in cams} == {"camera/left", "camera/depth"}
    two = list(mf.iter_records(log_file, keys=[f"asv/{V}/health/*", "asv/other/**"]))
    assert {r.suffix for r in two} == {"health/mapper"}
    assert list(mf.iter_records(log_file, keys=["asv/other/**"])) == []
    with pytest.raises(ValueError, match="key expression"):
        list(mf.iter_records(log_file, keys=["a//b"]))


def test_time_window(log_file: Path, msgs: list) -> None:
    t0, t1 = msgs[10][2], msgs[40][2]
    got = list(mf.iter_records(log_file, start_ns=t0, end_ns=t1))
    assert [(k, t) for k, _, t in msgs if t0 <= t < t1] == [(r.key, r.log_time_ns) for r in got]


# --- malformed and cut files ---------------------------------------------------------------


def _strict_error(path: Path) -> mf.McapFormatError:
    with pytest.raises(mf.McapFormatError) as ei:
        list(mf.iter_records(path))
    with pytest.raises(mf.McapFormatError):
        mf.info(path)
    return ei.value


def test_empty_file_and_bad_magic(tmp_path: Path, log_file: Path) -> None:
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    e = _strict_error(empty)
    assert e.offset == 0 and "empty file" in str(e) and str(e).startswith("empty.mcap: ")
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"PK\x03\x04" + log_file.read_bytes()[4:])
    e = _strict_error(bad)
    assert e.offset == 0 and "bad magic at byte 0" in str(e)
    assert not e.truncated and e.path == str(bad)


def test_flipped_bytes_in_a_chunk(tmp_path: Path, log_file: Path) -> None:
    data = log_file.read_bytes()
    chunks = [(o, n) for o, op, n in record_offsets(data) if op == CHUNK]
    off, length = chunks[2]
    for where in (length // 2, length - 5):  # inside the compressed data, near its end
        b = bytearray(data)
        b[off + 9 + where] ^= 0xFF
        p = tmp_path / "flip.mcap"
        p.write_bytes(bytes(b))
        e = _strict_error(p)
        assert e.offset == off and f"chunk at byte {off}" in str(e), str(e)
        assert not e.truncated


def test_flipped_opcode_and_length(tmp_path: Path, log_file: Path) -> None:
    data = log_file.read_bytes()
    recs = record_offsets(data)
    off = recs[4][0]
    b = bytearray(data)
    b[off] = 0x7E  # no such opcode
    p = tmp_path / "op.mcap"
    p.write_bytes(bytes(b))
    e = _strict_error(p)
    assert e.offset == off and f"unknown record opcode 0x7e at byte {off}" in str(e)
    b = bytearray(data)
    struct.pack_into("<Q", b, off + 1, recs[4][2] - 3)  # shorter: the next "record" is garbage
    p.write_bytes(bytes(b))
    e = _strict_error(p)
    assert f"at byte {off}" in str(e) or f"at byte {off + 9 + recs[4][2] - 3}" in str(e)
    b = bytearray(data)
    struct.pack_into("<Q", b, off + 1, 10**9)  # past the end, in the middle of the file
    p.write_bytes(bytes(b))
    e = _strict_error(p)
    assert e.offset == off and f"truncated record at byte {off}" in str(e)
    assert f"length {10**9} past the end at {len(data)}" in str(e)


def test_truncated_at_several_offsets(tmp_path: Path, log_file: Path) -> None:
    data = log_file.read_bytes()
    recs = record_offsets(data)
    chunks = [(o, n) for o, op, n in recs if op == CHUNK]
    p = tmp_path / "cut.mcap"
    for off, length in (chunks[0], chunks[len(chunks) // 2], chunks[-1]):
        for cut in (off + 4, off + 9 + length // 3, off + 9 + length - 1):
            p.write_bytes(data[:cut])
            e = _strict_error(p)
            assert e.truncated and e.offset == off, (cut, str(e))
            assert f"at byte {off}" in str(e)
    p.write_bytes(data[:5])
    e = _strict_error(p)
    assert e.offset == 0 and e.truncated and "truncated magic" in str(e)
    p.write_bytes(data[:-3])  # inside the closing magic
    e = _strict_error(p)
    assert e.truncated and e.offset == len(data) - 8
    p.write_bytes(data + b"junk")
    assert _strict_error(p).offset == len(data)


def test_message_of_a_truncated_file_names_opcode_and_length(tmp_path: Path) -> None:
    p = write(tmp_path / "lake.mcap", sample_messages(10), chunk_bytes=10**6)
    data = p.read_bytes()
    off, _op, length = next(r for r in record_offsets(data) if r[1] == CHUNK)
    p.write_bytes(data[: off + 100])
    e = _strict_error(p)
    assert str(e) == (
        f"lake.mcap: truncated record at byte {off} (opcode 0x06, length {length} "
        f"past the end at {off + 100})"
    )


def test_unfinished_file_is_readable(tmp_path: Path, msgs: list) -> None:
    log = mf.McapLog(tmp_path / "run.mcap", V, chunk_bytes=20_000, flush_s=3600.0)
    for key, payload, t in msgs:
        log.write(key, payload, t)
    assert log.close(finish=False) == tmp_path / "run.mcap.part"
    part = tmp_path / "run.mcap.part"
    assert part.exists() and not (tmp_path / "run.mcap").exists()
    fi = mf.info(part)
    assert not fi.finished and fi.truncated_at is None and fi.messages == len(msgs)
    assert [r.payload for r in mf.iter_records(part)] == [m[1] for m in msgs]
    # the mcap library's own stream reader reads every message, then hits the missing footer
    seen = 0
    with part.open("rb") as f, pytest.raises(Exception):  # noqa: B017,PT011 - its EndOfFile
        for rec in StreamReader(f, validate_crcs=True).records:
            seen += type(rec).__name__ == "Message"
    assert seen == len(msgs)


def test_salvage_returns_only_complete_chunks(tmp_path: Path, log_file: Path, msgs: list) -> None:
    data = log_file.read_bytes()
    chunks = [(o, n) for o, op, n in record_offsets(data) if op == CHUNK]
    off, length = chunks[3]
    p = tmp_path / "cut.mcap.part"
    p.write_bytes(data[: off + 9 + length // 2])
    with pytest.raises(mf.McapFormatError, match=f"truncated record at byte {off}"):
        list(mf.iter_records(p))
    got = list(mf.iter_records(p, salvage=True))
    # what the complete chunks hold: the same file cut at the boundary reads without error
    q = tmp_path / "boundary.mcap.part"
    q.write_bytes(data[:off])
    whole = list(mf.iter_records(q))
    assert got == whole and 0 < len(got) < len(msgs)
    assert [r.payload for r in got] == [m[1] for m in msgs[: len(got)]]
    fi = mf.info(p, salvage=True)
    assert fi.truncated_at == off and not fi.finished and fi.messages == len(got)
    assert mf.info(q).truncated_at is None


def test_flush_s_closes_chunks_by_time(tmp_path: Path) -> None:
    log = mf.McapLog(tmp_path / "t.mcap", V, chunk_bytes=10**6, flush_s=0.5)
    log.write(f"asv/{V}/nav/odom", odom(0).encode(), 1)
    assert log.chunks == 0
    assert not log.maybe_flush(now_mono=log._last_flush + 0.1)
    assert log.maybe_flush(now_mono=log._last_flush + 0.6)
    assert log.chunks == 1
    assert not log.maybe_flush(now_mono=log._last_flush + 10)  # nothing pending
    log.close(finish=False)
    assert mf.info(tmp_path / "t.mcap.part").messages == 1


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(mf.McapFormatError, match="cannot open"):
        mf.info(tmp_path / "nope.mcap")
