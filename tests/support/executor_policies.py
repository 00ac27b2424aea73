"""Small hand-made policies for the executor's tests (importable as
``support.executor_policies``).

``TINY``: dock 0 at the ENU origin, target T1 = node 1 10 m east, target T2 = node 2 5 m
north of T1; deterministic 0–1 (10 m, straight) and 0–2 (the long way round by the south,
a 95 m polyline); stochastic edge 0 a pinch 1–2 (5 m), stochastic edge 1 a windy 0–2
(12 m). The policy: go to T1; attempt the pinch from T1; open → T2 then home via T1;
blocked → back to the dock and attempt the windy edge; open → home over it; blocked → the
long way round to T2 and home the same way. The graph's ENU origin is ``ORIGIN``.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

ORIGIN = {"lat0": 43.0, "lon0": -79.0}
XY = [[0.0, 0.0], [10.0, 0.0], [10.0, 5.0]]
SOUTH = [[0.0, 0.0], [0.0, -40.0], [10.0, -40.0], [10.0, 5.0]]
GRAPH: dict[str, Any] = {
    "name": "tiny",
    "n_nodes": 3,
    "start": 0,
    "targets": [1, 2],
    "xy": XY,
    "origin": ORIGIN,
    "edges": [
        {"u": 0, "v": 1, "length": 10.0},
        {"u": 0, "v": 2, "length": 100.0, "path": SOUTH},
    ],
    "stochastic_edges": [
        {"u": 1, "v": 2, "length": 5.0, "p_block": 0.5, "kind": "pinch"},
        {"u": 0, "v": 2, "length": 12.0, "p_block": 0.25, "kind": "windy"},
    ],
    "nodes": [
        {"kind": "start", "name": "dock"},
        {"kind": "target", "name": "T1"},
        {"kind": "target", "name": "T2"},
    ],
}


def or_node(
    nid: int, at: int, visited: list[int], info: str, kind: str, to: int, nxt: int | None,
    edge_id: int = -1, via: list[int] | None = None, *, cost: float,
) -> dict[str, Any]:  # fmt: skip
    """A policy OR node (DESIGN "Files"); ``cost`` is the length (m) of its route
    ``at → via… → to`` over the graph's edges (mission.policy checks it)."""
    return {
        "id": nid,
        "kind": "or",
        "state": {"at": at, "visited": visited, "info": info},
        "action": {"kind": kind, "to": to, "edge_id": edge_id, "cost": cost, "via": via or []},
        "next": nxt,
    }


def and_node(nid: int, edge_id: int, p: float, t: int, b: int) -> dict[str, Any]:
    """A policy AND node: ``t`` the traversable branch, ``b`` the blocked one."""
    return {"id": nid, "kind": "and", "edge_id": edge_id, "p_traversable": p,
            "traversable": t, "blocked": b}  # fmt: skip


# Expected cost 10 + ½(5 + 15) + ½(5 + 10 + ¾(12 + 12) + ¼(12 + 100 + 100)) = 63 m.
NODES = [
    or_node(0, 0, [], "AA", "move", 1, 1, cost=10.0),
    or_node(1, 1, [1], "AA", "attempt", 1, 2, edge_id=0, cost=0.0),
    and_node(2, 0, 0.5, 3, 4),
    or_node(3, 2, [1, 2], "TA", "home", 0, None, via=[1], cost=15.0),
    or_node(4, 1, [1], "UA", "attempt", 0, 5, edge_id=1, cost=10.0),
    and_node(5, 1, 0.75, 6, 7),
    or_node(6, 2, [1, 2], "UT", "home", 0, None, cost=12.0),
    or_node(7, 0, [1], "UU", "move", 2, 8, cost=100.0),
    or_node(8, 2, [1, 2], "UU", "home", 0, None, cost=100.0),
]
TINY: dict[str, Any] = {
    "version": 1,
    "graph": GRAPH,
    "expected_cost": 63.0,
    "lower_bound": 63.0,
    "solver": {"name": "by-hand", "expansions": 0, "states": 9, "seconds": 0.0},
    "root": 0,
    "nodes": NODES,
}


def tiny(**graph_changes: Any) -> dict[str, Any]:
    """A deep copy of ``TINY`` with ``graph_changes`` applied to its graph."""
    doc = copy.deepcopy(TINY)
    doc["graph"].update(copy.deepcopy(graph_changes))
    return doc


def write_policy(path: Path, doc: dict[str, Any] | None = None) -> Path:
    """Write ``doc`` (default ``TINY``) as a policy file at ``path``; returns ``path``."""
    path.write_text(json.dumps(TINY if doc is None else doc, indent=1))
    return path
