"""``services.recorder.summary``: counts, rates, gaps, events, samples and health degradations
of a log's records (issue 23: ``asv log summary``). Records are built here from real messages
encoded with the project's encoder; expected figures are worked out by hand from the
fixture's timeline."""

from __future__ import annotations

import json

import pytest

from common.messages import ExecutorEvent, Health, Message, Odom
from services.recorder.mcapfile import ChannelInfo, FileInfo, Record
from services.recorder.summary import format_markdown, format_text, summarise

T0 = 1_700_000_000 * 10**9  # ns
V = "v1"


def rec(
    suffix: str, t_s: float, msg: Message | None = None, payload: bytes | None = None
) -> Record:
    """A record of ``msg`` (stamp = its log time) on ``asv/v1/<suffix>`` at ``t_s`` s."""
    t = T0 + round(t_s * 1e9)
    if msg is not None:
        msg.stamp = t / 1e9
        payload = msg.encode()
        name = "asv.Health" if suffix.startswith("health/") else f"asv.{type(msg).__name__}"
    else:
        name = "asv.ExecutorEvent" if suffix == "executor/events" else ""
    assert payload is not None
    return Record(f"asv/{V}/{suffix}", suffix, V, t, t, payload, name, 0)


def odom(i: int) -> Odom:
    return Odom(
        lat=45.0, lon=-75.0, x=float(i), y=0.0, yaw=0.0, v=1.0, omega=0.0, fix_ok=True, hdop=0.8
    )


def health(status: str, message: str = "") -> Health:
    return Health(status=status, message=message, loop_hz=10.0, counters={}, latency_ms=1.0)


def event(kind: str, text: str, **data: object) -> ExecutorEvent:
    return ExecutorEvent(kind=kind, text=text, data=dict(data))


def timeline(with_logged: bool = True) -> list[Record]:
    """Odom at 10 Hz over 0..9.9 s with no fix between 4.0 and 6.0 s; planner health ok,
    degraded 3-4 s, ok, failed from 8 s; mapper degraded from its first message; the
    executor's events; one undecodable event payload."""
    out = [rec("nav/odom", i / 10, odom(i)) for i in range(100) if not 40 < i < 60]
    states = ["ok"] * 3 + ["degraded"] * 2 + ["ok"] * 3 + ["failed"] * 2
    msgs = {"degraded": "slow", "failed": "crashed", "ok": ""}
    out += [rec("health/planner", float(i), health(s, msgs[s])) for i, s in enumerate(states)]
    out += [rec("health/mapper", 0.5, health("degraded", "no sonar"))]
    out += [rec("health/mapper", 1.5, health("degraded", "no sonar"))]
    evs = [
        (1.0, event("start", "mission started")),
        (2.0, event("sampling", "holding at T3", target_id=3)),
        (2.5, event("sampler", "sampler triggered at T3", target_id=3)),
        (2.7, event("sampled", "sample taken at T3", target_id=3)),
        (9.5, event("done", "mission complete")),
    ]
    if with_logged:
        logged = event(
            "sample_logged",
            "sample of T3 logged",
            target_id=3,
            name="T3",
            lat=45.001,
            lon=-75.002,
            depth_m=4.2,
            distance_m=0.7,
        )
        evs.append((2.6, logged))
    out += [rec("executor/events", t, e) for t, e in evs]
    out.append(rec("executor/events", 3.0, payload=b"\xc1"))  # not msgpack
    return sorted(out, key=lambda r: r.log_time_ns)


def test_duration_counts_rates_and_gaps() -> None:
    s = summarise(timeline(), None)
    assert s.duration_s == pytest.approx(9.9)
    assert s.vehicle == V
    by = {t.key: t for t in s.topics}
    od = by[f"asv/{V}/nav/odom"]
    assert od.count == 81  # 0..40 and 60..99
    assert od.rate_hz == pytest.approx(80 / 9.9)
    assert od.largest_gap_s == pytest.approx(2.0)
    assert od.largest_gap_at_s == pytest.approx(4.0)
    assert od.median_interval_s == pytest.approx(0.1)
    assert od.gaps == 1
    pl = by[f"asv/{V}/health/planner"]
    assert (pl.count, pl.gaps) == (10, 0)
    assert pl.rate_hz == pytest.approx(1.0)
    ev = by[f"asv/{V}/executor/events"]
    assert (ev.count, ev.undecodable) == (7, 1)
    assert any("do not decode" in w for w in s.warnings)
    assert s.messages == 81 + 10 + 2 + 7


