"""The campaign report (sim/campaign/report.py) and ``asv campaign report DIR``: the
figures of a hand-made campaign of five finished missions and one error, checked against
values computed by hand (written out below); the files the report writes, the Markdown
naming every failure, the copied track pictures, and the CLI's refusals. The results file
is written by the test as JSON lines, not by the code under test."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from sim.campaign.report import (
    failure_reasons,
    keeping_up,
    main,
    markdown,
    regrets,
    summarize,
    write_report,
)
from sim.campaign.results import RESULTS_FILE, MissionRecord, score_edges

PNG = b"\x89PNG\r\n\x1a\n"


def raw(mission_id: str, scenario_set: str, **over: Any) -> dict[str, Any]:
    d: dict[str, Any] = {
        "mission_id": mission_id,
        "seed": 1,
        "scenario_set": scenario_set,
        "status": "finished",
        "error": None,
        "completed": True,
        "targets_sampled": 2,
        "targets_reachable": 2,
        "collisions": 0,
        "interventions": 0,
        "intervention_reasons": [],
        "distance_m": 1000.0,
        "expected_cost_m": 1000.0,
        "optimum_m": 1000.0,
        "planner_infeasible_s": 0.0,
        "edges": {},
        "edges_truth": {},
        "edge_decisions_correct": 0,
        "edge_decisions_wrong": 0,
        "success": True,
        "wall_s": 100.0,
        "report_dir": f"missions/{mission_id}",
        "track_png": None,
        "v": 1,
    }
    d.update(over)
    return d


# The hand-made campaign. Regret = distance / optimum - 1 of the completed ones:
#   A 0.10, B 0.30, C 0.25, E 0.10 (D did not complete; F errored).
CAMPAIGN = [
    raw("A", "random", seed=1, distance_m=1100.0, edge_decisions_correct=2,
        edges={"0": "T", "1": "U"}, edges_truth={"0": "T", "1": "U"}),
    raw("B", "random", seed=2, distance_m=1300.0, collisions=1, edge_decisions_correct=1,
        edge_decisions_wrong=1, edges={"0": "T", "1": "U"}, edges_truth={"0": "T", "1": "T"},
        track_png="missions/B/report.png"),
    raw("C", "rock-garden", seed=3, distance_m=500.0, optimum_m=400.0,
        edge_decisions_correct=1, edges={"0": "T"}, edges_truth={"0": "T"}),
    raw("D", "rock-garden", seed=4, completed=False, success=False, targets_sampled=0,
        distance_m=200.0, optimum_m=400.0, collisions=2, interventions=1,
        intervention_reasons=["stalled 120 s without progress"],
        edges={"0": "A"}, edges_truth={"0": "U"},
        track_png="missions/D/report.png"),  # the picture is missing on disk
    raw("E", "rock-garden", seed=5, distance_m=440.0, optimum_m=400.0, interventions=2,
        intervention_reasons=["operator command", "wall-clock cap"], edge_decisions_wrong=1,
        edges={"0": "U"}, edges_truth={"0": "T"}, track_png="missions/E/report.png"),
    raw("F", "random", seed=6, status="error", error="stack did not start", completed=False,
        success=False, distance_m=0.0, optimum_m=0.0, report_dir=""),
]  # fmt: skip
FAILURES = {"B", "D", "E", "F"}


def records() -> list[MissionRecord]:
    return [MissionRecord(**d) for d in CAMPAIGN]


@pytest.fixture()
def campaign(tmp_path: Path) -> Path:
    d = tmp_path / "camp"
    d.mkdir()
    (d / RESULTS_FILE).write_text("".join(json.dumps(x) + "\n" for x in CAMPAIGN))
    for mid in ("A", "B", "E"):
        (d / "missions" / mid).mkdir(parents=True)
        (d / "missions" / mid / "report.png").write_bytes(PNG + mid.encode())
        (d / "missions" / mid / "report.md").write_text(f"# mission {mid}\n")
    return d


def test_the_hand_made_edge_counts_agree_with_the_edges() -> None:
    for d in CAMPAIGN:
        counts = (d["edge_decisions_correct"], d["edge_decisions_wrong"])
        assert score_edges(d["edges"], d["edges_truth"]) == counts, d["mission_id"]


def test_the_bench_keys_match_the_hand_computed_figures() -> None:
    s = summarize(records())
    assert s["missions"] == 5  # F errored
    assert s["errors"] == 1
    assert s["completed_rate"] == pytest.approx(4 / 5)
    assert s["interventions_per_mission"] == pytest.approx(3 / 5)
    assert s["collisions"] == 3
    assert s["rock_garden_success"] == pytest.approx(2 / 3)  # C, E of C, D, E
    assert s["edge_decisions_correct_rate"] == pytest.approx(4 / 6)
    # regret of all four completed: 0.10 0.10 0.25 0.30 -> median 0.175; p90 at rank 2.7
    assert s["regret"]["median"] == pytest.approx(0.175)
    assert s["regret"]["p90"] == pytest.approx(0.25 + 0.7 * 0.05)
    assert s["regret"]["n"] == 4
    assert s["intervention_reasons"] == {
        "operator command": 1,
        "stalled 120 s without progress": 1,
        "wall-clock cap": 1,
    }
    assert s["paper"]["rock_garden_success"] == 0.70
    assert s["paper"]["interventions_per_mission"] == pytest.approx(2 / 7)


def test_keeping_up_names_the_missions_whose_busiest_loop_fell_behind() -> None:
    recs = [MissionRecord(**d) for d in CAMPAIGN]  # older records: not measured
    assert keeping_up(recs) == {"measured": 0, "time_scales": [], "behind": [], "worst": None}
    assert "## Keeping up" not in markdown(summarize(recs), [])
    recs += [
        MissionRecord(**raw("G", "log", time_scale=2.0,
                            loop_overruns={"sim": 0.003, "planner": 0.02})),
        MissionRecord(**raw("H", "log", time_scale=3.0,
                            loop_overruns={"sim": 0.18, "perception": 0.13})),
        MissionRecord(**raw("I", "log", time_scale=3.0, loop_overruns={"sim": 0.06})),
        MissionRecord(**raw("J", "log", status="error", error="x", time_scale=3.0,
                            loop_overruns={"sim": 0.9})),  # an error record: not counted
    ]  # fmt: skip
    k = keeping_up(recs)
    assert k == {
        "measured": 3,
        "time_scales": [2.0, 3.0],
        "behind": ["H", "I"],
        "worst": {"mission_id": "H", "service": "sim", "rate": 0.18},
    }
    text = markdown(summarize(recs), [])
    assert "## Keeping up" in text and "sim in `H`, 18.0 %" in text and "`H`, `I`" in text


def test_a_tour_home_with_targets_given_up_has_no_regret() -> None:
    """rock-garden-01019: completed, 0 of 2 targets, 168 m against a 490 m optimum (a
    regret of -0.66 that says nothing about the tour)."""
    given_up = raw("G", "rock-garden", seed=7, targets_sampled=0, distance_m=168.0,
                   optimum_m=490.0, success=False)  # fmt: skip
    whole = raw("H", "random", seed=8, distance_m=1100.0, optimum_m=1000.0)
    assert regrets([MissionRecord(**given_up), MissionRecord(**whole)]) == [pytest.approx(0.1)]
    s = summarize([MissionRecord(**d) for d in (*CAMPAIGN, given_up)])
    assert s["regret"]["n"] == 4


def test_the_per_set_figures_match_the_hand_computed_ones() -> None:
    sets = summarize(records())["scenario_sets"]
    assert list(sets) == ["random", "rock-garden"]
    r, g = sets["random"], sets["rock-garden"]
    assert (r["missions"], r["errors"], r["collisions"]) == (2, 1, 1)
    assert r["completed_rate"] == 1.0 and r["success_rate"] == 1.0
    assert r["interventions_per_mission"] == 0.0
    assert r["regret"]["median"] == pytest.approx(0.2)  # 0.10, 0.30
    assert r["regret"]["p90"] == pytest.approx(0.1 + 0.9 * 0.2)
    assert (g["missions"], g["errors"], g["collisions"]) == (3, 0, 2)
    assert g["completed_rate"] == pytest.approx(2 / 3)
    assert g["success_rate"] == pytest.approx(2 / 3)
    assert g["interventions_per_mission"] == pytest.approx(1.0)
    assert g["regret"]["median"] == pytest.approx(0.175)  # 0.25, 0.10
    assert g["regret"]["p90"] == pytest.approx(0.1 + 0.9 * 0.15)


def test_figures_without_data_are_none(tmp_path: Path) -> None:
    s = summarize([MissionRecord(**CAMPAIGN[-1])])  # one error only
    assert s["missions"] == 0 and s["errors"] == 1
    for k in (
        "completed_rate",
        "interventions_per_mission",
        "rock_garden_success",
        "edge_decisions_correct_rate",
    ):
        assert s[k] is None, k
    assert s["regret"] == {"median": None, "p90": None, "n": 0}
    out = write_report(tmp_path, [MissionRecord(**CAMPAIGN[-1])])  # empty plots still drawn
    assert all(out[k].is_file() for k in ("md", "summary", "success", "interventions", "regret"))
    assert "- `F` (random, seed 6): error: stack did not start" in out["md"].read_text()
    no_rock = summarize(records()[:2])
    assert no_rock["rock_garden_success"] is None
    assert no_rock["edge_decisions_correct_rate"] == pytest.approx(3 / 4)


def test_failures_are_every_error_incomplete_collision_intervention_or_rule() -> None:
    why = {r.mission_id: failure_reasons(r) for r in records()}
    assert {k for k, v in why.items() if v} == FAILURES
    assert why["F"] == ["error: stack did not start"]
    assert why["B"] == ["1 collision"]
    assert why["D"] == [
        "not completed (0/2 targets sampled)",
        "2 collisions",
        "1 intervention: stalled 120 s without progress",
        "the rock-garden success rule not met",
    ]
    assert why["E"] == ["2 interventions: operator command; wall-clock cap"]


def test_write_report_writes_every_file_and_names_every_failure(campaign: Path) -> None:
    out = write_report(campaign, records())
    rep = campaign / "report"
    for k, name in [
        ("md", "report.md"),
        ("summary", "summary.json"),
        ("success", "success.png"),
        ("interventions", "interventions.png"),
        ("regret", "regret.png"),
    ]:
        assert out[k] == rep / name and out[k].is_file(), k
    for k in ("success", "interventions", "regret"):
        assert out[k].read_bytes().startswith(PNG)
    summary = json.loads(out["summary"].read_text())
    assert summary["missions"] == 5 and summary["collisions"] == 3
    assert summary["rock_garden_success"] == pytest.approx(2 / 3)
    # the failures with a picture on disk have it copied byte for byte; D's is missing
    assert sorted(k for k in out if k.startswith("track:")) == ["track:B", "track:E"]
    assert (rep / "tracks" / "B.png").read_bytes() == PNG + b"B"
    assert (rep / "tracks" / "E.png").read_bytes() == PNG + b"E"
    assert not (rep / "tracks" / "A.png").exists()  # not a failure
    md = out["md"].read_text()
    failures = md.split("## Failures (4)")[1].split("## Plots")[0]
    for mid in FAILURES:
        assert f"- `{mid}`" in failures, mid
    assert "`A`" not in failures and "`C`" not in failures
    assert "[track](tracks/B.png)" in failures and "[track](tracks/E.png)" in failures
    assert "no track picture" in failures  # D
    assert "(../missions/B/report.md)" in failures
    assert "(../missions/D/report.md)" not in failures  # D has no mission report on disk
    assert "stalled 120 s without progress" in failures
    assert "stack did not start" in failures
    assert "| rock-garden | 3 | 0.67 | 0.67 | 1.00 | 2 |" in md
    assert "| random | 2 | 1.00 | 1.00 | 0.00 | 1 |" in md
    assert "7 of 10 (0.70)" in md and "2 in 7 runs" in md


def test_a_mission_no_longer_failing_loses_its_copied_picture(campaign: Path) -> None:
    write_report(campaign, records())
    assert (campaign / "report" / "tracks" / "B.png").exists()
    fixed = [
        MissionRecord(**{**d, "collisions": 0}) if d["mission_id"] == "B" else MissionRecord(**d)
        for d in CAMPAIGN
    ]
    write_report(campaign, fixed)
    assert not (campaign / "report" / "tracks" / "B.png").exists()
    assert (campaign / "report" / "tracks" / "E.png").exists()


def test_the_cli_writes_the_report_and_says_where(campaign: Path, capsys: Any) -> None:
    with (campaign / RESULTS_FILE).open("a") as f:
        f.write('{"mission_id": "G", "se')  # a torn last line
    assert main([str(campaign)]) == 0
    out, err = capsys.readouterr()
    assert str(campaign / "report" / "report.md") in out
    assert "4 failure(s)" in out
    assert "skipped 1 bad line" in err
    summary = json.loads((campaign / "report" / "summary.json").read_text())
    assert summary["results_lines_skipped"][0][0] == 7
    assert "line 7" in (campaign / "report" / "report.md").read_text()


def _refused(rc: int, capsys: Any, needle: str) -> None:
    assert rc == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert len(err.strip().splitlines()) == 1 and needle in err, err


def test_the_cli_refuses_a_missing_folder_or_results(tmp_path: Path, capsys: Any) -> None:
    assert main([]) == 2
    capsys.readouterr()
    _refused(main([str(tmp_path / "nope")]), capsys, "no such folder")
    (tmp_path / "file").write_text("x")
    _refused(main([str(tmp_path / "file")]), capsys, "not a folder")
    _refused(main([str(tmp_path)]), capsys, f"no {RESULTS_FILE}")
    (tmp_path / RESULTS_FILE).write_text('{"mission_id": "cut')
    _refused(main([str(tmp_path)]), capsys, "no mission record")
    assert not (tmp_path / "report").exists()


def test_explanations_are_printed_under_their_failures_and_counted(campaign: Path) -> None:
    (campaign / "explanations.toml").write_text(
        '[explanations]\nB = "the strait is 5 m wide"\nA = "not a failure: not listed"\n'
    )
    out = write_report(campaign, records())
    summary = json.loads(out["summary"].read_text())
    assert summary["failures"] == len(FAILURES) and summary["failures_explained"] == 1
    failures = out["md"].read_text().split("## Failures")[1].split("## Plots")[0]
    b = failures.split("- `B`")[1].split("\n- `")[0]
    assert "*Explained:* the strait is 5 m wide" in b
    assert "not a failure" not in failures
    rest = sorted(set(FAILURES) - {"B"})
    assert "not yet: " + ", ".join(f"`{m}`" for m in rest) in failures


@pytest.mark.parametrize(
    ("text", "needle"),
    [("[explanations\n", "not a TOML file"), ("explanations = 3\n", "must be a table"),
     ("[explanations]\nB = 3\n", "explanations.B must be a non-empty string")],
)  # fmt: skip
def test_a_malformed_explanations_file_is_refused(
    campaign: Path, capsys: Any, text: str, needle: str
) -> None:
    (campaign / "explanations.toml").write_text(text)
    _refused(main([str(campaign)]), capsys, needle)
    assert not (campaign / "report" / "report.md").exists()


def test_the_report_judges_success_by_the_current_rule_where_the_spec_is_kept(
    tmp_path: Path,
) -> None:
    """Campaign rock-garden-01007 was recorded a success by the first rule (home, but with
    1 of 3 targets: the garden's edge given up); the report applies the fixed rule."""
    gave_up = raw("rock-garden-01007", "rock-garden", targets_sampled=1, targets_reachable=3,
                  success=True)  # fmt: skip
    kept = raw("rock-garden-01008", "rock-garden", success=True)  # no spec kept: as recorded
    (tmp_path / RESULTS_FILE).write_text(json.dumps(gave_up) + "\n" + json.dumps(kept) + "\n")
    d = tmp_path / "missions" / "rock-garden-01007"
    d.mkdir(parents=True)
    for f in ("lake.graph.json", "mission.policy.json", "scenario.toml", "water.tif"):
        (d / f).write_text("x")
    spec = {"version": 1, "mission_id": "rock-garden-01007", "seed": 1007,
            "scenario_set": "rock-garden", "dir": str(d), "graph": "lake.graph.json",
            "policy": "mission.policy.json", "scenario": "scenario.toml", "raster": "water.tif",
            "expected_cost_m": 473.0, "optimum_m": 542.0, "truth": {}, "targets_reachable": 3,
            "lake_extent_m": 334.2, "obstacles": []}  # fmt: skip
    (d / "mission.json").write_text(json.dumps(spec))
    out = write_report(tmp_path, [MissionRecord(**gave_up), MissionRecord(**kept)])
    summary = json.loads(out["summary"].read_text())
    assert summary["rock_garden_success"] == pytest.approx(0.5)
    assert "- `rock-garden-01007`" in out["md"].read_text()  # listed as a failure now
