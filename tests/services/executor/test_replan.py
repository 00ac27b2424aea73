"""Onboard replan (services/executor/replan.py): the graph without the blocked edge, the
re-solve from a mid-mission state, the saved file, the walker's state and the handover.

The fixture is a hand-made graph whose optimal routes are known; the example lake checks
the issue's time budget (and bench/executor.py's functions run on it, briefly).
"""

from __future__ import annotations

import copy
import importlib.util
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mission.evaluate import expected_cost
from mission.graph import MissionGraph
from mission.pcctp import MissionState, SolverConfig, solve
from mission.policy import Policy, policy_document
from services.executor.replan import (
    REPLANS_KEY,
    BlockedEdge,
    ReplanError,
    handover,
    reachable,
    removed_edges,
    replan,
    replan_path,
    replan_state,
    resolve_edge,
    without_edge,
)
from services.executor.walker import Done, Event, PublishPath, TriggerSampler, Walker

ROOT = Path(__file__).resolve().parents[3]
LAKE = ROOT / "mission" / "examples" / "lake" / "lake.graph.json"
D = 141.42135623730951  # 100·√2

# dock 0 (0, 0) — J 1 (50, 0) — T1 2 (100, 0) — T3 4 (200, 0); T2 3 at (100, 100).
# Deterministic: 0–1, 1–2 (50 m each), 2–3 (100), 0–3 (diagonal), 2–4 (100).
# Stochastic 0: pinch 3–4 (the diagonal, p_block 0.5): never worth attempting while 2–4 is
# open (the solved policy: T1 via J, T3, T2 via T1, home = 541.4 m).
GRAPH: dict[str, Any] = {
    "name": "tiny",
    "n_nodes": 5,
    "start": 0,
    "targets": [2, 3, 4],
    "xy": [[0.0, 0.0], [50.0, 0.0], [100.0, 0.0], [100.0, 100.0], [200.0, 0.0]],
    "edges": [
        {"u": 0, "v": 1, "length": 50.0},
        {"u": 1, "v": 2, "length": 50.0},
        {"u": 2, "v": 3, "length": 100.0},
        {"u": 0, "v": 3, "length": D},
        {"u": 2, "v": 4, "length": 100.0},
    ],
    "stochastic_edges": [{"u": 3, "v": 4, "length": D, "p_block": 0.5, "kind": "pinch"}],
    "nodes": [
        {"kind": "start", "name": "dock"},
        {"kind": "pinch", "name": "J"},
        {"kind": "target", "name": "T1"},
        {"kind": "target", "name": "T2"},
        {"kind": "target", "name": "T3"},
    ],
}


def graph(drop: int | None = None) -> MissionGraph:
    """The fixture graph, optionally without deterministic edge ``drop`` (built by hand)."""
    d = copy.deepcopy(GRAPH)
    if drop is not None:
        del d["edges"][drop]
    return MissionGraph.from_dict(d)


def policy(g: MissionGraph | None = None) -> Policy:
    g = g or graph()
    return Policy.from_dict(policy_document(g, solve(g)))


def drive(w: Walker, t: float, world: tuple[bool, ...]) -> tuple[float, list[Any]]:
    """Play the boat to the end of the mission: arrivals at once, samples confirmed, blocked
    attempts timed out."""
    outs: list[Any] = []
    for _ in range(1000):
        if w.phase in ("done", "aborted"):
            return t, outs
        if w.phase == "sampling":
            t += w.params.sample_hold_s
            outs += w.tick(t)
            t += 1.0
            outs += w.sample_done(t)
        elif w.phase == "attempting" and not world[w.current_command().edge_id]:
            t += w.timer_left_s(t) + 1e-6
            outs += w.tick(t)
        else:
            t += 10.0
            outs += w.arrived(t)
    raise AssertionError("the walk did not end")


def to_sampled_t1(w: Walker) -> float:
    """Start and sample T1 (the first target): the walker then moves towards T3."""
    w.start(0.0)
    w.arrived(60.0)
    w.tick(90.0)
    w.sample_done(91.0)
    assert w.phase == "moving" and w.visited == [2] and w.node_id == 1
    return 91.0


# --------------------------------------------------------------------------- the graph


def test_resolve_edge_by_index_and_by_pair() -> None:
    g = graph()
    assert resolve_edge(g, 4) == BlockedEdge(4, 2, 4, 100.0)
    assert resolve_edge(g, (4, 2)) == BlockedEdge(4, 2, 4, 100.0)
    assert resolve_edge(g, [0, 1]).index == 0
    assert resolve_edge(g, np.int64(2)).index == 2
    # parallel deterministic edges: the shortest (the one the walker's routes use)
    d = copy.deepcopy(GRAPH)
    d["edges"].append({"u": 1, "v": 0, "length": 40.0})
    assert resolve_edge(MissionGraph.from_dict(d), (0, 1)).index == 5


