"""The mission report (services/executor/report.py) and ``asv executor report``
(services/executor/cli.py), from synthetic state folders built here: a walker driven on a
hand-made graph with a clock under test control, its events, samples and a known track.
Every figure is computed independently in the test (by hand or with mission.evaluate)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mission.evaluate import run_policy
from mission.graph import MissionGraph
from mission.pcctp import solve
from mission.policy import Policy, policy_document
from services.executor import samplelog, statefile
from services.executor.cli import main as cli_main
from services.executor.replan import handover, replan, replan_state
from services.executor.report import (
    EVENTS_FILE,
    REPORT_JSON,
    REPORT_MD,
    REPORT_PNG,
    ReportError,
    append_event,
    branch_cost,
    event_record,
    load_events,
    load_record,
    load_track,
    markdown,
    summarise,
    track_length_m,
    write_report,
)
from services.executor.walker import Event, Output, TriggerSampler, Walker

D = math.hypot(100.0, 100.0)
# dock 0 (0, 0), T1 1 (100, 0), T2 2 (100, 100). Deterministic 0–1, 1–2 (100 m) and 0–2 the
# long way round (400 m polyline by the north). Stochastic 0: pinch 0–2 straight (D), found
# blocked at a cost of 20 m; worth attempting (expected 380.7 m against 400 m without).
GRAPH: dict[str, Any] = {
    "name": "tiny",
    "n_nodes": 3,
    "start": 0,
    "targets": [1, 2],
    "xy": [[0.0, 0.0], [100.0, 0.0], [100.0, 100.0]],
    "edges": [
        {"u": 0, "v": 1, "length": 100.0},
        {"u": 1, "v": 2, "length": 100.0},
        {"u": 0, "v": 2, "length": 400.0, "path": [[0, 0], [0, 200], [100, 200], [100, 100]]},
    ],
    "stochastic_edges": [
        {"u": 0, "v": 2, "length": D, "p_block": 0.5, "kind": "pinch", "cost_blocked": 20.0}
    ],
    "nodes": [
        {"kind": "start", "name": "dock"},
        {"kind": "target", "name": "T1"},
        {"kind": "target", "name": "T2"},
    ],
}
LEG_S = 100.0  # every leg takes 100 clock seconds
PAUSE_S = 15.0
# A known track: out to T1 and T2, a short try of the pinch and back, home by T1.
TRACK = [
    (0.0, 0.0, 0.0),
    (10.0, 100.0, 0.0),
    (20.0, 100.0, 100.0),
    (25.0, 90.0, 90.0),
    (30.0, 100.0, 100.0),
    (40.0, 100.0, 0.0),
    (50.0, 0.0, 0.0),
]
TRACK_M = 100.0 + 100.0 + 2 * math.hypot(10.0, 10.0) + 100.0 + 100.0


def make_policy() -> Policy:
    g = MissionGraph.from_dict(GRAPH)
    pol = Policy.from_dict(policy_document(g, solve(g)))
    assert any(n["kind"] == "and" for n in pol.nodes.values())  # the pinch is attempted
    return pol


class Mission:
    """A state folder being written as an executor would: events, samples, state file."""

    def __init__(self, d: Path, pol: Policy, policy_name: str = "tiny.policy.json") -> None:
        self.d, self.pol = d, pol
        self.policy_path = d / policy_name
        if not self.policy_path.exists():
            pol.save(self.policy_path)
        self.log = samplelog.SampleLog(d / "samples.jsonl")
        self.w = Walker(pol)
        self.t = 0.0
        self.extra: dict[str, Any] = {"time_scale": 2.0}

    def record(self, out: list[Output]) -> None:
        g = self.pol.graph
        for o in out:
            if isinstance(o, Event):
                append_event(self.d / EVENTS_FILE, self.t, o.kind, o.text, o.data)
            if isinstance(o, TriggerSampler):
                name = g.nodes[o.target_id]["name"]
                rec = samplelog.SampleRecord(o.target_id, name, self.t, 46.9, 9.0, 1.5, 3.2)
                self.log.append(rec)

    def command(self, op: str, **data: Any) -> None:
        append_event(
            self.d / EVENTS_FILE,
            self.t,
            "command",
            f"operator: {op}",
            {"op": op, "ok": True, "error": None, **data},
        )

    def save(self) -> None:
        # the layout services/executor/node.py writes
        state = {
            "policy_path": str(self.policy_path),
            "walker": self.w.snapshot(self.t),
            "sample_log": "samples.jsonl",
            "saved_t": self.t,
            **self.extra,
        }
        statefile.save(self.d / "state.json", state, statefile.policy_hash(self.policy_path))

    def run(self, blocked_by_operator: bool = True) -> None:
        """The whole mission: samples at T1 and T2, a pause on the first leg, the pinch
        forced blocked by the operator (or timed out), two collisions, home."""
        w = self.w
        self.command("start")
        self.record(w.start(self.t))
        paused = False
        for _ in range(100):
            if w.phase in ("done", "aborted"):
                break
            if w.phase == "sampling":
                self.t += w.params.sample_hold_s
                self.record(w.tick(self.t))
                self.t += 1.0
                self.record(w.sample_done(self.t))
            elif w.phase == "attempting":
                self.t += 10.0
                if blocked_by_operator:
                    self.command("force", outcome="U")
                    self.record(w.force(self.t, "U"))
                else:
                    self.t += w.timer_left_s(self.t) + 1e-6
                    self.record(w.tick(self.t))
            else:
                if not paused:
                    paused = True
                    self.t += 50.0
                    self.command("pause")
                    self.record(w.pause(self.t))
                    self.t += PAUSE_S
                    self.command("resume")
                    self.record(w.resume(self.t))
                    self.t += LEG_S - 50.0
                    append_event(
                        self.d / EVENTS_FILE, self.t, "collision", "contact", {"collisions": 1}
                    )
                    append_event(
                        self.d / EVENTS_FILE, self.t, "collision", "contact", {"collisions": 2}
                    )
                else:
                    self.t += LEG_S
                self.record(w.arrived(self.t))
            self.save()
        assert w.phase == "done"
        self.save()


def write_track(d: Path, rows: list[tuple[float, float, float]] = TRACK) -> None:
    (d / "track.csv").write_text(
        "stamp,x,y\n" + "".join(f"{t},{x},{y}\n" for t, x, y in rows), encoding="utf-8"
    )


@pytest.fixture
def done_mission(tmp_path: Path) -> Mission:
    m = Mission(tmp_path, make_policy())
    m.run()
    write_track(tmp_path)
    return m


# --------------------------------------------------------------------------- the figures


def test_report_of_a_completed_mission(done_mission: Mission) -> None:
    m = done_mission
    out = write_report(m.d)
    assert set(out) == {"json", "md", "png"}
    r = json.loads((m.d / REPORT_JSON).read_text())
    g = m.pol.graph
    assert r["completed"] and r["status"] == "completed" and r["phase"] == "done"
    # targets: both reachable (0–1–2 is deterministic), both sampled once
    assert r["targets_reachable"] == [1, 2] and sorted(r["targets_sampled"]) == [1, 2]
    assert r["targets_pending"] == [] and r["targets_unreachable"] == []
    assert [s["target_id"] for s in r["samples"]] == r["targets_sampled"]
    # distance from the known track
    assert r["distance_source"] == "track" and r["distance_m"] == pytest.approx(TRACK_M)
    assert r["track_points"] == len(TRACK)
    # the policy's figures, computed independently
    assert r["expected_cost_m"] == pytest.approx(200.0 + 0.5 * D + 0.5 * (20.0 + 200.0))
    assert r["expected_cost_m"] == pytest.approx(m.pol.expected_cost)
    nodes = [m.pol.nodes[i] for i in sorted(m.pol.nodes)]
    ref = run_policy(g, nodes, m.pol.root, (False,))
    assert ref.ok and r["branch_cost_m"] == pytest.approx(ref.distance)
    assert r["branch_cost_m"] == pytest.approx(420.0)  # 20 m tried, then the 400 m tour
    assert r["branch_assumes_open"] == []
    # the optimum with the pinch blocked, by hand: dock–T1–T2–T1–dock
    assert r["optimum_m"] == pytest.approx(400.0)
    assert r["optimum_if_unknown_open_m"] == pytest.approx(400.0)
    assert r["distance_over_optimum"] == pytest.approx(TRACK_M / 400.0)
    assert r["distance_over_expected"] == pytest.approx(TRACK_M / m.pol.expected_cost)
    # edges, operator commands, collisions
    assert r["edges"] == {"0": "U"}
    (e0,) = r["edge_outcomes"]
    assert e0["outcome"] == "U" and e0["how"] == "forced" and e0["elapsed_s"] == 10.0
    assert r["interventions"] == 3  # pause, resume, force (start is not one)
    assert [o["op"] for o in r["operator_commands"]] == ["start", "pause", "resume", "force"]
    assert r["collisions"] == 2
    # durations: two samples of 30 s hold + 1 s confirmation, one pause, 10 s on the pinch
    dur = r["durations_s"]
    assert dur["sampling"] == pytest.approx(2 * 31.0)
    assert dur["paused"] == pytest.approx(PAUSE_S)
    assert dur["attempting"] == pytest.approx(10.0)
    assert dur["mission_s"] == pytest.approx(m.t)
    parts = sum(dur[k] for k in ("moving", "attempting", "sampling", "returning", "paused"))
    assert parts == pytest.approx(m.t)
    assert r["wall_s"] == pytest.approx(m.t / 2.0) and r["time_scale"] == 2.0
    assert r["started_stamp"] == 0.0 and r["ended_stamp"] == pytest.approx(m.t)
    assert r["warnings"] == [] and r["removed_edges"] == [] and r["replans"] == []
    assert [e["kind"] for e in r["events"]][:2] == ["command", "start"]
    # the Markdown and the picture
    md = (m.d / REPORT_MD).read_text()
    assert "**completed**" in md and "2 of 2 reachable targets sampled" in md
    assert f"{TRACK_M:,.0f}" in md and "| 0 | 0–2 | pinch | 0.50 | U | forced | 10 / " in md
    assert "pause" in md and "force" in md and f"![track over the graph]({REPORT_PNG})" in md
    png = (m.d / REPORT_PNG).read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_distance_from_the_state_or_unknown_and_the_timer_decision(tmp_path: Path) -> None:
    m = Mission(tmp_path, make_policy())
    m.extra["distance_m"] = 431.5
    m.run(blocked_by_operator=False)
    r = summarise(load_record(tmp_path))
    assert r["distance_source"] == "state" and r["distance_m"] == 431.5
    assert r["edge_outcomes"][0]["how"] == "timer" and r["interventions"] == 2
    limit = m.w.params.timer_limit_s(D)
    assert r["durations_s"]["attempting"] == pytest.approx(limit, abs=1e-3)
    del m.extra["distance_m"]
    m.save()
    r = summarise(load_record(tmp_path))
    assert r["distance_m"] is None and r["distance_source"] is None
    assert r["distance_over_expected"] is None
    assert "distance unknown" not in markdown(r)  # the table says "–"


def test_report_of_a_mission_in_progress_and_without_events(tmp_path: Path) -> None:
    m = Mission(tmp_path, make_policy())
    m.record(m.w.start(0.0))
    m.t = 40.0
    m.save()
    write_track(tmp_path, TRACK[:2])
    r = summarise(load_record(tmp_path))
    assert not r["completed"] and r["status"] == "in progress (phase moving)"
    assert r["targets_pending"] == [1, 2] and r["distance_m"] == pytest.approx(100.0)
    assert r["durations_s"]["mission_s"] == pytest.approx(40.0)  # to the snapshot's time
    # the policy's branch with the pinch untried counts it open
    assert r["branch_assumes_open"] == [0]
    assert r["optimum_if_unknown_open_m"] == pytest.approx(200.0 + D)
    (tmp_path / EVENTS_FILE).unlink()
    r = summarise(load_record(tmp_path))
    assert r["collisions"] is None and r["events"] == [] and r["durations_s"]["mission_s"] is None
    write_report(tmp_path)
    assert "collisions unknown" in (tmp_path / REPORT_MD).read_text()


def test_without_command_events_the_walker_events_count_as_interventions(
    done_mission: Mission,
) -> None:
    p = done_mission.d / EVENTS_FILE
    lines = [ln for ln in p.read_text().splitlines() if '"kind":"command"' not in ln]
    p.write_text("\n".join(lines) + "\n")
    r = summarise(load_record(done_mission.d))
    assert [o["op"] for o in r["operator_commands"]] == ["pause", "resume", "force"]
    assert r["interventions"] == 3


def test_report_of_a_replanned_mission(tmp_path: Path) -> None:
    pol = make_policy()
    m = Mission(tmp_path, pol)
    m.record(m.w.start(0.0))  # dock → T1 (over 0–1) first
    first = pol.nodes[pol.root]["action"]
    assert first["kind"] == "move" and first["to"] == 1
    m.t = 100.0
    m.record(m.w.arrived(m.t))
    m.t = 130.0
    m.record(m.w.tick(m.t))
    m.t = 131.0
    m.record(m.w.sample_done(m.t))
    # the next leg uses 1–2: found blocked, replan
    res = replan(pol, replan_state(m.w, (1, 2)), (1, 2), policy_path=m.policy_path)
    ev = res.event()
    append_event(tmp_path / EVENTS_FILE, m.t, ev.kind, ev.text, ev.data)
    m.w, out = handover(m.w, res.policy, m.t)
    m.record(out)
    m.policy_path, m.pol = res.path, res.policy
    m.extra["policy_original"] = "tiny.policy.json"
    m.save()
    rec = load_record(tmp_path)
    assert rec.original.expected_cost == pytest.approx(pol.expected_cost)
    r = summarise(rec)
    assert r["removed_edges"][0]["index"] == 1 and r["branch_cost_m"] is None
    assert r["replans"][0]["k"] == 1 and r["replans"][0]["edge"]["u"] == 1
    assert r["expected_cost_m"] == pytest.approx(pol.expected_cost)
    assert r["policy"].endswith("tiny.replan-1.policy.json")
    write_report(tmp_path)
    assert "## Replans" in (tmp_path / REPORT_MD).read_text()
    # Named by the mission's own (original) policy, as `asv mission run` does: the
    # walker's replan policy is read, not refused for its hash.
    by_original = summarise(load_record(tmp_path, tmp_path / "tiny.policy.json"))
    assert by_original["policy"].endswith("tiny.replan-1.policy.json")
    assert by_original["removed_edges"] == r["removed_edges"]
    other = Policy.load(tmp_path / "tiny.policy.json")
    other.solver["seconds"] += 1.0  # a different file: still refused for its hash
    other.save(tmp_path / "other.policy.json")
    with pytest.raises(ReportError, match="refusing"):
        load_record(tmp_path, tmp_path / "other.policy.json")
    assert (tmp_path / REPORT_PNG).read_bytes()[:4] == b"\x89PNG"


# --------------------------------------------------------------------------- refusals


def _corrupt(d: Path, what: str) -> str:
    """Spoil one input of a state folder; the words the refusal must contain."""
    if what == "state-json":
        (d / "state.json").write_text("{not json")
        return "corrupt executor state file"
    if what == "state-missing":
        (d / "state.json").unlink()
        return "no state.json"
    if what == "policy-changed":
        pol = Policy.load(d / "tiny.policy.json")
        pol.solver["seconds"] += 1.0  # still a valid policy (a changed cost would not save)
        pol.save(d / "tiny.policy.json")
        return "sha256"
    if what == "policy-missing":
        (d / "tiny.policy.json").unlink()
        return "cannot read"
    doc = json.loads((d / "state.json").read_text())
    if what == "snapshot-edges":
        doc["state"]["walker"]["edges"] = "AA"
        (d / "state.json").write_text(json.dumps(doc))
        return "edges 'AA'"
    if what == "snapshot-missing":
        del doc["state"]["walker"]
        (d / "state.json").write_text(json.dumps(doc))
        return "walker snapshot"
    if what == "events":
        lines = (d / EVENTS_FILE).read_text().splitlines()
        lines[1] = '{"stamp": 1, "kind": "x"}'
        (d / EVENTS_FILE).write_text("\n".join(lines) + "\n")
        return "events.jsonl:2: corrupt event record"
    if what == "track":
        (d / "track.csv").write_text("stamp,x,y\n0,0,0\n1,zz,0\n2,1,1\n")
        return "track.csv:3"
    if what == "track-header":
        (d / "track.csv").write_text("t,east,north\n0,0,0\n")
        return "lacks"
    if what == "samples":
        with (d / "samples.jsonl").open("a") as f:
            f.write("garbage\n")
        return "corrupt sample record"
    raise AssertionError(what)


@pytest.mark.parametrize(
    "what",
    [
        "state-json",
        "state-missing",
        "policy-changed",
        "policy-missing",
        "snapshot-edges",
        "snapshot-missing",
        "events",
        "track",
        "track-header",
        "samples",
    ],
)
def test_a_corrupt_state_folder_is_refused_with_the_reason(
    done_mission: Mission, what: str
) -> None:
    words = _corrupt(done_mission.d, what)
    with pytest.raises(ReportError, match=words):
        write_report(done_mission.d)
    assert not (done_mission.d / REPORT_JSON).exists()
    assert not (done_mission.d / REPORT_PNG).exists()


def test_not_a_folder_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ReportError, match="not a folder"):
        load_record(tmp_path / "nope")


def test_a_truncated_last_line_is_dropped(done_mission: Mission) -> None:
    d = done_mission.d
    n = len(load_events(d / EVENTS_FILE))
    with (d / EVENTS_FILE).open("a") as f:
        f.write('{"stamp": 9999, "kind": "do')
    with (d / "track.csv").open("a") as f:
        f.write("60,5")
    assert len(load_events(d / EVENTS_FILE)) == n
    assert len(load_track(d / "track.csv")) == len(TRACK)
    write_report(d)


def test_a_sample_log_that_disagrees_with_the_walker_is_a_warning(done_mission: Mission) -> None:
    d = done_mission.d
    (d / "samples.jsonl").write_text((d / "samples.jsonl").read_text().splitlines()[0] + "\n")
    r = summarise(load_record(d))
    assert len(r["warnings"]) == 1 and "sample log" in r["warnings"][0]


# --------------------------------------------------------------------------- events, track


def test_events_log_records(tmp_path: Path) -> None:
    p = tmp_path / "ev" / EVENTS_FILE
    append_event(p, 1.5, "x", "text", {"nan": float("nan"), "a": np.arange(2), "n": np.int64(3)})
    append_event(p, 2, "y", "")
    assert load_events(p) == [
        {"stamp": 1.5, "kind": "x", "text": "text", "data": {"nan": None, "a": [0, 1], "n": 3}},
        {"stamp": 2.0, "kind": "y", "text": "", "data": {}},
    ]
    assert load_events(tmp_path / "missing.jsonl") == []
    for bad in [(math.inf, "x", ""), (1.0, "", ""), (1.0, "x", 3), (True, "x", "")]:
        with pytest.raises(ValueError):
            event_record(*bad)  # type: ignore[arg-type]


def test_track_length() -> None:
    tr = np.array(TRACK, dtype=float)
    assert track_length_m(tr) == pytest.approx(TRACK_M)
    assert track_length_m(tr[:1]) == 0.0


def test_branch_cost_follows_the_letters() -> None:
    pol = make_policy()
    assert branch_cost(pol, "U")[0] == pytest.approx(420.0)
    cost, assumed = branch_cost(pol, "A")
    assert cost == pytest.approx(branch_cost(pol, "T")[0]) and assumed == [0]
    assert branch_cost(pol, "T")[0] == pytest.approx(200.0 + D)


# --------------------------------------------------------------------------- the command


def test_cli_renders_the_report_again(done_mission: Mission, capsys: Any) -> None:
    d = done_mission.d
    assert cli_main(["report", str(d)]) == 0
    line = capsys.readouterr().out
    assert line.startswith("completed: 2/2 targets sampled") and "report.png" in line
    assert (d / REPORT_JSON).exists() and (d / REPORT_MD).exists() and (d / REPORT_PNG).exists()
    (d / REPORT_PNG).unlink()
    assert cli_main(["report", str(d), "--no-png", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["completed"] is True
    assert not (d / REPORT_PNG).exists()
    # --policy: the policy found elsewhere (same bytes)
    moved = d / "elsewhere.policy.json"
    (d / "tiny.policy.json").rename(moved)
    assert cli_main(["report", str(d)]) == 2
    assert "refused" in capsys.readouterr().err
    assert cli_main(["report", str(d), "--policy", str(moved)]) == 0
    capsys.readouterr()
    assert cli_main([]) == 2
    assert "usage" in capsys.readouterr().err


def test_a_state_without_walker_key_is_read_as_a_snapshot(done_mission: Mission) -> None:
    d = done_mission.d
    doc = json.loads((d / "state.json").read_text())
    inner = {**doc["state"].pop("walker"), **doc["state"]}
    statefile.save(d / "state.json", inner, doc["policy_sha256"])
    assert summarise(load_record(d))["completed"]


def test_the_policy_key_may_be_a_relative_policy_path(done_mission: Mission) -> None:
    d = done_mission.d
    doc = json.loads((d / "state.json").read_text())
    del doc["state"]["policy_path"]
    doc["state"]["policy"] = "tiny.policy.json"  # relative to the state folder
    statefile.save(d / "state.json", doc["state"], doc["policy_sha256"])
    assert summarise(load_record(d))["policy"] == str(d / "tiny.policy.json")
    doc["state"]["sample_log"] = "../elsewhere.jsonl"
    statefile.save(d / "state.json", doc["state"], doc["policy_sha256"])
    with pytest.raises(ReportError, match="not a file name"):
        load_record(d)


def test_asv_mission_report_is_the_same_command(done_mission: Mission, capsys: Any) -> None:
    from asv_cli import main as asv_main

    def mission_main(argv: list[str]) -> int:  # `asv mission report ...`
        return asv_main(["mission", *argv])

    d = done_mission.d
    assert mission_main(["report", str(d), "--no-png", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["completed"] is True
    assert (d / REPORT_JSON).exists() and not (d / REPORT_PNG).exists()
    assert mission_main(["report", str(d / "missing")]) == 2
    assert "refused" in capsys.readouterr().err
