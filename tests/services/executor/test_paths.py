"""Global paths of policy actions (services/executor/paths.py): geometry from graph edges."""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np
import pytest

from mission.graph import MissionGraph
from mission.pcctp import solve
from mission.policy import Policy, policy_document
from services.executor.paths import (
    action_legs,
    action_path,
    densify,
    known_edge,
    known_route,
    polyline_length,
    project,
    route_path,
    split_at,
)

ROOT = Path(__file__).resolve().parents[3]
LAKE = ROOT / "mission" / "examples" / "lake" / "lake.graph.json"  # edges with ENU paths
HAND_LAKE = ROOT / "mission" / "examples" / "lake.graph.json"  # straight edges only

# Four nodes on a square of 10 m; 0–1 has a bent path, 1–2 is straight, 2–3 is straight and
# stochastic edge 0 joins 0–3 with a bent path; a parallel stochastic edge 1 (0–1) is shorter.
SQUARE: dict[str, Any] = {
    "n_nodes": 4,
    "start": 0,
    "targets": [2],
    "xy": [[0, 0], [10, 0], [10, 10], [0, 10]],
    "edges": [
        {"u": 0, "v": 1, "length": 14.2, "path": [[0, 0], [5, -5], [10, 0]]},
        {"u": 1, "v": 2, "length": 10.0},
        {"u": 2, "v": 3, "length": 10.0},
    ],
    "stochastic_edges": [
        {"u": 3, "v": 0, "length": 12.0, "p_block": 0.5, "path": [[0, 10], [-3, 5], [0, 0]]},
        {"u": 0, "v": 1, "length": 10.0, "p_block": 0.5},
    ],
}


def square(**changes: Any) -> MissionGraph:
    d = copy.deepcopy(SQUARE)
    d.update(changes)
    return MissionGraph.from_dict(d)


def steps(points: np.ndarray) -> np.ndarray:
    return np.hypot(*np.diff(points, axis=0).T)


def on_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray, tol: float = 1e-9) -> bool:
    """Whether p lies on segment a–b (independent of the code under test)."""
    ab, ap = b - a, p - a
    cross = ab[0] * ap[1] - ab[1] * ap[0]
    dot = float(ab @ ap)
    return abs(cross) <= tol * max(1.0, float(ab @ ab)) and -tol <= dot <= float(ab @ ab) + tol


# --------------------------------------------------------------------------- densify


@pytest.mark.parametrize("step", [2.0, 0.7, 5.0])
def test_densify_bounds_the_spacing_and_keeps_every_vertex(step: float) -> None:
    pts = np.array([[0.0, 0.0], [7.0, 0.0], [7.0, 0.5], [7.0, 0.5], [-3.0, 9.0]])
    out = densify(pts, step)
    assert np.all(steps(out) <= step + 1e-9)
    assert np.all(steps(out) > 1e-6)  # the repeated vertex is gone
    for v in pts:  # every input vertex is still there
        assert np.min(np.hypot(*(out - v).T)) < 1e-9
    assert np.array_equal(out[0], pts[0]) and np.array_equal(out[-1], pts[-1])
    # Every new point lies on the original polyline: the length is unchanged.
    length = sum(math.dist(a, b) for a, b in zip(pts[:-1], pts[1:], strict=True))
    assert polyline_length(out) == pytest.approx(length)


def test_densify_of_one_point_and_bad_step() -> None:
    assert densify(np.array([[3.0, 4.0]])).tolist() == [[3.0, 4.0]]
    assert densify(np.array([[3.0, 4.0], [3.0, 4.0]])).tolist() == [[3.0, 4.0]]
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError, match="max_step_m"):
            densify(np.array([[0.0, 0.0], [1.0, 0.0]]), bad)
    with pytest.raises(ValueError, match=r"\(n, 2\)"):
        densify(np.zeros((3, 3)))


# --------------------------------------------------------------------------- edges and routes


def test_edge_path_is_used_and_reversed_when_travelled_backwards() -> None:
    g = square()
    fwd = route_path(g, [0, 1], "AA")  # stochastic 0–1 is A: the bent deterministic edge
    assert np.array_equal(fwd[0], [0, 0]) and np.array_equal(fwd[-1], [10, 0])
    assert np.min(np.hypot(*(fwd - [5, -5]).T)) < 1e-9  # goes through the bend
    assert polyline_length(fwd) == pytest.approx(2 * math.hypot(5, 5))
    back = route_path(g, [1, 0], "AA")
    assert np.allclose(back, fwd[::-1])