@pytest.mark.parametrize(
    ("edge", "words"),
    [
        (5, "not a deterministic edge"),
        (-1, "not a deterministic edge"),
        ((3, 4), "stochastic edge 0"),
        ((0, 4), "no deterministic edge joins"),
        ((0, 9), "not a graph node"),
        ("2-4", "neither an edge index nor a node pair"),
        (True, "neither"),
        ((1, 2, 3), "neither"),
    ],
)
def test_resolve_edge_refusals(edge: Any, words: str) -> None:
    with pytest.raises(ReplanError, match=words):
        resolve_edge(graph(), edge)


def test_without_edge_keeps_the_stochastic_ids_and_records_the_removal() -> None:
    g = graph()
    g.extra["optimal"] = 1.0  # a benchmark key: no longer true without the edge
    st = MissionState(2, frozenset({2}), "A")
    h = without_edge(g, resolve_edge(g, 4), st)
    assert [(e.u, e.v) for e in h.edges] == [(0, 1), (1, 2), (2, 3), (0, 3)]
    assert h.stochastic_edges == g.stochastic_edges
    assert len(g.edges) == 5 and REPLANS_KEY not in g.extra  # the original is untouched
    assert "optimal" not in h.extra
    assert h.extra[REPLANS_KEY] == [
        {
            "removed_edge": {"index": 4, "u": 2, "v": 4, "length_m": 100.0},
            "at": 2,
            "visited": [2],
            "info": "A",
        }
    ]
    assert removed_edges(h) == [{"index": 4, "u": 2, "v": 4, "length_m": 100.0}]
    assert removed_edges(g) == []
    h.validate()
    assert MissionGraph.from_dict(h.to_dict()) == h  # the record survives the file


def test_reachable_uses_every_edge_not_known_blocked() -> None:
    h = graph(drop=4)
    assert reachable(h, 0, "A") == {0, 1, 2, 3, 4}
    assert reachable(h, 0, "U") == {0, 1, 2, 3}


# --------------------------------------------------------------------------- the replan


def test_replan_from_the_start_equals_a_fresh_solve_of_the_graph_without_the_edge() -> None:
    pol = policy()
    res = replan(pol, MissionState(0, frozenset(), "A"), (1, 2))
    fresh = solve(graph(drop=1))
    assert res.exact and res.path is None and res.k == 0
    assert res.expected_cost_m == pytest.approx(fresh.expected_cost)
    # by hand (J is a dead end now): T2 on the diagonal, T1, T3, back by T1 and T2, home on
    # the diagonal: D + 100 + 100 + 100 + 100 + D
    assert res.expected_cost_m == pytest.approx(2 * D + 400.0)
    g = res.policy.graph
    nodes = [res.policy.nodes[i] for i in sorted(res.policy.nodes)]
    assert expected_cost(g, nodes, res.policy.root) == pytest.approx(res.expected_cost_m)
    assert res.remaining == (2, 3, 4) and res.unreachable == () and res.lost == ()
    assert res.total_ms >= res.solve_ms > 0


def test_replan_mid_mission_attempts_the_stochastic_edge_that_became_the_only_way() -> None:
    pol = policy()
    st = MissionState(2, frozenset({2}), "A")
    res = replan(pol, st, 4)  # 2–4 blocked: T3 only over the pinch 3–4 now
    root = res.policy.nodes[res.policy.root]
    assert root["state"] == {"at": 2, "visited": [2], "info": "A"}
    kinds = [n["action"]["kind"] for n in res.policy.nodes.values() if n["kind"] == "or"]
    assert "attempt" in kinds
    # by hand: to T2 (100), attempt 3–4 (D): open → T3, back over it (D), home on the
    # diagonal (D); blocked (D back) → home on the diagonal (D); T3 given up.
    want = 100.0 + 0.5 * (D + D + D) + 0.5 * (D + D)
    assert res.expected_cost_m == pytest.approx(want)
    assert res.unreachable == () and res.lost == ()
    assert "given up" not in res.summary and "T1 (node 2)" in res.summary


