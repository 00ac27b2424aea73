"""The mission's sample log (services/executor/samplelog.py): JSON lines, fsync per record,
refusal of corrupt lines by line number, a crash's truncated last line dropped, and no
target sampled twice, also across restarts."""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path

import pytest

from services.executor import samplelog
from services.executor.samplelog import (
    DuplicateSampleError,
    SampleLog,
    SampleLogError,
    SampleRecord,
    load,
)


def rec(target_id: int, depth: float | None = 2.5) -> SampleRecord:
    return SampleRecord(
        target_id=target_id,
        name=f"T{target_id}",
        stamp=100.0 + target_id,
        lat=43.5 + target_id * 1e-4,
        lon=-79.4,
        distance_m=1.25,
        depth_m=depth,
    )


def test_append_writes_one_json_line_per_record(tmp_path: Path) -> None:
    path = tmp_path / "run" / "samples.jsonl"
    log = SampleLog(path)
    assert not path.exists() and log.sampled_ids() == set()
    log.append(rec(3))
    log.append(rec(5, depth=None))
    lines = path.read_text().splitlines()
    assert len(lines) == 2
    first, second = (json.loads(x) for x in lines)
    assert first == {
        "v": 1,
        "target_id": 3,
        "name": "T3",
        "stamp": 103.0,
        "lat": 43.5003,
        "lon": -79.4,
        "distance_m": 1.25,
        "depth_m": 2.5,
    }
    assert second["depth_m"] is None and second["target_id"] == 5
    assert log.sampled_ids() == {3, 5} and 3 in log and 4 not in log
    assert load(path) == [rec(3), rec(5, depth=None)]


def test_append_fsyncs_each_record(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    synced: list[int] = []
    real = os.fsync
    monkeypatch.setattr(samplelog.os, "fsync", lambda fd: (synced.append(fd), real(fd)))
    log = SampleLog(tmp_path / "s.jsonl")
    log.append(rec(1))
    n1 = len(synced)
    log.append(rec(2))
    assert n1 >= 1 and len(synced) > n1  # the file (and, on creation, its folder)


def test_a_target_is_never_sampled_twice(tmp_path: Path) -> None:
    path = tmp_path / "s.jsonl"
    log = SampleLog(path)
    log.append(rec(7))
    size = path.stat().st_size
    with pytest.raises(DuplicateSampleError, match="target 7"):
        log.append(rec(7, depth=1.0))
    assert path.stat().st_size == size  # nothing written


def test_never_sampled_twice_across_restarts(tmp_path: Path) -> None:
    path = tmp_path / "s.jsonl"
    SampleLog(path).append(rec(1))
    SampleLog(path).append(rec(2))
    again = SampleLog(path)  # a restarted executor
    assert again.sampled_ids() == {1, 2}
    with pytest.raises(DuplicateSampleError):
        again.append(rec(1))
    assert [r.target_id for r in load(path)] == [1, 2]


def test_load_of_a_missing_log_is_empty(tmp_path: Path) -> None:
    assert load(tmp_path / "none.jsonl") == []


@pytest.mark.parametrize(
    "bad",
    [
        "not json",
        "",
        "[1, 2]",
        '{"v": 2, "target_id": 9}',
        '{"v": 1, "target_id": 9, "name": "x", "stamp": 1, "lat": 0, "lon": 0, "distance_m": 1}',
        '{"v": 1, "target_id": -1, "name": "x", "stamp": 1, "lat": 0, "lon": 0, '
        '"distance_m": 1, "depth_m": null}',
        '{"v": 1, "target_id": 9, "name": "x", "stamp": 1, "lat": 95, "lon": 0, '
        '"distance_m": 1, "depth_m": null}',
        '{"v": 1, "target_id": 9, "name": "x", "stamp": 1, "lat": 0, "lon": 0, '
        '"distance_m": 1, "depth_m": NaN}',
        '{"v": 1, "target_id": 9, "name": "x", "stamp": 1, "lat": 0, "lon": 0, '
        '"distance_m": 1, "depth_m": null, "extra": 1}',
    ],
)
def test_corrupt_line_is_refused_naming_its_number(tmp_path: Path, bad: str) -> None:
    path = tmp_path / "s.jsonl"
    log = SampleLog(path)
    log.append(rec(1))
    log.append(rec(2))
    with path.open("a") as f:
        f.write(bad + "\n")
    with path.open("a") as f:
        f.write(json.dumps(rec(4).to_dict()) + "\n")
    with pytest.raises(SampleLogError, match=r"s\.jsonl:3: corrupt"):
        load(path)
    with pytest.raises(SampleLogError, match=r":3:"):
        SampleLog(path)


def test_a_duplicate_in_the_file_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "s.jsonl"
    line = json.dumps(rec(1).to_dict())
    path.write_text(line + "\n" + json.dumps(rec(2).to_dict()) + "\n" + line + "\n")
    with pytest.raises(SampleLogError, match=r":3: target 1 was already sampled on line 1"):
        load(path)


def test_truncated_last_line_is_dropped_with_a_warning(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    path = tmp_path / "s.jsonl"
    log = SampleLog(path)
    log.append(rec(1))
    log.append(rec(2))
    whole = path.read_bytes()
    partial = (json.dumps(rec(3).to_dict()) + "\n").encode()[:25]  # a crash mid-write
    path.write_bytes(whole + partial)
    with caplog.at_level(logging.WARNING, logger="asv.executor"):
        records = load(path)
    assert [r.target_id for r in records] == [1, 2]
    assert any("truncated last line 3" in m for m in caplog.messages)
    assert path.read_bytes() == whole + partial  # load is read-only
    # reopening for appends cuts the partial line off; target 3 can then be sampled
    again = SampleLog(path)
    assert path.read_bytes() == whole
    again.append(rec(3))
    assert [r.target_id for r in load(path)] == [1, 2, 3]


def test_complete_last_line_without_newline_is_kept(tmp_path: Path) -> None:
    path = tmp_path / "s.jsonl"
    path.write_text(json.dumps(rec(1).to_dict()) + "\n" + json.dumps(rec(2).to_dict()))
    assert [r.target_id for r in load(path)] == [1, 2]
    log = SampleLog(path)
    log.append(rec(3))
    assert [r.target_id for r in load(path)] == [1, 2, 3]


def test_a_corrupt_line_that_is_not_the_last_is_fatal_even_if_truncated(tmp_path: Path) -> None:
    path = tmp_path / "s.jsonl"
    good = json.dumps(rec(2).to_dict())
    path.write_text(good[:20] + "\n" + json.dumps(rec(3).to_dict()) + "\n")
    with pytest.raises(SampleLogError, match=":1:"):
        load(path)


@pytest.mark.parametrize(
    "kw",
    [
        {"target_id": -1},
        {"target_id": True},
        {"lat": 91.0},
        {"lon": float("nan")},
        {"distance_m": -0.1},
        {"depth_m": float("inf")},
        {"stamp": float("nan")},
    ],
)
def test_record_validation(kw: dict) -> None:
    base = {
        "target_id": 1,
        "name": "T1",
        "stamp": 1.0,
        "lat": 0.0,
        "lon": 0.0,
        "distance_m": 0.0,
        "depth_m": None,
    }
    with pytest.raises(ValueError):
        SampleRecord(**(base | kw))
