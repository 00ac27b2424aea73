"""The campaign's results store (sim/campaign/results.py): records written as JSON lines
and read back, torn and malformed lines skipped and counted with their line numbers, a later
record of a mission replacing an earlier one, the ids a rerun skips, and the edge-decision
score. Every expected value is written out by hand here; the JSON lines of the reading tests
are built by the test, not by the code under test."""

from __future__ import annotations

import json
import math
from dataclasses import fields
from pathlib import Path
from typing import Any

import pytest

from sim.campaign.results import (
    RESULTS_FILE,
    MissionRecord,
    RecordError,
    ResultsLog,
    score_edges,
)

FIELDS = [
    "mission_id",
    "seed",
    "scenario_set",
    "status",
    "error",
    "completed",
    "targets_sampled",
    "targets_reachable",
    "collisions",
    "interventions",
    "intervention_reasons",
    "distance_m",
    "expected_cost_m",
    "optimum_m",
    "planner_infeasible_s",
    "edges",
    "edges_truth",
    "edge_decisions_correct",
    "edge_decisions_wrong",
    "success",
    "wall_s",
    "report_dir",
    "track_png",
    "stopped",
    "time_scale",
    "loop_overruns",
    "v",
]


def raw(mission_id: str = "m1", **over: Any) -> dict[str, Any]:
    """A record's JSON object, every field written out."""
    d: dict[str, Any] = {
        "mission_id": mission_id,
        "seed": 7,
        "scenario_set": "random",
        "status": "finished",
        "error": None,
        "completed": True,
        "targets_sampled": 3,
        "targets_reachable": 3,
        "collisions": 0,
        "interventions": 0,
        "intervention_reasons": [],
        "distance_m": 812.5,
        "expected_cost_m": 790.0,
        "optimum_m": 760.0,
        "planner_infeasible_s": 1.5,
        "edges": {"0": "T", "1": "A"},
        "edges_truth": {"0": "T", "1": "U"},
        "edge_decisions_correct": 1,
        "edge_decisions_wrong": 0,
        "success": True,
        "wall_s": 201.0,
        "report_dir": f"missions/{mission_id}",
        "track_png": f"missions/{mission_id}/report.png",
        "stopped": None,
        "time_scale": 2.0,
        "loop_overruns": {"sim": 0.01, "controller": 0.0},
        "v": 1,
    }
    d.update(over)
    return d


def record(mission_id: str = "m1", **over: Any) -> MissionRecord:
    return MissionRecord(**raw(mission_id, **over))


def write_lines(folder: Path, lines: list[str], end: str = "\n") -> Path:
    p = folder / RESULTS_FILE
    p.write_text("\n".join(lines) + end, encoding="utf-8")
    return p


def test_the_record_has_exactly_the_fields_of_the_contract() -> None:
    assert [f.name for f in fields(MissionRecord)] == FIELDS
    d = raw()
    del d["v"]
    assert MissionRecord(**d).v == 1
    # A line of an older writer, without "stopped" (and "v"), reads with stopped None.
    del d["stopped"]
    assert MissionRecord.from_dict(d).stopped is None
    verdict = MissionRecord.from_dict({**d, "stopped": "verdict: passed the rock garden"})
    assert verdict.stopped == "verdict: passed the rock garden"
    with pytest.raises(RecordError, match="stopped"):
        MissionRecord.from_dict({**d, "stopped": 3})
    # Nor "time_scale" and "loop_overruns" (before the machine's keeping up was recorded).
    del d["time_scale"], d["loop_overruns"]
    old = MissionRecord.from_dict(d)
    assert old.time_scale is None and old.loop_overruns is None
    for bad in ({"time_scale": 0}, {"time_scale": "2"}, {"time_scale": math.inf}):
        with pytest.raises(RecordError, match="time_scale"):
            MissionRecord.from_dict({**d, **bad})
    for bad_o in ({"sim": 1.5}, {"sim": -0.1}, {"sim": "x"}, ["sim"]):
        with pytest.raises(RecordError, match="loop_overruns"):
            MissionRecord.from_dict({**d, "loop_overruns": bad_o})
    assert MissionRecord.from_dict({**d, "loop_overruns": {"sim": 1}}).loop_overruns == {"sim": 1.0}


def test_append_writes_one_json_line_per_record_and_reads_them_back(tmp_path: Path) -> None:
    log = ResultsLog(tmp_path / "camp")  # the folder is created by the first append
    a = record("a")
    b = record("b", status="error", error="stack did not start", completed=False, success=False)
    log.append(a)
    log.append(b)
    text = (tmp_path / "camp" / RESULTS_FILE).read_text()
    assert text.endswith("\n") and text.count("\n") == 2
    first, second = (json.loads(x) for x in text.splitlines())
    assert first == raw("a")
    assert second["status"] == "error" and second["error"] == "stack did not start"
    assert log.records() == [a, b]
    assert log.skipped == []


def test_a_missing_file_is_no_records(tmp_path: Path) -> None:
    log = ResultsLog(tmp_path)
    assert log.records() == []
    assert log.finished_ids() == set()