def test_a_target_cut_off_is_named_and_the_rest_is_planned() -> None:
    pol = policy()
    st = MissionState(2, frozenset({2}), "U")  # the pinch known blocked
    res = replan(pol, st, (2, 4))
    assert res.remaining == (3, 4) and res.unreachable == (4,) and res.lost == (4,)
    assert "T3 (node 4)" in res.summary and "given up" in res.summary
    ev = res.event()
    assert ev.kind == "replan" and ev.data["lost"] == [4] and ev.data["edge"]["index"] == 4
    # the new policy: T2 then home, nothing else
    w = Walker(res.policy)
    w.start(0.0)
    _, outs = drive(w, 0.0, (False,))
    assert w.phase == "done" and w.sampled == [3]
    assert [o.target_id for o in outs if isinstance(o, TriggerSampler)] == [3]


def test_replan_saves_next_to_the_old_policy_and_numbers_the_replans(tmp_path: Path) -> None:
    pol = policy()
    old = tmp_path / "tiny.policy.json"
    pol.save(old)
    r1 = replan(pol, MissionState(2, frozenset({2}), "A"), 4, policy_path=old)
    assert r1.path == tmp_path / "tiny.replan-1.policy.json" and r1.k == 1
    assert Policy.load(r1.path) == r1.policy
    # a replan of the replanned policy: number 2, both removals recorded
    r2 = replan(r1.policy, MissionState(2, frozenset({2}), "A"), (1, 2), policy_path=r1.path)
    assert r2.path == tmp_path / "tiny.replan-2.policy.json" and r2.k == 2
    assert [e["index"] for e in removed_edges(Policy.load(r2.path).graph)] == [4, 1]
    assert old.exists() and r1.path.exists()
    assert replan_path(old) == (tmp_path / "tiny.replan-3.policy.json", 3)
    assert replan_path(old, k=7) == (tmp_path / "tiny.replan-7.policy.json", 7)
    assert replan_path(tmp_path / "new" / "x.policy.json") == (
        tmp_path / "new" / "x.replan-1.policy.json",
        1,
    )
    with pytest.raises(ReplanError, match="replan number"):
        replan_path(old, k=0)


@pytest.mark.parametrize(
    ("state", "edge", "words"),
    [
        (MissionState(2, frozenset(), "A"), 4, "not yet visited"),
        (MissionState(0, frozenset({1}), "A"), 4, "non-target"),
        (MissionState(0, frozenset(), "AA"), 4, "one letter A/T/U"),
        (MissionState(0, frozenset(), "X"), 4, "one letter A/T/U"),
        (MissionState(9, frozenset(), "A"), 4, "not a graph node"),
        # at T3 with the pinch blocked, 2–4 was the only way home
        (MissionState(4, frozenset({2, 4}), "U"), 4, "not connected to the start"),
        (MissionState(0, frozenset(), "A"), (3, 4), "stochastic edge 0"),
    ],
)
def test_replan_refusals_write_nothing(
    tmp_path: Path, state: MissionState, edge: Any, words: str
) -> None:
    pol = policy()
    old = tmp_path / "tiny.policy.json"
    pol.save(old)
    with pytest.raises(ReplanError, match=words):
        replan(pol, state, edge, policy_path=old)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tiny.policy.json"]


def test_replan_refuses_what_is_not_a_policy_or_a_state() -> None:
    with pytest.raises(ReplanError, match="mission.policy.Policy"):
        replan(policy().to_dict(), MissionState(0), 4)  # type: ignore[arg-type]
    with pytest.raises(ReplanError, match="MissionState"):
        replan(policy(), (0, [], "A"), 4)  # type: ignore[arg-type]


def test_a_search_cut_short_is_completed_by_the_baseline_and_still_executes() -> None:
    g = MissionGraph.load(LAKE)
    pol = policy(g)
    cfg = SolverConfig(max_expansions=1)
    res = replan(pol, MissionState(0, frozenset(), "A" * g.k), 12, config=cfg)
    assert not res.exact and "upper bound" in res.summary
    h = res.policy.graph
    nodes = [res.policy.nodes[i] for i in sorted(res.policy.nodes)]
    assert expected_cost(h, nodes, res.policy.root) == pytest.approx(res.expected_cost_m)
    assert res.policy.lower_bound <= res.expected_cost_m + 1e-9
    exact = replan(pol, MissionState(0, frozenset(), "A" * g.k), 12)
    assert exact.exact and exact.expected_cost_m <= res.expected_cost_m + 1e-6


# --------------------------------------------------------------------------- the walker


