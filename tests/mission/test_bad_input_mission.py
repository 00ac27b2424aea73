"""Issue 22, "Bad input: one line, exit 2, nothing written", for ``asv mission ...``.

Each refusal is checked as a user meets it: exit code 2, one non-empty line on stderr
naming the problem, no traceback, and the folder holding the inputs and outputs exactly
as it was (no output file, no empty output folder). Then the library refusals behind
them: the shared JSON loader (``mission.inputs``), the policy's agreement with its graph
(``mission.policy``), the graph builder's settings (``LakeGraphConfig``).
"""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import pytest
from support.helpers import run_asv

from mission.graph import GraphError, MissionGraph
from mission.inputs import MAX_JSON_DEPTH, InputError, check_output_dir, check_seconds, parse_json
from mission.lakegraph import LakeGraphConfig
from mission.pcctp import MissionState, SolverConfig, solve
from mission.policy import Policy, PolicyError, policy_document

ROOT = Path(__file__).resolve().parents[2]
QUICK = ROOT / "mission" / "examples" / "lake" / "quick.graph.json"
LAKE = ROOT / "mission" / "examples" / "lake.graph.json"
DEEP = 100_000


def snapshot(folder: Path) -> dict[str, bytes | None]:
    """Every path under ``folder`` with its bytes (``None`` for a folder)."""
    return {
        str(p.relative_to(folder)): None if p.is_dir() else p.read_bytes()
        for p in sorted(folder.rglob("*"))
    }


def assert_refused(folder: Path, *args: str, needle: str) -> str:
    """Run ``asv ARGS``: exit 2, one stderr line holding ``needle``, ``folder`` untouched."""
    before = snapshot(folder)
    r = run_asv(*args)
    lines = r.stderr.splitlines()
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert len(lines) == 1 and lines[0].strip(), r.stderr
    assert "Traceback" not in r.stderr + r.stdout
    assert needle in lines[0], lines[0]
    assert snapshot(folder) == before, "something was written"
    return lines[0]


def lake_policy() -> dict[str, Any]:
    """The policy document ``asv mission solve`` writes for the example lake."""
    g = MissionGraph.load(LAKE)
    return policy_document(g, solve(g))


def deep_json(depth: int = DEEP) -> str:
    return '{"a": ' * depth + "1" + "}" * depth


# --------------------------------------------------------------------------- 1. -o a folder


@pytest.mark.parametrize("cmd", ["solve", "show"])
def test_output_that_is_a_folder_is_refused(tmp_path: Path, cmd: str) -> None:
    (tmp_path / "out").mkdir()
    line = assert_refused(
        tmp_path, "mission", cmd, str(QUICK), "-o", str(tmp_path / "out"), needle="-o"
    )
    assert "folder" in line


@pytest.mark.parametrize("cmd", ["solve", "show"])
def test_output_under_a_file_is_refused(tmp_path: Path, cmd: str) -> None:
    (tmp_path / "a_file").write_text("x")
    out = tmp_path / "a_file" / "sub" / "out.json"
    line = assert_refused(tmp_path, "mission", cmd, str(QUICK), "-o", str(out), needle="-o")
    assert "a_file is not a folder" in line


# --------------------------------------------------------------------------- 2. synth


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--size", "7"], "--size 7"),
        (["--size", "121"], "--size 121"),
        (["--dates", "1"], "--dates 1"),
        (["--seed", "-1"], "--seed -1"),
    ],
)
def test_synth_refuses_bad_arguments_before_creating_the_folder(
    tmp_path: Path, args: list[str], needle: str
) -> None:
    out = tmp_path / "lake"
    assert_refused(tmp_path, "mission", "synth", *args, "-o", str(out), needle=needle)
    assert not out.exists()


def test_synth_refuses_an_existing_file_as_output(tmp_path: Path) -> None:
    (tmp_path / "lake").write_text("not a folder")
    line = assert_refused(tmp_path, "mission", "synth", "-o", str(tmp_path / "lake"), needle="-o")
    assert "not a folder" in line


def test_check_output_dir_accepts_a_new_or_existing_folder(tmp_path: Path) -> None:
    assert check_output_dir(tmp_path) == tmp_path
    assert check_output_dir(tmp_path / "new" / "deeper") == tmp_path / "new" / "deeper"
    assert not (tmp_path / "new").exists()  # checking creates nothing


# --------------------------------------------------------------------------- 3. deep JSON


@pytest.mark.parametrize(
    "args",
    [
        ["show", "{deep}", "-o", "{tmp}/out.png"],
        ["solve", "{deep}", "-o", "{tmp}/out.policy.json"],
        ["bench", "{deep}"],
        ["eval", "{deep}"],
    ],
)
def test_deeply_nested_json_is_refused(tmp_path: Path, args: list[str]) -> None:
    deep = tmp_path / "deep.json"
    deep.write_text(deep_json())
    argv = [a.format(deep=deep, tmp=tmp_path) for a in args]
    line = assert_refused(tmp_path, "mission", *argv, needle="nested deeper than")
    assert str(deep) in line