def test_a_torn_last_line_is_skipped_and_counted(tmp_path: Path) -> None:
    whole = json.dumps(raw("c"))
    write_lines(tmp_path, [json.dumps(raw("a")), json.dumps(raw("b")), whole[:40]], end="")
    log = ResultsLog(tmp_path)
    assert [r.mission_id for r in log.records()] == ["a", "b"]
    assert len(log.skipped) == 1
    line, why = log.skipped[0]
    assert line == 3 and "torn" in why


def test_malformed_lines_are_skipped_with_their_line_numbers(tmp_path: Path) -> None:
    no_seed = raw("x")
    del no_seed["seed"]
    lines = [
        json.dumps(raw("a")),  # 1 good
        "not json at all",  # 2
        "[1, 2, 3]",  # 3 not an object
        json.dumps(no_seed),  # 4 missing field
        json.dumps(raw("y", collisions="two")),  # 5 wrong type
        json.dumps(raw("z", v=2)),  # 6 unknown schema version
        json.dumps(raw("w", edges={"0": "X"})),  # 7 bad letter
        json.dumps(raw("u", distance_m=None)),  # 8 not a number
        json.dumps(raw("t", status="error", error=None)),  # 9 error without its message
        json.dumps(raw("s", report_dir="/abs/path")),  # 10 absolute path
        "",  # 11 blank: ignored, not counted
        json.dumps(raw("b")),  # 12 good
    ]
    write_lines(tmp_path, lines)
    log = ResultsLog(tmp_path)
    assert [r.mission_id for r in log.records()] == ["a", "b"]
    assert [i for i, _ in log.skipped] == [2, 3, 4, 5, 6, 7, 8, 9, 10]
    reasons = dict(log.skipped)
    assert "seed" in reasons[4]
    assert "collisions" in reasons[5]
    assert "version" in reasons[6]
    assert "edges" in reasons[7]


def test_appending_after_a_torn_line_starts_a_new_line(tmp_path: Path) -> None:
    write_lines(tmp_path, [json.dumps(raw("a")), json.dumps(raw("b"))[:25]], end="")
    log = ResultsLog(tmp_path)
    log.append(record("c"))
    assert [r.mission_id for r in log.records()] == ["a", "c"]
    assert [i for i, _ in log.skipped] == [2]


def test_a_later_record_of_a_mission_replaces_the_earlier_one(tmp_path: Path) -> None:
    lines = [
        json.dumps(raw("a", status="error", error="worker killed", completed=False)),
        json.dumps(raw("b")),
        json.dumps(raw("a", distance_m=900)),
    ]
    write_lines(tmp_path, lines)
    recs = ResultsLog(tmp_path).records()
    assert [r.mission_id for r in recs] == ["a", "b"]
    assert recs[0].status == "finished" and recs[0].distance_m == 900.0
    assert isinstance(recs[0].distance_m, float)


def test_a_rerun_skips_finished_missions_and_retries_errored_ones(tmp_path: Path) -> None:
    err = {"status": "error", "error": "port clash", "completed": False, "success": False}
    lines = [
        json.dumps(raw("done")),
        json.dumps(raw("failed-once", **err)),
        json.dumps(raw("failed-then-done", **err)),
        json.dumps(raw("failed-then-done")),
        json.dumps(raw("unsuccessful", completed=False, success=False, collisions=3)),
        '{"mission_id": "cut',
    ]
    write_lines(tmp_path, lines, end="")
    ids = ResultsLog(tmp_path).finished_ids()
    # finished, even when it failed its scenario's rule: the outcome is known
    assert ids == {"done", "failed-then-done", "unsuccessful"}


def test_append_refuses_a_bad_record_and_writes_nothing(tmp_path: Path) -> None:
    log = ResultsLog(tmp_path)
    bad = [
        record("a", status="error", error=None),
        record("a", distance_m=math.nan),
        record("a", edges_truth={"0": "A"}),
        record("a", status="done"),
        record("a", error="finished with an error?"),
        record("a", targets_sampled=-1),
        record("a", completed=1),
    ]
    for r in bad:
        with pytest.raises(RecordError):
            log.append(r)
    assert not (tmp_path / RESULTS_FILE).exists()


def test_edge_scoring_counts_T_and_U_against_the_truth_and_never_A() -> None:
    decided = {"0": "T", "1": "U", "2": "A", "3": "T", "4": "U"}
    truth = {"0": "T", "1": "T", "2": "U", "3": "T", "4": "U", "5": "U"}
    assert score_edges(decided, truth) == (3, 1)  # 0, 3, 4 right; 1 wrong; 2 and 5 neither
    assert score_edges({}, truth) == (0, 0)
    assert score_edges({"0": "A", "1": "A"}, {"0": "T", "1": "U"}) == (0, 0)
    assert score_edges({0: "U"}, {"0": "T"}) == (0, 1)  # int and str ids are one edge


def test_edge_scoring_refuses_bad_letters_and_a_decision_without_truth() -> None:
    with pytest.raises(ValueError, match="no truth"):
        score_edges({"0": "T"}, {})
    with pytest.raises(ValueError):
        score_edges({"0": "open"}, {"0": "T"})
    with pytest.raises(ValueError):
        score_edges({"0": "T"}, {"0": "A"})
