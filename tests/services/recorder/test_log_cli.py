"""``asv log summary|track|export`` (issue 23), called through ``services.recorder.cli.main``:
outputs on good logs (finished, unfinished, salvaged) and, on bad input (a missing, malformed
or cut-short log, an unknown output extension, a bad policy, a log without odometry), one
stderr line naming the problem (the byte offset for a bad file), exit 2 and nothing written
(house style: tests/test_bad_input_cli.py)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import gpxpy
import pytest
from mcap.reader import make_reader

from common.messages import ExecutorEvent, Health, Odom, SonarDepth
from services.recorder.cli import main
from services.recorder.mcapfile import McapFormatError, McapLog, iter_records

T0 = 1_700_000_000.0
V = "cli"


def write_log(path: Path, finish: bool = True, odom: bool = True, n: int = 60) -> Path:
    """``n`` odom fixes at 10 Hz, health at 1 Hz (degraded at 2 s), a start and done event;
    small chunks so that a cut lands inside one."""
    log = McapLog(path, V, chunk_bytes=600)
    for i in range(n):
        t = T0 + i / 10
        if odom:
            o = Odom(
                lat=45.0 + i * 1e-5,
                lon=-75.0,
                x=0.0,
                y=i * 1.11,
                yaw=math.pi / 2,
                v=1.0,
                omega=0.0,
                fix_ok=True,
                hdop=0.9,
                stamp=t,
            )
            log.write(f"asv/{V}/nav/odom", o.encode(), round(t * 1e9))
        else:
            d = SonarDepth(depth_m=2.0, confidence=80, stamp=t)
            log.write(f"asv/{V}/sonar/depth", d.encode(), round(t * 1e9))
        if i % 10 == 0:
            st = "degraded" if i == 20 else "ok"
            h = Health(
                status=st,
                message="late" if st != "ok" else "",
                loop_hz=1.0,
                counters={},
                latency_ms=1.0,
                stamp=t,
            )
            log.write(f"asv/{V}/health/mapper", h.encode(), round(t * 1e9))
        if i in (5, n - 5):
            kind = "start" if i == 5 else "done"
            e = ExecutorEvent(kind=kind, text=f"mission {kind}", data={}, stamp=t)
            log.write(f"asv/{V}/executor/events", e.encode(), round(t * 1e9))
    return log.close(finish=finish)


def cut(src: Path, dst: Path) -> tuple[Path, int]:
    """``src`` cut in the middle of a chunk (a killed writer), and the offset the reader
    names for it."""
    data = src.read_bytes()
    dst.write_bytes(data[: len(data) // 2])
    with pytest.raises(McapFormatError) as e:
        list(iter_records(dst))
    return dst, e.value.offset


def refused(rc: int, capsys: Any, *needles: str) -> str:
    """The one stderr line of a refused command (exit 2, no traceback), holding ``needles``."""
    out, err = capsys.readouterr()
    assert rc == 2, (rc, out, err)
    lines = [x for x in err.splitlines() if x.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def files(d: Path) -> set[str]:
    return {p.name for p in d.iterdir()}


@pytest.fixture
def log(tmp_path: Path) -> Path:
    return write_log(tmp_path / "run.mcap")


# --------------------------------------------------------------------------- summary


def test_summary_text_and_json(log: Path, capsys: Any) -> None:
    assert main(["summary", str(log)]) == 0
    out = capsys.readouterr().out
    assert "finished" in out.splitlines()[0]
    row = next(x for x in out.splitlines() if x.startswith("nav/odom"))
    assert row.split()[1:3] == ["60", "10.0"]
    assert "mapper degraded: late" in out and "start: mission start" in out
    assert main(["summary", str(log), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["finished"] is True and d["duration_s"] == pytest.approx(5.9)
    counts = {t["key"]: t["count"] for t in d["topics"]}
    assert counts == {
        f"asv/{V}/nav/odom": 60,
        f"asv/{V}/health/mapper": 6,
        f"asv/{V}/executor/events": 2,
    }
    assert [x["kind"] for x in d["events"]] == ["start", "done"]
    (deg,) = d["degradations"]
    assert deg["service"] == "mapper" and deg["t"] == pytest.approx(2.0)
    assert deg["recovered_t"] == pytest.approx(3.0)
    assert main(["summary", str(log), "--markdown"]) == 0
    assert capsys.readouterr().out.startswith("# Log summary")


def test_an_unfinished_file_reads_as_unfinished(tmp_path: Path, capsys: Any) -> None:
    part = write_log(tmp_path / "run.mcap", finish=False)
    assert part.name.endswith(".part")
    assert main(["summary", str(part), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["state"] == "unfinished" and d["finished"] is False
    assert d["messages"] > 0


def test_a_cut_file_is_refused_naming_the_offset_and_salvaged_on_request(
    log: Path, tmp_path: Path, capsys: Any
) -> None:
    bad, offset = cut(log, tmp_path / "cut.mcap.part")
    line = refused(main(["summary", str(bad)]), capsys, "asv log summary: refused:", str(offset))
    assert "--salvage" in line
    assert main(["summary", str(bad), "--salvage", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["state"] == "salvaged" and d["truncated_at"] is not None
    assert 0 < d["messages"] < 60 + 6 + 2


@pytest.mark.parametrize("data", [b"", b"not an mcap file at all", b"\x89MCAP0\r\n" + b"\xff" * 40])
def test_a_malformed_file_is_refused_naming_the_offset(
    tmp_path: Path, capsys: Any, data: bytes
) -> None:
    p = tmp_path / "bad.mcap"
    p.write_bytes(data)
    with pytest.raises(McapFormatError) as e:
        list(iter_records(p))
    refused(main(["summary", str(p)]), capsys, "bad.mcap", str(e.value.offset))


def test_a_missing_file_is_refused(tmp_path: Path, capsys: Any) -> None:
    refused(main(["summary", str(tmp_path / "nope.mcap")]), capsys, "no such file")
    refused(main(["summary", str(tmp_path)]), capsys, "not a regular file")


def test_no_arguments_print_usage_and_exit_2(capsys: Any) -> None:
    assert main([]) == 2
    assert "usage: asv log" in capsys.readouterr().err


# --------------------------------------------------------------------------- track


def test_track_writes_gpx_geojson_and_png(log: Path, tmp_path: Path, capsys: Any) -> None:
    out = tmp_path / "out"
    for ext in ("gpx", "geojson", "png"):
        assert main(["track", str(log), "-o", str(out / f"track.{ext}")]) == 0, capsys.readouterr()
    assert files(out) == {"track.gpx", "track.geojson", "track.png"}  # no temporary left
    g = gpxpy.parse((out / "track.gpx").read_text())
    pts = g.tracks[0].segments[0].points
    assert len(pts) == 60 and pts[7].latitude == pytest.approx(45.0 + 7e-5)
    gj = json.loads((out / "track.geojson").read_text())
    assert gj["features"][0]["geometry"]["coordinates"][7] == pytest.approx([-75.0, 45.00007])
    assert (out / "track.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "60 fixes" in capsys.readouterr().out


def test_track_refuses_an_unknown_extension_before_reading(tmp_path: Path, capsys: Any) -> None:
    out = tmp_path / "out"
    out.mkdir()
    line = refused(
        main(["track", str(tmp_path / "missing.mcap"), "-o", str(out / "t.kml")]),
        capsys,
        "'.kml'",
        ".gpx",
        ".geojson",
        ".png",
    )
    assert "unknown extension" in line
    assert files(out) == set()


@pytest.mark.parametrize("ext", ["gpx", "geojson"])
def test_track_of_a_cut_file_writes_nothing(
    log: Path, tmp_path: Path, capsys: Any, ext: str
) -> None:
    bad, offset = cut(log, tmp_path / "cut.mcap")
    out = tmp_path / "out"
    out.mkdir()
    refused(main(["track", str(bad), "-o", str(out / f"t.{ext}")]), capsys, str(offset))
    assert files(out) == set()
    assert main(["track", str(bad), "--salvage", "-o", str(out / f"t.{ext}")]) == 0
    assert files(out) == {f"t.{ext}"}


def test_track_without_odometry_or_with_a_bad_policy_is_refused(
    tmp_path: Path, capsys: Any
) -> None:
    quiet = write_log(tmp_path / "quiet.mcap", odom=False)
    out = tmp_path / "out"
    out.mkdir()
    refused(main(["track", str(quiet), "-o", str(out / "t.gpx")]), capsys, "no nav/odom")
    log = write_log(tmp_path / "run.mcap")
    pol = tmp_path / "p.json"
    pol.write_text("{not json")
    refused(
        main(["track", str(log), "-o", str(out / "t.gpx"), "--policy", str(pol)]),
        capsys,
        "--policy",
        "not readable JSON",
    )
    pol.write_text(json.dumps({"graph": {"targets": "all"}}))
    refused(
        main(["track", str(log), "-o", str(out / "t.gpx"), "--policy", str(pol)]),
        capsys,
        "not a policy or mission graph",
    )
    refused(
        main(["track", str(log), "-o", str(out / "t.gpx"), "--tiles", str(pol)]),
        capsys,
        "--tiles is only for a .png",
    )
    refused(
        main(["track", str(log), "-o", str(out / "t.png"), "--tiles", str(pol)]), capsys, "--tiles"
    )
    assert files(out) == set()


# --------------------------------------------------------------------------- export


def test_export_foxglove(log: Path, tmp_path: Path, capsys: Any) -> None:
    out = tmp_path / "fox.mcap"
    assert main(["export", str(log), "--foxglove", "-o", str(out)]) == 0
    assert "Foxglove messages" in capsys.readouterr().out
    with out.open("rb") as f:
        r = make_reader(f)
        topics = {}
        for schema, channel, _m in r.iter_messages():
            topics[channel.topic] = schema.name
        summary = r.get_summary()
    assert topics == {
        f"asv/{V}/nav/odom": "foxglove.LocationFix",
        f"asv/{V}/tf": "foxglove.FrameTransform",
        f"asv/{V}/health/mapper": "foxglove.Log",
        f"asv/{V}/executor/events": "foxglove.Log",
    }
    assert summary is not None and summary.statistics.message_count == 60 + 60 + 3 + 2
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}


def test_export_refuses_bad_input_and_writes_nothing(
    log: Path, tmp_path: Path, capsys: Any
) -> None:
    out = tmp_path / "out"
    out.mkdir()
    refused(
        main(["export", str(log), "--foxglove", "-o", str(out / "f.json")]),
        capsys,
        "'.json'",
        ".mcap",
    )
    bad, offset = cut(log, tmp_path / "cut.mcap")
    refused(
        main(["export", str(bad), "--foxglove", "-o", str(out / "f.mcap")]), capsys, str(offset)
    )
    refused(main(["export", str(log), "--foxglove", "-o", str(log)]), capsys, "input file")
    assert files(out) == set()
    assert log.stat().st_size > 0 and list(iter_records(log))