def test_deep_but_parsable_json_is_refused_too(tmp_path: Path) -> None:
    """900 levels parse, but would overflow the stack later (deep copy of ``extra``)."""
    d = json.loads(QUICK.read_text())
    d["reference"] = json.loads("[" * 900 + "]" * 900)
    deep = tmp_path / "deep.graph.json"
    deep.write_text(json.dumps(d))
    with pytest.raises(GraphError, match="nested deeper than"):
        MissionGraph.load(deep)
    pol = lake_policy()
    pol["graph"]["reference"] = d["reference"]
    deep.write_text(json.dumps(pol))
    with pytest.raises(PolicyError, match="nested deeper than"):
        Policy.load(deep)


def test_parse_json_depth_limit_and_other_refusals() -> None:
    ok = "[" * MAX_JSON_DEPTH + "]" * MAX_JSON_DEPTH
    assert parse_json(ok) is not None
    for text in ("[" * (MAX_JSON_DEPTH + 1) + "]" * (MAX_JSON_DEPTH + 1), deep_json()):
        with pytest.raises(InputError, match="nested deeper than"):
            parse_json(text)
    with pytest.raises(InputError, match="NaN is not valid JSON"):
        parse_json('{"x": NaN}')
    with pytest.raises(InputError, match="not valid JSON"):
        parse_json("1" * 5000)  # beyond Python's integer string limit: a ValueError


# --------------------------------------------------------------------------- 4. policies


def _root_hop(doc: dict[str, Any]) -> tuple[int, int]:
    """The first hop of the first OR route that moves: (a, b) node ids."""
    for node in doc["nodes"]:
        if node["kind"] == "or":
            walk = [node["state"]["at"], *node["action"]["via"], node["action"]["to"]]
            if walk[0] != walk[1]:
                return walk[0], walk[1]
    raise AssertionError("no moving action")


def _lose_edges(doc: dict[str, Any]) -> None:
    a, b = _root_hop(doc)
    doc["graph"]["edges"] = [e for e in doc["graph"]["edges"] if {e["u"], e["v"]} != {a, b}]


def _stretch_edge(doc: dict[str, Any]) -> None:
    a, b = _root_hop(doc)
    for e in doc["graph"]["edges"]:
        if {e["u"], e["v"]} == {a, b}:
            e["length"] += 25.0


def _edit_cost(doc: dict[str, Any]) -> None:
    doc["nodes"][doc["root"]]["action"]["cost"] += 1.0


def _edit_expected(doc: dict[str, Any]) -> None:
    doc["expected_cost"] *= 0.5
    doc["lower_bound"] = 0.0


def _via_off_graph(doc: dict[str, Any]) -> None:
    node = next(n for n in doc["nodes"] if n["kind"] == "or" and n["action"]["kind"] == "move")
    node["action"]["via"] = [node["state"]["at"]]  # a hop from a node to itself: no edge


CORRUPTIONS = {
    "graph lost edges": (_lose_edges, r"node \d+: .* is not a path in the graph"),
    "edge made longer": (_stretch_edge, r"node \d+: .*over the graph's edges"),
    "action cost edited": (_edit_cost, r"action\.cost .* over the graph's edges"),
    "expected_cost edited": (_edit_expected, r"expected_cost .* in expectation"),
    "via not a path": (_via_off_graph, r"action\.via \[\d+\] is not a path in the graph"),
}


@pytest.mark.parametrize("what", sorted(CORRUPTIONS))
def test_policy_that_disagrees_with_its_graph_is_refused(tmp_path: Path, what: str) -> None:
    corrupt, pattern = CORRUPTIONS[what]
    doc = lake_policy()
    Policy.from_dict(copy.deepcopy(doc))  # the original loads
    corrupt(doc)
    with pytest.raises(PolicyError, match=pattern):
        Policy.from_dict(doc)
    path = tmp_path / "bad.policy.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(PolicyError, match=pattern) as info:
        Policy.load(path)  # what the executor calls
    assert str(path) in str(info.value)


def test_show_refuses_a_policy_that_disagrees_with_its_graph(tmp_path: Path) -> None:
    doc = lake_policy()
    _edit_cost(doc)
    path = tmp_path / "bad.policy.json"
    path.write_text(json.dumps(doc))
    assert_refused(
        tmp_path, "mission", "show", str(path), "-o", str(tmp_path / "p.png"), needle="action.cost"
    )