def test_a_known_open_stochastic_edge_is_preferred_when_shorter() -> None:
    g = square()
    assert known_edge(g, 0, 1, "AT")[0] == "stochastic edge 1"
    assert known_edge(g, 0, 1, "AU")[0] == "edges[0]"
    straight = route_path(g, [0, 1], "AT")
    assert polyline_length(straight) == pytest.approx(10.0)
    assert np.all(np.abs(straight[:, 1]) < 1e-12)  # on the x axis, not through the bend


def test_via_chain_is_concatenated_without_duplicates_and_densified() -> None:
    g = square()
    pts = route_path(g, [0, 1, 2, 3], "AA")
    assert np.all(steps(pts) <= 2.0 + 1e-9) and np.all(steps(pts) > 1e-6)
    expected = 2 * math.hypot(5, 5) + 10 + 10
    assert polyline_length(pts) == pytest.approx(expected)
    for node in (1, 2):  # each junction appears exactly once
        assert int(np.sum(np.hypot(*(pts - g.xy[node]).T) < 1e-9)) == 1
    # The straight hops lie on their segments.
    i1 = int(np.argmin(np.hypot(*(pts - g.xy[1]).T)))
    i3 = len(pts) - 1
    assert all(
        on_segment(p, g.xy[1], g.xy[2]) or on_segment(p, g.xy[2], g.xy[3]) for p in pts[i1 : i3 + 1]
    )


def test_inconsistent_geometry_is_refused_naming_the_edge() -> None:
    g = square(
        edges=[
            {"u": 0, "v": 1, "length": 14.2, "path": [[0, 0], [5, -5], [10, 7]]},
            *SQUARE["edges"][1:],
        ]
    )
    with pytest.raises(ValueError, match=r"edges\[0\] \(0–1\).*node 1"):
        route_path(g, [0, 1], "AA")
    with pytest.raises(ValueError, match="no known-open edge joins node 0 and node 2"):
        route_path(square(), [0, 2], "AA")
    with pytest.raises(ValueError, match="no known-open edge joins node 3 and node 0"):
        route_path(square(), [3, 0], "UA")  # the stochastic 3–0 is blocked
    no_xy = copy.deepcopy(SQUARE)
    del no_xy["xy"]
    with pytest.raises(ValueError, match=r"edges\[1\] \(1–2\) has no path and the graph has no xy"):
        route_path(MissionGraph.from_dict(no_xy), [1, 2], "AA")
    with pytest.raises(ValueError, match="info"):
        route_path(square(), [0, 1], "A")


def test_known_route_is_a_shortest_known_open_path() -> None:
    g = MissionGraph.load(HAND_LAKE)
    for info in ("AAA", "TTT", "UTA", "TAU"):
        nxg = nx.Graph()
        nxg.add_nodes_from(range(g.n_nodes))
        for e in g.edges:
            nxg.add_edge(e.u, e.v, w=min(e.length, nxg.get_edge_data(e.u, e.v, {"w": 1e18})["w"]))
        for i, e in enumerate(g.stochastic_edges):
            if info[i] == "T":
                w = min(e.length, nxg.get_edge_data(e.u, e.v, {"w": 1e18})["w"])
                nxg.add_edge(e.u, e.v, w=w)
        for src in range(g.n_nodes):
            if not nx.has_path(nxg, src, g.start):
                with pytest.raises(ValueError, match=f"no known-open route from node {src}"):
                    known_route(g, src, g.start, info)
                continue
            want = nx.shortest_path_length(nxg, src, g.start, weight="w")
            route = known_route(g, src, g.start, info)
            assert route[0] == src and route[-1] == g.start
            got = sum(
                known_edge(g, a, b, info)[1].length
                for a, b in zip(route[:-1], route[1:], strict=True)
            )
            assert got == pytest.approx(want)


def test_known_route_refuses_when_cut_off() -> None:
    g = square(edges=[SQUARE["edges"][2]])  # only 2–3 deterministic
    with pytest.raises(ValueError, match="no known-open route from node 2 to node 0"):
        known_route(g, 2, 0, "AA")
    assert known_route(g, 2, 0, "TA") == [2, 3, 0]


# --------------------------------------------------------------------------- projection