def test_replan_state_takes_the_near_node_of_the_blocked_hop() -> None:
    w = Walker(policy())
    w.start(0.0)  # first leg: dock → J → T1
    assert w.phase == "moving" and w.node_id == 0
    assert replan_state(w, (1, 2)) == MissionState(1, frozenset(), "A")
    assert replan_state(w, (0, 1)) == MissionState(0, frozenset(), "A")
    # an edge off the leg: the leg's start, or the last route node passed
    assert replan_state(w, 4).at == 0
    assert replan_state(w, 4, position=[75.0, 2.0]).at == 1
    assert replan_state(w, 4, position=[25.0, -1.0]).at == 0
    # the blocked hop ahead of the boat: its near node; behind the boat: the node passed
    assert replan_state(w, (1, 2), position=[20.0, 0.0]).at == 1
    assert replan_state(w, (0, 1), position=[75.0, 0.0]).at == 1


def test_replan_state_never_starts_at_a_target_not_yet_visited() -> None:
    # a hand-made policy whose first leg passes T1 (unvisited) on its way to T2
    def or_node(nid: int, at: int, visited: list[int], kind: str, to: int, via: list[int],
                nxt: int | None, cost: float) -> dict[str, Any]:  # fmt: skip
        return {
            "id": nid,
            "kind": "or",
            "state": {"at": at, "visited": visited, "info": "A"},
            "action": {"kind": kind, "to": to, "edge_id": -1, "cost": cost, "via": via},
            "next": nxt,
        }

    doc = {
        "version": 1,
        "graph": GRAPH,
        "expected_cost": 600.0,
        "lower_bound": 0.0,
        "solver": {"name": "hand", "expansions": 0, "states": 0, "seconds": 0.0},
        "root": 0,
        "nodes": [
            or_node(0, 0, [], "move", 3, [1, 2], 1, 200.0),
            or_node(1, 3, [3], "move", 2, [], 2, 100.0),
            or_node(2, 2, [2, 3], "move", 4, [], 3, 100.0),
            or_node(3, 4, [2, 3, 4], "home", 0, [2, 1], None, 200.0),
        ],
    }
    w = Walker(Policy.from_dict(doc))
    w.start(0.0)
    assert replan_state(w, (2, 3)).at == 1  # not T1 (2): J before it
    assert replan_state(w, 4, position=[150.0, 0.0]) == MissionState(1, frozenset(), "A")
    res = replan(w.policy, replan_state(w, (2, 3)), (2, 3))
    assert res.state.at == 1 and res.remaining == (2, 3, 4)


def test_replan_state_of_an_idle_walker_is_the_policy_root() -> None:
    pol = policy()
    assert replan_state(Walker(pol), 4) == MissionState(0, frozenset(), "A")


def test_replan_state_refusals() -> None:
    pol = policy()
    w = Walker(pol)
    w.start(0.0)
    w.arrived(60.0)
    with pytest.raises(ReplanError, match="sampling"):
        replan_state(w, 4)
    w.tick(90.0)
    w.sample_done(91.0)
    w.abort(92.0)
    with pytest.raises(ReplanError, match="abort"):
        replan_state(w, 4)
    w.arrived(100.0)
    with pytest.raises(ReplanError, match="over"):
        replan_state(w, 4)
    with pytest.raises(ReplanError, match="stochastic"):
        replan_state(Walker(pol), (3, 4))
    # crossing a stochastic edge: the attempt must be decided first
    res = replan(pol, MissionState(2, frozenset({2}), "A"), 4)
    w2 = Walker(res.policy)
    w2.start(0.0)
    drive_to = w2.arrived(10.0)  # at T2: sample, then the attempt of the pinch
    assert w2.phase == "sampling", drive_to
    w2.tick(40.0)
    w2.sample_done(41.0)
    assert w2.phase == "attempting"
    with pytest.raises(ReplanError, match="decide the attempt"):
        replan_state(w2, 0)


def test_handover_continues_the_mission_on_the_new_policy(tmp_path: Path) -> None:
    pol = policy()
    path = tmp_path / "tiny.policy.json"
    pol.save(path)
    w = Walker(pol)
    t = to_sampled_t1(w)  # now T1 → T3 over 2–4: found blocked
    st = replan_state(w, (2, 4))
    assert st == MissionState(2, frozenset({2}), "A")
    res = replan(pol, st, (2, 4), policy_path=path)
    w2, out = handover(w, res.policy, t + 5.0)
    assert w2.policy is res.policy and w2.node_id == res.policy.root
    assert w2.visited == [2] and w2.sampled == [2] and w2.revision > w.revision
    assert [o.kind for o in out if isinstance(o, Event)] == ["action"]
    paths = [o for o in out if isinstance(o, PublishPath)]
    assert len(paths) == 1 and np.allclose(paths[0].points[0], [100.0, 0.0])
    _, outs = drive(w2, t + 5.0, (True,))
    done = [o for o in outs if isinstance(o, Done)]
    assert w2.phase == "done" and done[0].completed
    assert sorted(w2.sampled) == [2, 3, 4] and len(set(w2.sampled)) == 3
    assert 2 not in [o.target_id for o in outs if isinstance(o, TriggerSampler)]