def test_events_and_samples() -> None:
    s = summarise(timeline(), None)
    assert [e["kind"] for e in s.events] == [
        "start",
        "sampling",
        "sampler",
        "sample_logged",
        "sampled",
        "done",
    ]
    assert s.events[0]["t"] == pytest.approx(1.0)
    assert s.events[0]["text"] == "mission started"
    (smp,) = s.samples
    assert smp["target_id"] == 3 and smp["name"] == "T3"
    assert (smp["lat"], smp["lon"], smp["depth_m"]) == (45.001, -75.002, 4.2)
    assert smp["t"] == pytest.approx(2.6)


def test_samples_fall_back_to_sampled_events_without_the_sample_log_record() -> None:
    s = summarise(timeline(with_logged=False), None)
    (smp,) = s.samples
    assert smp["target_id"] == 3 and smp["lat"] is None
    assert smp["t"] == pytest.approx(2.7)


def test_health_degradations_are_transitions_with_recovery() -> None:
    s = summarise(timeline(), None)
    got = [(d.service, d.t, d.status, d.message, d.recovered_t) for d in s.degradations]
    assert got == [
        ("mapper", pytest.approx(0.5), "degraded", "no sonar", None),
        ("planner", pytest.approx(3.0), "degraded", "slow", pytest.approx(5.0)),
        ("planner", pytest.approx(8.0), "failed", "crashed", None),
    ]


def test_file_state_from_the_file_info() -> None:
    recs = timeline()
    done = FileInfo(path="a.mcap", finished=True)
    assert summarise(recs, done).state == "finished"
    assert summarise(recs, FileInfo(path="a.mcap.part")).state == "unfinished"
    cut = FileInfo(path="a.mcap.part", truncated_at=12345)
    s = summarise(recs, cut, salvaged=True)
    assert (s.state, s.truncated_at) == ("salvaged", 12345)
    assert "12345" in format_text(s)


def test_a_declared_channel_without_messages_is_listed_with_count_zero() -> None:
    key = f"asv/{V}/sonar/depth"
    fi = FileInfo(
        path="a.mcap",
        finished=True,
        channels={key: ChannelInfo(key, "sonar/depth", "asv.SonarDepth", 0)},
    )
    s = summarise(timeline(), fi)
    t = next(t for t in s.topics if t.key == key)
    assert (t.count, t.rate_hz, t.largest_gap_s) == (0, None, None)


def test_json_and_text_renderings() -> None:
    s = summarise(timeline(), FileInfo(path="x.mcap", finished=True), path="x.mcap")
    d = json.loads(json.dumps(s.to_dict(), allow_nan=False))
    assert d["finished"] is True and d["state"] == "finished"
    assert d["duration_s"] == pytest.approx(9.9)
    odom_row = next(t for t in d["topics"] if t["key"].endswith("nav/odom"))
    assert odom_row["count"] == 81 and odom_row["gaps"] == 1
    assert [x["status"] for x in d["degradations"]] == ["degraded", "degraded", "failed"]
    text = format_text(s)
    assert "x.mcap: finished" in text
    line = next(x for x in text.splitlines() if x.startswith("nav/odom"))
    assert line.split()[1:3] == ["81", "8.1"] and line.split()[3] == "2.00"
    assert "planner failed: crashed (not recovered)" in text
    assert "T3 at 45.001000, -75.002000, depth 4.20 m" in text
    md = format_markdown(s)
    assert "| `nav/odom` | 81 | 8.1 | 2.00 |" in md


def test_empty_input() -> None:
    s = summarise([], FileInfo(path="e.mcap", finished=True))
    assert (s.messages, s.duration_s, s.topics, s.events) == (0, 0.0, [], [])
    assert "0 messages" in format_text(s)


def test_non_finite_sample_data_becomes_null_in_json() -> None:
    bad = event(
        "sample_logged",
        "s",
        target_id=1,
        name="T1",
        lat=45.0,
        lon=-75.0,
        depth_m=float("nan"),
        distance_m=float("inf"),
    )
    s = summarise([rec("executor/events", 0.0, bad)], None)
    d = json.loads(json.dumps(s.to_dict(), allow_nan=False))
    assert d["samples"][0]["depth_m"] is None and d["samples"][0]["distance_m"] is None
    assert "T1 at 45.000000, -75.000000" in format_text(s)


def test_times_are_written_as_minutes_and_seconds_without_a_sixtieth_second() -> None:
    from services.recorder.summary import _clock

    assert _clock(59.97) == "01:00.0"
    assert _clock(75.44) == "01:15.4"
    assert _clock(3661.04) == "1:01:01.0"
