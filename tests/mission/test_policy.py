"""Policy files (mission/policy.py, docs/policy.schema.json): validation, counts, rendering."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import pytest
from support.helpers import run_asv

from mission.graph import MissionGraph
from mission.pcctp import solve
from mission.policy import SCHEMA_PATH, Policy, PolicyError, policy_document, render_text

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "mission" / "examples" / "lake.graph.json"
DEV = Path("/work/shared/bench/pcctp-dev.jsonl")

# Three nodes: dock 0 (start), targets T1 = 1 and 2 (unnamed); pinch 0 joins 1–2, windy 1 joins 0–2.
GRAPH: dict[str, Any] = {
    "name": "tiny",
    "n_nodes": 3,
    "start": 0,
    "targets": [1, 2],
    "edges": [
        {"u": 0, "v": 1, "length": 10.0},
        {"u": 0, "v": 2, "length": 100.0},
    ],
    "stochastic_edges": [
        {"u": 1, "v": 2, "length": 5.0, "p_block": 0.5, "kind": "pinch"},
        {"u": 0, "v": 2, "length": 20.0, "p_block": 0.25, "kind": "windy"},
    ],
    "nodes": [
        {"kind": "start", "name": "dock"},
        {"kind": "target", "name": "T1"},
        {"kind": "target"},
    ],
}


def or_node(
    nid: int,
    at: int,
    visited: list[int],
    info: str,
    kind: str,
    to: int,
    cost: float,
    nxt: int | None,
    edge_id: int = -1,
    via: list[int] | None = None,
) -> dict[str, Any]:
    return {
        "kind": "or",
        "state": {"at": at, "visited": visited, "info": info},
        "action": {"kind": kind, "to": to, "edge_id": edge_id, "cost": cost, "via": via or []},
        "next": nxt,
        "id": nid,
    }


def and_node(nid: int, edge_id: int, p: float, t: int, b: int) -> dict[str, Any]:
    return {
        "kind": "and",
        "edge_id": edge_id,
        "p_traversable": p,
        "id": nid,
        "traversable": t,
        "blocked": b,
    }


# Go to T1; attempt the pinch. Open: cross to 2, home via 1 (15 m). Blocked: back to the dock
# (10 m), attempt the windy edge. Open: cross to 2, home over it (20 m). Blocked: go round to 2
# (100 m) and home (100 m). By hand: 3 leaves (nodes 3, 6, 8); the longest branch 0-1-4-7-8
# holds 5 OR nodes (actions). Expected cost 10 + ½(5 + 15) + ½(5 + 10 + ¾·40 + ¼·220) = 70
# (the blocked attempt of the pinch costs its length, 5 m).
NODES = [
    or_node(0, 0, [], "AA", "move", 1, 10.0, 1),
    or_node(1, 1, [1], "AA", "attempt", 1, 0.0, 2, edge_id=0),
    and_node(2, 0, 0.5, 3, 4),
    or_node(3, 2, [1, 2], "TA", "home", 0, 15.0, None, via=[1]),
    or_node(4, 1, [1], "UA", "attempt", 0, 10.0, 5, edge_id=1),
    and_node(5, 1, 0.75, 6, 7),
    or_node(6, 2, [1, 2], "UT", "home", 0, 20.0, None),
    or_node(7, 0, [1], "UU", "move", 2, 100.0, 8),
    or_node(8, 2, [1, 2], "UU", "home", 0, 100.0, None),
]
DOC: dict[str, Any] = {
    "version": 1,
    "graph": GRAPH,
    "expected_cost": 70.0,
    "lower_bound": 70.0,
    "solver": {"name": "by-hand", "expansions": 0, "states": 9, "seconds": 0.0},
    "root": 0,
    "nodes": NODES,
}


def doc() -> dict[str, Any]:
    return copy.deepcopy(DOC)


# ----------------------------------------------------------------------------- valid files


def test_schema_file_is_valid_draft_2020_12() -> None:
    import jsonschema

    s = json.loads(SCHEMA_PATH.read_text())
    assert s["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    jsonschema.Draft202012Validator.check_schema(s)


def test_hand_policy_loads_and_round_trips(tmp_path: Path) -> None:
    pol = Policy.from_dict(doc())
    assert pol.root == 0 and sorted(pol.nodes) == list(range(9))
    assert pol.expected_cost == 70.0 and pol.solver["name"] == "by-hand"
    assert pol.graph == MissionGraph.from_dict(GRAPH)
    assert pol.to_dict() == DOC
    assert Policy.from_dict(pol.to_dict()) == pol
    out = tmp_path / "tiny.policy.json"
    pol.save(out)
    assert json.loads(out.read_text()) == DOC
    assert Policy.load(out) == pol
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_hand_policy_counts() -> None:
    pol = Policy.from_dict(doc())
    assert pol.contingencies() == 3
    assert pol.depth() == 5
    assert pol.topological_order()[0] == 0


def test_ids_need_not_equal_index() -> None:
    d = doc()
    d["nodes"].reverse()
    pol = Policy.from_dict(d)
    assert pol.contingencies() == 3 and pol.depth() == 5
    assert pol.to_dict() == d


def diamond(m: int) -> Policy:
    """m attempts in a row, both outcomes of each leading to the same next OR node.

    Built directly (not via from_dict: a checked policy's info strings make shared nodes
    unreachable twice). 2**m distinct root-to-home paths; m attempts + home = m + 1 actions.
    """
    nodes: dict[int, dict[str, Any]] = {}
    for i in range(m):
        nodes[2 * i] = or_node(2 * i, 1, [1], "AA", "attempt", 1, 0.0, 2 * i + 1, edge_id=0)
        nodes[2 * i + 1] = and_node(2 * i + 1, 0, 0.5, 2 * i + 2, 2 * i + 2)
    nodes[2 * m] = or_node(2 * m, 1, [1], "AA", "home", 0, 10.0, None)
    return Policy(MissionGraph.from_dict(GRAPH), 1.0, 1.0, 0, nodes)


def test_counts_by_dp_on_shared_dag() -> None:
    assert diamond(1).contingencies() == 2
    assert diamond(3).contingencies() == 8 and diamond(3).depth() == 4
    big = diamond(3000)  # 2**3000 paths: enumeration would never finish; deep: no recursion
    assert big.contingencies() == 2**3000
    assert big.depth() == 3001


def test_counts_on_hand_dag_with_merge() -> None:
    # 0 move -> 1 attempt -> AND 2 -> (3 move -> 5, 4 attempt -> AND 6 -> (5, 7 home));
    # 5 move -> 8 home. Paths: 0-1-2-3-5-8, 0-1-2-4-6-5-8, 0-1-2-4-6-7 = 3.
    # Actions: longest 0,1,4,5,8 = 5 OR nodes.
    n = {
        0: or_node(0, 0, [], "AA", "move", 1, 1.0, 1),
        1: or_node(1, 1, [1], "AA", "attempt", 1, 0.0, 2, edge_id=0),
        2: and_node(2, 0, 0.5, 3, 4),
        3: or_node(3, 2, [1, 2], "TA", "move", 1, 1.0, 5),
        4: or_node(4, 1, [1], "UA", "attempt", 0, 1.0, 6, edge_id=1),
        5: or_node(5, 1, [1, 2], "TA", "move", 0, 1.0, 8),
        6: and_node(6, 1, 0.75, 5, 7),
        7: or_node(7, 0, [1], "UU", "home", 0, 0.0, None),
        8: or_node(8, 0, [1, 2], "TA", "home", 0, 0.0, None),
    }
    pol = Policy(MissionGraph.from_dict(GRAPH), 1.0, 1.0, 0, n)
    assert pol.contingencies() == 3
    assert pol.depth() == 5
    text = render_text(pol)
    assert "… continue as in step 2a.2" in text  # node 5 rendered once, under the open branch
    assert text.count("go to dock (node 0)") == 1


# ----------------------------------------------------------------------------- invalid


def mutate(path: str, value: Any) -> dict[str, Any]:
    """A copy of DOC with ``path`` (dotted, ints index lists) set to ``value``."""
    d = doc()
    keys = [int(k) if k.isdigit() else k for k in path.split(".")]
    obj: Any = d
    for k in keys[:-1]:
        obj = obj[k]
    obj[keys[-1]] = value
    return d


INVALID = [
    ("expected_cost", "12", "expected_cost: '12' is not of type 'number'"),
    ("expected_cost", -1.0, "expected_cost: -1.0 is less than the minimum of 0"),
    ("version", 2, "version"),
    ("nodes.0.id", "zero", "nodes[0]"),
    ("nodes.3.action.kind", "fly", "'fly' is not one of"),
    ("nodes.2.p_traversable", 1.5, "nodes[2] (node 2): p_traversable"),
    ("nodes.0.state.info", "AX", "does not match"),
    ("nodes.0.colour", "red", "Additional properties"),
    ("solver.seconds", None, "solver.seconds"),
    ("nodes.0.next", 99, "node 0: next 99 is not a node id"),
    ("nodes.2.blocked", 42, "node 2: blocked 42 is not a node id"),
    ("nodes.7.next", 7, "node 7: cycle back to node 7"),
    ("nodes.2.edge_id", 1, "node 1: attempts edge 0 but its AND node 2 is for edge 1"),
    ("nodes.2.p_traversable", 0.6, "node 2: p_traversable 0.6 != 1 - p_block of edge 0"),
    ("nodes.0.state.info", "A", "node 0: state.info 'A' has length 1"),
    ("nodes.3.next", 4, "node 3: home action must end the branch"),
    ("nodes.8.action.to", 1, "node 8: home action goes to 1, not the start 0"),
    ("nodes.6.state.info", "UA", "node 5: traversable child 6 has info 'UA', expected 'UT'"),
    ("nodes.1.state.info", "TA", "node 0: info changes from 'AA' to 'TA' without an attempt"),
    ("nodes.1.action.edge_id", 5, "node 1: attempt of edge_id 5, not a stochastic edge id"),
    ("nodes.1.action.to", 0, "node 1: attempt of edge 0 (1–2) from 0"),
    ("nodes.0.next", 2, "node 0: next 2 is an and node, not or"),
    ("nodes.7.next", None, "node 7: move action has no next node"),
    ("nodes.0.state.at", 9, "node 0: state.at 9 is not a graph node"),
    ("nodes.4.action.via", [7], "node 4: action.via[0] 7 is not a graph node"),
    ("nodes.8.action.edge_id", 0, "node 8: home action with edge_id 0"),
    ("nodes.7.state.visited", [2], "node 7: forgets visited target(s) [1] of node 4"),
    ("nodes.8.state.visited", [2], "node 8: forgets visited target(s) [1] of node 7"),
    ("nodes.0.state.visited", [0], "node 0: state.visited holds non-target(s) [0]"),
    ("root", 2, "root 2 is an AND node"),
    ("root", 50, "root 50 is not a node id"),
    ("graph.stochastic_edges.0.p_block", 1.5, "graph: stochastic_edges[0]: p_block 1.5"),
    ("graph.n_nodes", "3", "graph.n_nodes: '3' is not of type 'integer'"),
    ("lower_bound", 70.5, "lower_bound 70.5 exceeds expected_cost"),
]


@pytest.mark.parametrize(("path", "value", "message"), INVALID, ids=[p for p, _, _ in INVALID])
def test_invalid_refused(path: str, value: Any, message: str) -> None:
    d = mutate(path, value)
    with pytest.raises(PolicyError) as exc:
        Policy.from_dict(d)
    assert message in str(exc.value)


def test_attempt_of_known_edge_refused() -> None:
    d = doc()
    d["nodes"][0]["state"]["info"] = d["nodes"][1]["state"]["info"] = "TA"
    with pytest.raises(PolicyError, match="node 1: attempt of edge 0 whose state is 'T', not 'A'"):
        Policy.from_dict(d)


def test_duplicate_id_and_missing_key_refused() -> None:
    d = doc()
    d["nodes"][1]["id"] = 0
    with pytest.raises(PolicyError, match=r"nodes\[1\]: duplicate node id 0"):
        Policy.from_dict(d)
    d = doc()
    del d["nodes"][5]["blocked"]
    with pytest.raises(PolicyError, match=r"nodes\[5\] \(node 5\).*'blocked' is a required"):
        Policy.from_dict(d)
    with pytest.raises(PolicyError, match="is not of type 'object'"):
        Policy.from_dict([1, 2])


def test_load_errors_name_the_file(tmp_path: Path) -> None:
    missing = tmp_path / "nope.policy.json"
    with pytest.raises(PolicyError, match=r"nope\.policy\.json: cannot read"):
        Policy.load(missing)
    bad = tmp_path / "bad.policy.json"
    bad.write_text(json.dumps(DOC)[:-10])
    with pytest.raises(PolicyError, match=r"bad\.policy\.json: not valid JSON"):
        Policy.load(bad)
    bad.write_text(json.dumps(DOC).replace("70.0", "NaN", 1))
    with pytest.raises(PolicyError, match=r"bad\.policy\.json: NaN is not valid JSON"):
        Policy.load(bad)
    bad.write_text(json.dumps(mutate("nodes.3.next", 4)))
    with pytest.raises(PolicyError, match=r"bad\.policy\.json: node 3: home action must end"):
        Policy.load(bad)
    bad.write_bytes(b"\xff\xfe{")
    with pytest.raises(PolicyError, match=r"bad\.policy\.json: not UTF-8"):
        Policy.load(bad)


def test_save_refuses_invalid_and_leaves_file(tmp_path: Path) -> None:
    out = tmp_path / "p.policy.json"
    pol = Policy.from_dict(doc())
    pol.save(out)
    before = out.read_text()
    pol.nodes[3]["next"] = 4
    with pytest.raises(PolicyError, match="node 3"):
        pol.save(out)
    assert out.read_text() == before


# ----------------------------------------------------------------------------- rendering


def test_render_text_hand_policy() -> None:
    text = render_text(Policy.from_dict(doc()))
    lines = text.splitlines()
    assert lines[0] == ("Policy for tiny: expected cost 70.0 m, 9 nodes, 3 contingencies, depth 5")
    assert lines[1:] == [
        "1. go to T1 (node 1) — 10 m",
        "2. attempt edge 0 (pinch 1–2, p_block 0.50) from T1 (node 1)",
        "   if open (p 0.50, 5 m):",
        "      2a.1. return home via 1 — 15 m",
        "   if blocked (p 0.50, 5 m):",
        "      2b.1. attempt edge 1 (windy 0–2, p_block 0.25) from dock (node 0) (after 10 m)",
        "         if open (p 0.75, 20 m):",
        "            2b.1a.1. return home — 20 m",
        "         if blocked (p 0.25, 20 m):",
        "            2b.1b.1. go to node 2 — 100 m",
        "            2b.1b.2. return home — 100 m",
    ]


def test_render_shared_dag_stays_small() -> None:
    text = render_text(diamond(40))
    assert "1099511627776 contingencies" in text  # 2**40
    assert text.count("… continue as in step") == 40
    assert len(text.splitlines()) < 5 * 40 + 5


# ----------------------------------------------------------------------------- solver output


def test_cli_policy_of_bundled_example_validates(tmp_path: Path) -> None:
    out = tmp_path / "lake.policy.json"
    r = run_asv("mission", "solve", str(EXAMPLE), "-o", str(out))
    assert r.returncode == 0, r.stderr
    pol = Policy.load(out)
    assert pol.to_dict() == json.loads(out.read_text())
    assert pol.contingencies() >= 2 and pol.depth() >= 2
    text = render_text(pol)
    assert "attempt edge" in text and "if open" in text and "if blocked" in text
    assert "return home" in text and "go to T1 (node 1)" in text


def dev_graphs(n: int) -> list[MissionGraph]:
    with DEV.open() as f:
        return [
            MissionGraph.from_dict(json.loads(line)) for _, line in zip(range(n), f, strict=False)
        ]


@pytest.mark.skipif(not DEV.exists(), reason="shared benchmark instances absent")
def test_dev_instance_policies_validate() -> None:
    for graph in dev_graphs(20):
        sol = solve(graph)
        assert sol.status == "ok", graph.name
        d = policy_document(graph, sol)
        pol = Policy.from_dict(json.loads(json.dumps(d)))
        assert pol.to_dict() == json.loads(json.dumps(d)), graph.name
        # A checked policy never reaches a node twice (its info string pins the outcomes
        # seen), so the path count equals the number of reachable home nodes.
        homes = [
            i
            for i in pol.topological_order()
            if pol.nodes[i]["kind"] == "or" and pol.nodes[i]["action"]["kind"] == "home"
        ]
        assert pol.contingencies() == len(homes), graph.name
        assert 1 <= pol.depth() <= len(pol.nodes)
        assert render_text(pol).count("return home") >= 1