def test_project_and_split() -> None:
    pts = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    i, q, s = project(pts, [12.0, 4.0])
    assert i == 1 and np.allclose(q, [10, 4]) and s == pytest.approx(14.0)
    before, after = split_at(pts, [3.0, -1.0])
    assert np.allclose(before, [[0, 0], [3, 0]])
    assert np.allclose(after, [[3, 0], [10, 0], [10, 10]])
    before, after = split_at(pts, [-5.0, 0.0])  # behind the start
    assert np.allclose(before, [[0, 0]]) and np.allclose(after, pts)


# --------------------------------------------------------------------------- policy actions


def or_node(at: int, kind: str, to: int, via: list[int], info: str, eid: int = -1) -> dict:
    return {
        "id": 7,
        "kind": "or",
        "state": {"at": at, "visited": [], "info": info},
        "action": {"kind": kind, "to": to, "via": via, "edge_id": eid, "cost": 0.0},
        "next": None,
    }


def test_attempt_legs_approach_then_crossing() -> None:
    g = square()
    legs = action_legs(g, or_node(1, "attempt", 3, [2], "AA", eid=0))
    assert [leg.kind for leg in legs] == ["route", "crossing"]
    approach, cross = legs
    assert (approach.start, approach.end, approach.edge_id) == (1, 3, -1)
    assert approach.length_m == pytest.approx(20.0)
    assert (cross.start, cross.end, cross.edge_id) == (3, 0, 0)
    assert np.array_equal(cross.points[0], [0, 10]) and np.array_equal(cross.points[-1], [0, 0])
    assert cross.length_m == pytest.approx(2 * math.hypot(3, 5))  # the edge's own path
    whole = action_path(g, or_node(1, "attempt", 3, [2], "AA", eid=0))
    assert polyline_length(whole) == pytest.approx(approach.length_m + cross.length_m)
    # Crossing the same edge the other way: from 0, reversed.
    here = action_legs(g, or_node(0, "attempt", 0, [], "AA", eid=0))
    assert len(here[0].points) == 1  # already at the near end
    assert np.allclose(here[1].points, cross.points[::-1])


def test_bad_actions_are_refused_naming_the_policy_node() -> None:
    g = square()
    with pytest.raises(ValueError, match="policy node 7: .*stochastic edge 0 .*from node 1"):
        action_legs(g, or_node(2, "attempt", 1, [], "AA", eid=0))
    with pytest.raises(
        ValueError, match="policy node 7: no known-open edge joins node 0 and node 2"
    ):
        action_legs(g, or_node(0, "move", 2, [], "AA"))
    with pytest.raises(ValueError, match="policy node 7: malformed"):
        action_legs(g, {"id": 7, "kind": "or", "state": {}})
    with pytest.raises(ValueError, match="policy node 3: .*not an OR node|OR node"):
        action_legs(g, {"id": 3, "kind": "and"})


@pytest.mark.parametrize("graph_file", [LAKE, HAND_LAKE], ids=["lake-paths", "lake-straight"])
def test_every_action_of_the_example_policy_matches_its_stated_cost(graph_file: Path) -> None:
    """The solver's action costs (edge lengths) against the lengths of the built paths.

    The hand-made lake's edge 3–8 (2687 m, no path) stands for a long way round, longer
    than its straight segment (1414 m): actions over it are only checked for their ends.
    """
    g = MissionGraph.load(graph_file)
    long_way = {(3, 8), (8, 3)} if graph_file == HAND_LAKE else set()
    pol = Policy.from_dict(policy_document(g, solve(g)))
    checked = 0
    for node in pol.nodes.values():
        if node["kind"] != "or":
            continue
        legs = action_legs(g, node)
        act = node["action"]
        start = legs[0].points[0]
        assert np.allclose(start, g.xy[node["state"]["at"]])
        assert np.allclose(legs[0].points[-1], g.xy[act["to"]])
        chain = [node["state"]["at"], *act["via"], act["to"]]
        hops = len(chain) - 1
        if not long_way & set(zip(chain[:-1], chain[1:], strict=True)):
            assert legs[0].length_m == pytest.approx(act["cost"], abs=0.06 * hops)
        for leg in legs:
            assert np.all(steps(leg.points) <= 2.0 + 1e-9)
        if act["kind"] == "attempt":
            e = g.stochastic_edges[act["edge_id"]]
            assert legs[1].length_m == pytest.approx(e.length, abs=0.06)
            assert {legs[1].start, legs[1].end} == {e.u, e.v}
        checked += 1
    assert checked >= 10
