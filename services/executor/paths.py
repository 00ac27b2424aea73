"""Global paths of policy actions from the mission graph's edge geometry (pure numpy).

Source: Huang, Dugmag, Barfoot, Shkurti, "Stochastic Planning for ASV Navigation Using
Satellite Images" (ICRA 2023), Sec. "Stochastic Edge Disambiguation": the executor
follows the policy action by action and hands the local planner the global path of the
current action, built from the graph (DESIGN "Files": geometry is by reference to graph
edges, not copied per policy node).

An OR node ``{state {at, visited, info}, action {kind, to, via, edge_id}}`` of a policy
(``mission.policy``) moves the boat ``at → via[0] → … → to`` over known-open edges
(deterministic edges and stochastic edges whose letter in ``info`` is ``T``); an
``attempt`` then crosses stochastic edge ``edge_id`` from ``to`` to its other end. Each
hop ``a → b`` uses the shortest such edge joining ``a`` and ``b`` (as the solver's
``mission.distances.Distances.known_graph`` does); its geometry is the edge's ``path``
polyline (reversed when travelled ``v → u``) when present, else the straight segment
between the nodes' ENU positions (``MissionGraph.xy``). Hops are concatenated without
repeating their shared node and the result is densified so that consecutive points are
at most ``max_step_m`` (2 m) apart. All coordinates are ENU metres about the mission
origin; every inconsistency raises :class:`ValueError` naming the node or edge.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from mission.evaluate import known_open, shortest_open
from mission.graph import Edge, MissionGraph, StochasticEdge

DEFAULT_MAX_STEP_M = 2.0
"""Largest distance between consecutive points of a published path, metres."""

DEFAULT_ENDPOINT_TOL_M = 1.0
"""Largest distance between an edge ``path``'s end and its node's ``xy``, metres."""

SAME_POINT_M = 1e-6
"""Consecutive points closer than this (metres) are one point."""

INFO_LETTERS = frozenset("ATU")


# --------------------------------------------------------------------------- polylines


def as_points(points: Any, where: str = "points") -> np.ndarray:
    """``points`` as a float64 ``(n, 2)`` array (n >= 1) of finite ENU metres."""
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 1:
        raise ValueError(f"{where}: expected an (n, 2) array of [x, y], got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{where}: non-finite coordinates")
    return arr


def drop_repeats(points: np.ndarray, tol_m: float = SAME_POINT_M) -> np.ndarray:
    """``points`` without consecutive duplicates (closer than ``tol_m`` metres)."""
    pts = as_points(points)
    if len(pts) < 2:
        return pts.copy()
    step = np.hypot(*np.diff(pts, axis=0).T)
    keep = np.concatenate([[True], step >= tol_m])
    return pts[keep]


def polyline_length(points: np.ndarray) -> float:
    """Length of a polyline, metres (0 for a single point)."""
    pts = as_points(points)
    return float(np.hypot(*np.diff(pts, axis=0).T).sum()) if len(pts) > 1 else 0.0


def densify(points: np.ndarray, max_step_m: float = DEFAULT_MAX_STEP_M) -> np.ndarray:
    """Insert evenly spaced points so that consecutive points are <= ``max_step_m`` apart.

    Every input vertex is kept (consecutive duplicates dropped first); a segment of
    length ``L`` is cut into ``ceil(L / max_step_m)`` equal pieces.
    """
    if not (math.isfinite(max_step_m) and max_step_m > 0):
        raise ValueError(f"max_step_m {max_step_m} must be a finite number > 0")
    pts = drop_repeats(points)
    if len(pts) < 2:
        return pts
    out = [pts[:1]]
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        n = max(1, math.ceil(float(np.hypot(*(b - a))) / max_step_m - 1e-9))
        s = np.arange(1, n + 1, dtype=np.float64)[:, None] / n
        out.append(a + s * (b - a))
    res = np.concatenate(out)
    res[-1] = pts[-1]  # exact end point
    return res


def concat(parts: Sequence[np.ndarray]) -> np.ndarray:
    """Join polylines end to start; a shared junction point appears once."""
    if not parts:
        raise ValueError("concat: no polylines")
    return drop_repeats(np.concatenate([as_points(p) for p in parts]))


def project(points: np.ndarray, position: Any) -> tuple[int, np.ndarray, float]:
    """Closest point of the polyline to ``position`` (ENU m).

    Returns ``(i, q, s)``: the segment index ``i`` (``q`` lies on ``points[i] →
    points[i + 1]``; 0 for a single point), the closest point ``q`` and its arc length
    ``s`` in metres from the polyline's start.
    """
    pts = as_points(points)
    p = as_points(np.reshape(np.asarray(position, dtype=np.float64), (1, 2)), "position")[0]
    if len(pts) == 1:
        return 0, pts[0].copy(), 0.0
    a, b = pts[:-1], pts[1:]
    ab = b - a
    seg = np.hypot(ab[:, 0], ab[:, 1])
    u = np.clip(((p - a) * ab).sum(axis=1) / np.maximum(seg * seg, 1e-12), 0.0, 1.0)
    q = a + u[:, None] * ab
    d = np.hypot(*(q - p).T)
    i = int(np.argmin(d))
    s = float(np.concatenate([[0.0], np.cumsum(seg)])[i] + u[i] * seg[i])
    return i, q[i].copy(), s


def split_at(points: np.ndarray, position: Any) -> tuple[np.ndarray, np.ndarray]:
    """Cut a polyline at the projection of ``position``: (travelled part, remaining part).

    Both parts contain the projected point (the travelled part as its last point, the
    remaining part as its first).
    """
    pts = as_points(points)
    i, q, _ = project(pts, position)
    before = drop_repeats(np.vstack([pts[: i + 1], q]))
    after = drop_repeats(np.vstack([q, pts[i + 1 :]]))
    return before, after


# --------------------------------------------------------------------------- the graph


def node_xy(graph: MissionGraph, node: int) -> np.ndarray:
    """ENU position (m) of a graph node, from ``graph.xy``."""
    if not 0 <= node < graph.n_nodes:
        raise ValueError(f"node {node} is not a graph node (n_nodes {graph.n_nodes})")
    if graph.xy is None:
        raise ValueError(f"node {node}: the graph has no xy (ENU node positions)")
    return np.asarray(graph.xy[node], dtype=np.float64).copy()


def _check_info(graph: MissionGraph, info: str) -> None:
    if len(info) != graph.k or not set(info) <= INFO_LETTERS:
        raise ValueError(
            f"info {info!r} must hold one letter A/T/U per stochastic edge ({graph.k})"
        )


EdgeRef = tuple[str, Edge | StochasticEdge]
"""An edge with its label (``"edges[3]"`` or ``"stochastic edge 1"``) for messages."""


def known_links(graph: MissionGraph, info: str) -> list[EdgeRef]:
    """The known-open edges under ``info``: every deterministic edge, then each stochastic
    edge whose letter is ``T``."""
    _check_info(graph, info)
    links: list[EdgeRef] = [(f"edges[{i}]", e) for i, e in enumerate(graph.edges)]
    links += [
        (f"stochastic edge {i}", e) for i, e in enumerate(graph.stochastic_edges) if info[i] == "T"
    ]
    return links


def known_edge(graph: MissionGraph, u: int, v: int, info: str) -> EdgeRef:
    """The shortest known-open edge joining ``u`` and ``v`` (first in file order on ties)."""
    best: EdgeRef | None = None
    for label, e in known_links(graph, info):
        if {e.u, e.v} == {u, v} and (best is None or e.length < best[1].length):
            best = (label, e)
    if best is None:
        raise ValueError(f"no known-open edge joins node {u} and node {v} (info {info!r})")
    return best


def known_route(graph: MissionGraph, src: int, dst: int, info: str) -> list[int]:
    """Node ids ``[src, …, dst]`` of a shortest path over the known-open edges (metres of
    edge ``length``; :func:`mission.evaluate.shortest_open`, the route the policy's own
    evaluation takes). ValueError when there is none."""
    for x in (src, dst):
        if not 0 <= x < graph.n_nodes:
            raise ValueError(f"node {x} is not a graph node (n_nodes {graph.n_nodes})")
    cost, route = shortest_open(graph, known_open(info), src, dst)
    if math.isinf(cost):
        raise ValueError(f"no known-open route from node {src} to node {dst} (info {info!r})")
    return route


def edge_points(
    graph: MissionGraph,
    ref: EdgeRef,
    frm: int,
    endpoint_tol_m: float = DEFAULT_ENDPOINT_TOL_M,
) -> np.ndarray:
    """The polyline (ENU m, not densified) of an edge travelled from its end ``frm``.

    The edge's ``path`` when present (its ends must lie within ``endpoint_tol_m`` of the
    nodes' ``xy`` when the graph has positions), else the straight segment between the
    two nodes' positions.
    """
    label, e = ref
    if frm not in (e.u, e.v):
        raise ValueError(f"{label} ({e.u}–{e.v}) does not start at node {frm}")
    to = e.v if frm == e.u else e.u
    if e.path is None:
        if graph.xy is None:
            raise ValueError(f"{label} ({e.u}–{e.v}) has no path and the graph has no xy")
        return np.vstack([node_xy(graph, frm), node_xy(graph, to)])
    pts = as_points(e.path, f"{label}: path")
    if frm == e.v:
        pts = pts[::-1].copy()
    if graph.xy is not None:
        for end, node in ((pts[0], frm), (pts[-1], to)):
            gap = float(np.hypot(*(end - node_xy(graph, node))))
            if gap > endpoint_tol_m:
                raise ValueError(
                    f"{label} ({e.u}–{e.v}): path end {end.tolist()} is {gap:.2f} m from "
                    f"node {node} at {node_xy(graph, node).tolist()} "
                    f"(tolerance {endpoint_tol_m} m)"
                )
    return pts


def route_path(
    graph: MissionGraph,
    nodes: Sequence[int],
    info: str,
    max_step_m: float = DEFAULT_MAX_STEP_M,
    endpoint_tol_m: float = DEFAULT_ENDPOINT_TOL_M,
) -> np.ndarray:
    """The densified path (ENU m) along consecutive graph nodes over known-open edges.

    A single node (or a node repeated) gives its one-point path; a hop ``a → a`` is
    skipped.
    """
    if not nodes:
        raise ValueError("route_path: no nodes")
    hops = [(a, b) for a, b in zip(nodes[:-1], nodes[1:], strict=True) if a != b]
    if not hops:
        return node_xy(graph, nodes[0])[None, :]
    parts = [edge_points(graph, known_edge(graph, a, b, info), a, endpoint_tol_m) for a, b in hops]
    return densify(concat(parts), max_step_m)


def crossing_path(
    graph: MissionGraph,
    edge_id: int,
    frm: int,
    max_step_m: float = DEFAULT_MAX_STEP_M,
    endpoint_tol_m: float = DEFAULT_ENDPOINT_TOL_M,
) -> np.ndarray:
    """The densified path (ENU m) of stochastic edge ``edge_id`` crossed from its end ``frm``."""
    if not 0 <= edge_id < graph.k:
        raise ValueError(f"edge_id {edge_id} is not a stochastic edge id (k {graph.k})")
    ref = (f"stochastic edge {edge_id}", graph.stochastic_edges[edge_id])
    return densify(edge_points(graph, ref, frm, endpoint_tol_m), max_step_m)


# --------------------------------------------------------------------------- actions


@dataclass(frozen=True)
class Leg:
    """One published path of an action.

    Attributes:
        kind: ``"route"`` (a move, a return home, or the approach of an attempt: over
            known-open edges) or ``"crossing"`` (the attempt of a stochastic edge).
        start, end: graph node ids where the leg starts and ends.
        points: ``(n, 2)`` ENU metres, densified; one point when ``start == end``.
        edge_id: the stochastic edge crossed, or -1 for a route.
    """

    kind: Literal["route", "crossing"]
    start: int
    end: int
    points: np.ndarray
    edge_id: int = -1

    @property
    def length_m(self) -> float:
        """Length of the leg's polyline, metres."""
        return polyline_length(self.points)