def test_handover_keeps_a_pause_and_an_idle_walker_idle() -> None:
    pol = policy()
    w = Walker(pol)
    t = to_sampled_t1(w)
    w.pause(t + 1.0, position=[120.0, 0.0])
    res = replan(pol, replan_state(w, (2, 4)), (2, 4))
    w2, out = handover(w, res.policy, t + 2.0, position=[120.0, 0.0])
    assert w2.paused and w2.phase == "moving"
    assert [o.kind for o in out if isinstance(o, Event)] == ["action", "pause"]
    idle, out = handover(Walker(pol), res.policy, 0.0)
    assert idle.phase == "idle" and out == []


# --------------------------------------------------------------------------- the lake, the bench


def _bench() -> Any:
    name = "bench_executor"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, ROOT / "bench" / "executor.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def test_the_lake_replans_within_the_issue_budget_and_the_bench_functions_run() -> None:
    bench = _bench()
    pol = bench.lake_policy()
    r = bench.bench_replan(pol, runs=2)
    assert r["replan_runs"] == 2 and 0 < r["solve_ms_p50"] <= r["replan_ms_max"]
    assert r["replan_ms"] < 1000.0  # the issue's target (~10 ms here)
    st = r["replan_state"]
    assert st["visited"] and st["edge"]["index"] >= 0 and st["nodes"] >= 1
    s = bench.bench_steps(pol, reps=1)
    assert s["walks"] == 2**pol.graph.k and s["steps"] > s["walks"]
    assert 0 < s["step_us_p50"] <= s["step_us_p95"]


# --------------------------------------------------------------------------- the lead-in

# rock-garden-01019 (campaign on 955f9c6): the boat stalled 30 m out on the only edge to
# its targets; the replan left none reachable, and the new policy's return home from the
# start node (the replan state's node) was a leg of one point: the walker said "done"
# with the boat 30 m from home, which then held station beside a rock line and hit it.
LONE: dict[str, Any] = {
    "name": "lone",
    "n_nodes": 2,
    "start": 0,
    "targets": [1],
    "xy": [[0.0, 0.0], [100.0, 0.0]],
    "edges": [{"u": 0, "v": 1, "length": 100.0}],
    "stochastic_edges": [],
    "nodes": [{"kind": "start", "name": "dock"}, {"kind": "target", "name": "T1"}],
}
STALLED_AT = [30.0, 1.0]


def _stalled_on_the_only_edge() -> tuple[Walker, Any]:
    pol = policy(MissionGraph.from_dict(copy.deepcopy(LONE)))
    w = Walker(pol)
    w.start(0.0)
    assert w.phase == "moving"
    st = replan_state(w, (0, 1), STALLED_AT)
    assert st.at == 0 and st.visited == frozenset()
    return w, replan(pol, st, (0, 1))


def test_a_replan_home_from_a_passed_node_takes_the_boat_there_first() -> None:
    w, res = _stalled_on_the_only_edge()
    assert res.unreachable == (1,)
    w2, out = handover(w, res.policy, 120.0, position=STALLED_AT)
    assert w2.phase == "returning" and not [o for o in out if isinstance(o, Done)]
    (path,) = [o for o in out if isinstance(o, PublishPath)]
    assert np.allclose(path.points[0], STALLED_AT) and np.allclose(path.points[-1], [0, 0])
    assert np.hypot(*np.diff(path.points, axis=0).T).max() <= w.params.max_step_m + 1e-9
    assert (path.points[1:-1, 0] < 30.0 + 1e-9).all()  # back the way it came
    # a restart on the way keeps the way home
    back = Walker.restore(res.policy, w2.snapshot(130.0), 131.0)
    cmd = back.current_command()
    assert isinstance(cmd, PublishPath) and np.allclose(cmd.points, path.points)
    done = [o for o in w2.arrived(200.0) if isinstance(o, Done)]
    assert w2.phase == "done" and len(done) == 1
    assert w2.snapshot(201.0)["lead_in"] is None


def test_without_a_position_or_at_the_node_the_replan_home_ends_at_once() -> None:
    w, res = _stalled_on_the_only_edge()
    w2, out = handover(w, res.policy, 120.0)  # no position: nothing to lead in from
    assert w2.phase == "done" and [o for o in out if isinstance(o, Done)]
    w3, out = handover(w, res.policy, 120.0, position=[2.5, 0.0])  # arrived: 3 m
    assert w3.phase == "done" and not [o for o in out if isinstance(o, PublishPath)]