def test_policies_the_project_writes_still_load() -> None:
    g = MissionGraph.load(LAKE)
    exact = solve(g)
    assert Policy.from_dict(policy_document(g, exact)).expected_cost == exact.expected_cost
    from mission.anytime import anytime_policy

    cut = solve(g, config=SolverConfig(time_limit_s=1e-9))
    ap = anytime_policy(g, cut)
    Policy.from_dict(policy_document(g, cut, ap.policy))
    t = g.targets[0]
    mid = solve(g, state=MissionState(t, frozenset({t}), "A" * g.k))
    Policy.from_dict(policy_document(g, mid))


def test_expected_cost_within_the_tolerance_loads_and_save_refuses_an_edit(
    tmp_path: Path,
) -> None:
    doc = lake_policy()
    doc["expected_cost"] *= 1 + 1e-9
    pol = Policy.from_dict(doc)
    pol.expected_cost += 1.0
    with pytest.raises(PolicyError, match="expected_cost"):
        pol.save(tmp_path / "p.policy.json")
    assert not (tmp_path / "p.policy.json").exists()


# --------------------------------------------------------------------------- 5. numbers


@pytest.mark.parametrize(
    "field, value",
    [
        ("det_close_m", -1.0),
        ("det_close_m", math.nan),
        ("pinch_seed_spacing_m", 0.0),
        ("pinch_seed_spacing_m", -20.0),
        ("windy_distance_m", 0.0),
        ("windy_distance_m", -200.0),
        ("pinch_cluster_m", 0.0),
        ("pinch_max_length_m", 0.0),
        ("max_snap_m", 0.0),
        ("max_snap_m", math.inf),
        ("min_body_m2", -1.0),
        ("clearance_m", -1.0),
        ("mend_min_width_m", -1.0),
        ("pinch_min_saving_m", -1.0),
        ("windy_p_block", 1.5),
        ("windy_p_block", math.nan),
        ("windy_min_saving", 1.0),
        ("p_water", math.nan),
        ("p_deterministic", 1.0),
        ("dominance_tol", -0.01),
        ("shore_penalty", 0.5),
        ("pinch_min_ratio", math.inf),
        ("max_stochastic_edges", -1),
        ("smooth_iterations", 2.5),
        ("seed", -1),
        ("clearance_m", "20"),
    ],
)
def test_build_settings_out_of_their_domain_are_refused(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=rf"^{field} "):
        LakeGraphConfig(**{field: value})


def test_zero_is_accepted_where_it_switches_a_rule_off() -> None:
    zero = ("det_close_m", "mend_min_width_m", "min_body_m2", "clearance_m", "pinch_min_saving_m")
    zero += ("dominance_tol", "windy_p_block", "windy_min_saving")
    LakeGraphConfig(**dict.fromkeys(zero, 0.0), max_stochastic_edges=0, smooth_iterations=0)


def test_build_refuses_a_bad_setting_in_the_config_file(tmp_path: Path) -> None:
    config = tmp_path / "build.toml"
    config.write_text("windy_distance_m = 0.0\n")
    targets = tmp_path / "t.geojson"
    targets.write_text('{"type": "FeatureCollection", "features": []}')
    out = tmp_path / "g.graph.json"
    argv = ["--targets", str(targets), "--start", "46.9,9.0", "-o", str(out)]
    argv += ["--config", str(config)]
    raster = str(tmp_path / "prob.tif")
    assert_refused(tmp_path, "mission", "build", raster, *argv, needle="windy_distance_m")


@pytest.mark.parametrize("cmd", ["solve", "bench"])
@pytest.mark.parametrize("limit", ["-1", "nan", "0", "-inf"])
def test_time_limit_must_be_finite_and_positive(tmp_path: Path, cmd: str, limit: str) -> None:
    graph = tmp_path / "g.jsonl"
    graph.write_text(json.dumps(json.loads(QUICK.read_text())) + "\n")
    out = ["-o", str(tmp_path / "g.policy.json")] if cmd == "solve" else []
    assert_refused(
        tmp_path, "mission", cmd, str(graph), *out, f"--time-limit={limit}", needle="--time-limit"
    )


def test_check_seconds() -> None:
    assert check_seconds(None, "--t") is None and check_seconds(2, "--t") == 2.0
    assert check_seconds(math.inf, "--t") is None  # no limit
    for bad in (-1.0, 0.0, math.nan, -math.inf, True):
        with pytest.raises(InputError, match="--t"):
            check_seconds(bad, "--t")


@pytest.mark.parametrize("text", ["", "\n\n  \n"])
def test_bench_and_eval_refuse_a_file_without_instances(tmp_path: Path, text: str) -> None:
    empty = tmp_path / "empty.jsonl"
    empty.write_text(text)
    for cmd in ("bench", "eval"):
        line = assert_refused(tmp_path, "mission", cmd, str(empty), needle="no instances in")
        assert line.endswith(str(empty))