def action_legs(
    graph: MissionGraph,
    node: Mapping[str, Any],
    max_step_m: float = DEFAULT_MAX_STEP_M,
    endpoint_tol_m: float = DEFAULT_ENDPOINT_TOL_M,
) -> list[Leg]:
    """The legs of a policy OR node's action.

    ``move`` and ``home``: one route leg ``at → via… → to``. ``attempt``: the approach
    route ``at → via… → to`` (one point when the boat is already at ``to``), then the
    crossing of ``edge_id`` from ``to`` to its other end. ValueError names the policy node.
    """
    nid = node.get("id", "?")
    try:
        if node.get("kind") != "or":
            raise ValueError(f"a {node.get('kind')!r} node has no action (expected an OR node)")
        st, act = node["state"], node["action"]
        at, to, kind = int(st["at"]), int(act["to"]), act["kind"]
        via = [int(x) for x in act.get("via", [])]
        info = str(st["info"])
        route = Leg(
            "route", at, to, route_path(graph, [at, *via, to], info, max_step_m, endpoint_tol_m)
        )
        if kind in ("move", "home"):
            return [route]
        if kind != "attempt":
            raise ValueError(f"unknown action kind {kind!r}")
        eid = int(act["edge_id"])
        if not 0 <= eid < graph.k:
            raise ValueError(f"edge_id {eid} is not a stochastic edge id (k {graph.k})")
        e = graph.stochastic_edges[eid]
        if to not in (e.u, e.v):
            raise ValueError(f"attempt of stochastic edge {eid} ({e.u}–{e.v}) from node {to}")
        far = e.v if to == e.u else e.u
        cross = Leg(
            "crossing", to, far, crossing_path(graph, eid, to, max_step_m, endpoint_tol_m), eid
        )
        return [route, cross]
    except (KeyError, TypeError) as exc:
        raise ValueError(f"policy node {nid}: malformed OR node ({exc!r})") from exc
    except ValueError as exc:
        raise ValueError(f"policy node {nid}: {exc}") from exc


def action_path(
    graph: MissionGraph,
    node: Mapping[str, Any],
    max_step_m: float = DEFAULT_MAX_STEP_M,
    endpoint_tol_m: float = DEFAULT_ENDPOINT_TOL_M,
) -> np.ndarray:
    """The whole path (ENU m, densified) of a policy OR node's action: its legs joined
    (for an attempt: the approach and the crossing, as if the edge were open)."""
    return concat([leg.points for leg in action_legs(graph, node, max_step_m, endpoint_tol_m)])
