"""Onboard replan: re-solve the PCCTP from the boat's state with a blocked deterministic edge
removed from the mission graph (pure: no bus, no clock).

Source: Huang, Dugmag, Barfoot, Shkurti, "Stochastic Planning for ASV Navigation Using
Satellite Images" (ICRA 2023): the future work of its conclusion (replanning onboard, so
that a graph that turns out wrong in the field — an edge the satellite images showed open
but the boat cannot pass — does not deadlock the mission), solved with the paper's
PCCTP-AO* of Sec. III (``mission.pcctp.solve``) from a mid-mission state x = (a, S, I).

Solving "from a state". ``mission.pcctp.solve(graph, MissionState(at, visited, info))``
already searches from a mid-mission state: ``at`` becomes an extra key node (it need not
be the start, a target or a pinch), ``visited`` is the bitmask of targets already done (they
stay in the graph's target set; the solver just never goes back for them) and ``info`` the
A/T/U letter of every stochastic edge (what the boat has learnt; 'T' edges are used as
known open, 'U' edges never). So neither the start node nor the target set is changed: the
new policy's root OR node has ``state {at, visited, info}`` and its branches end with the
usual ``home`` action to ``graph.start``. The solver counts a target the boat stands on as
visited, so :func:`replan` refuses a state whose ``at`` is a target not in ``visited`` (its
sample would be lost: the walker samples at the *end* of a leg only).

Steps of :func:`replan`:

1. :func:`resolve_edge`: the deterministic edge (an index into ``graph.edges``, or a node
   pair ``(u, v)``: the shortest deterministic edge joining them, the one
   ``services.executor.paths.known_edge`` routes over). A stochastic edge is refused (its
   state is the timer's to decide, or the operator's ``force``).
2. :func:`without_edge`: a copy of the graph without that edge (stochastic edge ids, which
   are indices into ``stochastic_edges``, are unchanged). The removal is recorded in the
   graph's ``replans`` list (an extra top-level key, kept by ``MissionGraph.to_dict``), so
   every later replan and the mission report know which edges were found blocked; the
   benchmark keys ``optimal`` / ``reference`` are dropped (they describe the old graph).
3. ``mission.pcctp.solve`` from the state, within ``SolverConfig.time_limit_s`` (default
   :data:`DEFAULT_TIME_LIMIT_S`); a search cut short is completed by the optimistic-TSP
   baseline (``mission.anytime.anytime_policy``, as ``asv mission solve`` does): the policy
   then executes in every world and its expected cost is an upper bound.
4. The new :class:`mission.policy.Policy` is validated and saved next to the old policy
   file as ``<stem>.replan-<k>.policy.json`` (atomic: :meth:`Policy.save`), ``<stem>`` the
   old file's name without ``.policy.json`` and without an earlier ``.replan-<j>``;
   ``k`` is one more than the largest ``k`` already there (1 for the first replan).
5. Targets that the removal cuts off (not reachable from ``at`` over the deterministic and
   not-known-blocked stochastic edges) are named in :attr:`ReplanResult.lost`; the policy
   gives them up and goes on with the rest (``ReplanResult.summary`` says so).

The state of a walker: :func:`replan_state` derives ``(at, visited, info)`` from a
:class:`services.executor.walker.Walker` (and optionally the boat's ENU position);
:func:`handover` builds the walker of the new policy that continues the mission (same
visited / sampled / skipped targets and edge letters) and returns its first outputs.
Replanning is refused while crossing a stochastic edge (decide the attempt first), while
sampling (the boat is holding station: replan when the sample is done), while going home
after an abort, and when the mission is over. Every refusal is a :class:`ReplanError`
whose message says why. Distances are metres, times milliseconds.
"""

from __future__ import annotations

import dataclasses
import re
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mission.anytime import anytime_policy
from mission.evaluate import initial_info
from mission.graph import MissionGraph
from mission.pcctp import MissionState, SolverConfig, SolverError, solve
from mission.policy import Policy, PolicyError, policy_document
from services.executor.paths import (
    as_points,
    concat,
    densify,
    edge_points,
    known_edge,
    node_xy,
    polyline_length,
    project,
    route_path,
    split_at,
)
from services.executor.walker import SNAPSHOT_VERSION, Event, Output, PublishPath, Walker

DEFAULT_TIME_LIMIT_S = 5.0
"""Wall-clock limit of the onboard search, seconds (the example lake solves in ~10 ms)."""

REPLANS_KEY = "replans"
"""The graph's extra top-level key listing the edges removed by replans, oldest first."""

_REPLAN_SUFFIX = re.compile(r"\.replan-(\d+)$")

EdgeSpec = int | tuple[int, int] | Sequence[int]
"""A deterministic edge: its index in ``graph.edges`` or a node pair ``(u, v)``."""


class ReplanError(ValueError):
    """A replan that cannot be done; the message says why (nothing was written)."""


@dataclass(frozen=True)
class BlockedEdge:
    """The deterministic edge found blocked: ``index`` into the replanned policy's
    ``graph.edges``, its end nodes and its length (m)."""

    index: int
    u: int
    v: int
    length_m: float

    def to_dict(self) -> dict[str, Any]:
        """JSON form ``{"index", "u", "v", "length_m"}``."""
        return {"index": self.index, "u": self.u, "v": self.v, "length_m": self.length_m}


@dataclass(frozen=True)
class ReplanResult:
    """What :func:`replan` did.

    Attributes:
        policy: the new policy (its graph lacks the blocked edge).
        path: where it was saved, or None (no ``policy_path`` given).
        k: the replan's number (``.replan-<k>``); 0 when not saved.
        blocked: the edge removed.
        state: the mission state solved from.
        remaining: targets still to visit at ``state`` (not visited, not the node ``at``).
        unreachable: of them, those cut off from ``at`` in the new graph (given up).
        lost: of ``unreachable``, those the removal cut off (reachable before it).
        expected_cost_m: the new policy's expected cost of the rest of the mission, m.
        exact: the search finished (else the policy was completed by the baseline and
            ``expected_cost_m`` is an upper bound).
        solve_ms: wall time of the search and the policy's construction, ms.
        total_ms: wall time of the whole replan (graph, search, validation, save), ms.
    """

    policy: Policy
    path: Path | None
    k: int
    blocked: BlockedEdge
    state: MissionState
    remaining: tuple[int, ...]
    unreachable: tuple[int, ...]
    lost: tuple[int, ...]
    expected_cost_m: float
    exact: bool
    solve_ms: float
    total_ms: float

    @property
    def summary(self) -> str:
        """One human sentence: the edge, the state, the cost and any target given up."""
        g = self.policy.graph
        b = self.blocked
        text = (
            f"edge {b.u}–{b.v} (edges[{b.index}], {b.length_m:.0f} m) blocked: replanned from "
            f"{_name(g, self.state.at)} with {len(self.remaining)} target(s) to go, expected "
            f"{self.expected_cost_m:.0f} m{'' if self.exact else ' (upper bound)'}"
        )
        if self.unreachable:
            names = ", ".join(_name(g, t) for t in self.unreachable)
            text += f"; unreachable now: {names} — given up, going on with the rest"
        return text

    def event(self) -> Event:
        """The ``executor/events`` record of this replan (kind ``replan``)."""
        return Event(
            "replan",
            self.summary,
            {
                "k": self.k,
                "path": None if self.path is None else str(self.path),
                "edge": self.blocked.to_dict(),
                "at": self.state.at,
                "visited": sorted(self.state.visited),
                "info": self.state.info,
                "remaining": list(self.remaining),
                "unreachable": list(self.unreachable),
                "lost": list(self.lost),
                "expected_cost_m": self.expected_cost_m,
                "exact": self.exact,
                "solve_ms": self.solve_ms,
                "total_ms": self.total_ms,
            },
        )


def _name(graph: MissionGraph, node: int) -> str:
    nodes = graph.nodes
    if nodes is not None and 0 <= node < len(nodes) and nodes[node].get("name"):
        return f"{nodes[node]['name']} (node {node})"
    return f"node {node}"


# --------------------------------------------------------------------------- the graph


def resolve_edge(graph: MissionGraph, edge: EdgeSpec) -> BlockedEdge:
    """The deterministic edge ``edge`` names (an index into ``graph.edges`` or a node pair;
    for a pair the shortest deterministic edge joining the two nodes, first on ties).
    ReplanError for anything else, naming what was given."""
    if isinstance(edge, bool):
        raise ReplanError(f"edge {edge!r} is neither an edge index nor a node pair")
    if isinstance(edge, int | np.integer):
        i = int(edge)
        if not 0 <= i < len(graph.edges):
            raise ReplanError(
                f"edge index {i} is not a deterministic edge (the graph has {len(graph.edges)})"
            )
        e = graph.edges[i]
        return BlockedEdge(i, e.u, e.v, float(e.length))
    try:
        u, v = (int(x) for x in edge)  # type: ignore[union-attr]
    except (TypeError, ValueError) as exc:
        raise ReplanError(f"edge {edge!r} is neither an edge index nor a node pair") from exc
    for x in (u, v):
        if not 0 <= x < graph.n_nodes:
            raise ReplanError(f"node {x} is not a graph node (n_nodes {graph.n_nodes})")
    best: int | None = None
    for i, e in enumerate(graph.edges):
        if {e.u, e.v} == {u, v} and (best is None or e.length < graph.edges[best].length):
            best = i
    if best is None:
        stoch = [i for i, e in enumerate(graph.stochastic_edges) if {e.u, e.v} == {u, v}]
        if stoch:
            raise ReplanError(
                f"{u}–{v} is stochastic edge {stoch[0]}: its state is decided by the timer "
                "(or the operator's force U), not by a replan"
            )
        raise ReplanError(f"no deterministic edge joins node {u} and node {v}")
    e = graph.edges[best]
    return BlockedEdge(best, e.u, e.v, float(e.length))


def without_edge(
    graph: MissionGraph, blocked: BlockedEdge, state: MissionState | None = None
) -> MissionGraph:
    """A copy of ``graph`` without deterministic edge ``blocked.index``, the removal appended
    to its ``replans`` list (with the state replanned from, when given)."""
    edges = graph.edges[: blocked.index] + graph.edges[blocked.index + 1 :]
    extra = {k: v for k, v in graph.extra.items() if k not in ("optimal", "reference")}
    record: dict[str, Any] = {"removed_edge": blocked.to_dict()}
    if graph.edges[blocked.index].path is not None:
        record["removed_edge"]["path"] = [list(p) for p in graph.edges[blocked.index].path]
    if state is not None:
        record["at"] = state.at
        record["visited"] = sorted(state.visited)
        record["info"] = state.info
    extra[REPLANS_KEY] = [*graph.extra.get(REPLANS_KEY, []), record]
    return dataclasses.replace(graph, edges=edges, extra=extra)


def removed_edges(graph: MissionGraph) -> list[dict[str, Any]]:
    """The edges earlier replans removed from ``graph`` (``removed_edge`` records, oldest
    first; ``[]`` for a graph never replanned)."""
    records = graph.extra.get(REPLANS_KEY, [])
    if not isinstance(records, list):
        return []
    return [r["removed_edge"] for r in records if isinstance(r, dict) and "removed_edge" in r]


def reachable(graph: MissionGraph, src: int, info: str) -> set[int]:
    """Nodes reachable from ``src`` over the deterministic edges and the stochastic edges
    not known blocked (letter other than ``U`` in ``info``): the optimistic graph."""
    adj = graph.adjacency()
    seen = {src}
    stack = [src]
    while stack:
        a = stack.pop()
        for arc in adj[a]:
            if arc.edge_id is not None and info[arc.edge_id] == "U":
                continue
            if arc.to not in seen:
                seen.add(arc.to)
                stack.append(arc.to)
    return seen


def _listing(folder: Path) -> list[Path]:
    try:
        return list(folder.iterdir())
    except OSError:
        return []


def replan_path(policy_path: str | Path, k: int | None = None) -> tuple[Path, int]:
    """Where replan ``k`` of the policy at ``policy_path`` goes, and ``k``:
    ``<stem>.replan-<k>.policy.json`` beside it (``k`` None: one more than the largest
    existing; a path given as ``lake.replan-2.policy.json`` has the stem ``lake``)."""
    p = Path(policy_path)
    name = p.name
    stem = name.removesuffix(".json").removesuffix(".policy")
    stem = _REPLAN_SUFFIX.sub("", stem)
    if k is None:
        pat = re.compile(re.escape(stem) + r"\.replan-(\d+)\.policy\.json$")
        found = [int(m.group(1)) for f in _listing(p.parent) if (m := pat.match(f.name))]
        k = max(found, default=0) + 1
    if isinstance(k, bool) or not isinstance(k, int) or k < 1:
        raise ReplanError(f"replan number {k!r} must be an int >= 1")
    return p.parent / f"{stem}.replan-{k}.policy.json", k


# --------------------------------------------------------------------------- the replan


def _check_state(graph: MissionGraph, state: MissionState) -> MissionState:
    if not isinstance(state, MissionState):
        raise ReplanError(f"state must be a MissionState, got {type(state).__name__}")
    at = state.at
    if isinstance(at, bool) or not isinstance(at, int | np.integer):
        raise ReplanError(f"state.at {at!r} is not a node id")
    if not 0 <= at < graph.n_nodes:
        raise ReplanError(f"state.at {at} is not a graph node (n_nodes {graph.n_nodes})")
    targets = set(graph.targets)
    stray = sorted(set(state.visited) - targets)
    if stray:
        raise ReplanError(f"state.visited holds non-target(s) {stray}")
    info = state.info if state.info is not None else "A" * graph.k
    if len(info) != graph.k or not set(info) <= set("ATU"):
        raise ReplanError(
            f"state.info {info!r} must hold one letter A/T/U per stochastic edge ({graph.k})"
        )
    if at in targets and at not in state.visited:
        raise ReplanError(
            f"state.at {_name(graph, at)} is a target not yet visited: the solver would count "
            "it visited and its sample would be lost (sample it first, or replan from the "
            "node before it)"
        )
    return MissionState(int(at), frozenset(int(t) for t in state.visited), info)


def replan(
    policy: Policy,
    state: MissionState,
    blocked: EdgeSpec,
    *,
    policy_path: str | Path | None = None,
    k: int | None = None,
    config: SolverConfig | None = None,
) -> ReplanResult:
    """Re-solve ``policy``'s mission from ``state`` with deterministic edge ``blocked``
    removed (module docstring); with ``policy_path`` (the old policy's file) the new policy
    is saved beside it. ReplanError names the reason when the edge, the state or the search
    is refused (e.g. the boat at ``state.at`` would be cut off from home); nothing is
    written then."""
    t0 = time.perf_counter()
    if not isinstance(policy, Policy):
        raise ReplanError(f"policy must be a mission.policy.Policy, got {type(policy).__name__}")
    g = policy.graph
    st = _check_state(g, state)
    edge = resolve_edge(g, blocked)
    new_graph = without_edge(g, edge, st)
    cfg = config or SolverConfig(time_limit_s=DEFAULT_TIME_LIMIT_S)
    t1 = time.perf_counter()
    try:
        sol = solve(new_graph, st, cfg)
        ap = anytime_policy(new_graph, sol)
        doc = policy_document(new_graph, sol, ap.policy)
    except SolverError as exc:
        raise ReplanError(f"cannot replan without edge {edge.u}–{edge.v}: {exc}") from exc
    solve_ms = (time.perf_counter() - t1) * 1e3
    try:
        new_policy = Policy.from_dict(doc)
    except PolicyError as exc:  # pragma: no cover - the solver's own output
        raise ReplanError(f"the replanned policy is invalid: {exc}") from exc
    out_path, kk = None, 0
    if policy_path is not None:
        out_path, kk = replan_path(policy_path, k)
        try:
            new_policy.save(out_path)
        except (OSError, PolicyError) as exc:
            raise ReplanError(f"cannot save the replanned policy to {out_path}: {exc}") from exc
    sure = initial_info(g)  # an 'A' on a p_block 0 / 1 edge means its known state
    info = "".join(s if c == "A" else c for c, s in zip(st.info or "A" * g.k, sure, strict=True))
    remaining = tuple(t for t in g.targets if t not in st.visited and t != st.at)
    before, after = reachable(g, st.at, info), reachable(new_graph, st.at, info)
    unreachable = tuple(t for t in remaining if t not in after)
    lost = tuple(t for t in unreachable if t in before)
    return ReplanResult(
        policy=new_policy,
        path=out_path,
        k=kk,
        blocked=edge,
        state=st,
        remaining=remaining,
        unreachable=unreachable,
        lost=lost,
        expected_cost_m=float(new_policy.expected_cost),
        exact=sol.status == "ok",
        solve_ms=solve_ms,
        total_ms=(time.perf_counter() - t0) * 1e3,
    )


# --------------------------------------------------------------------------- the walker


def _route(walker: Walker) -> tuple[list[int], str]:
    """The current leg's route nodes ``[at, *via, to]`` and the OR node's info."""
    node = walker.policy.nodes[walker.node_id]  # type: ignore[index]
    st, act = node["state"], node["action"]
    return [int(st["at"]), *(int(x) for x in act.get("via", [])), int(act["to"])], st["info"]


def replan_state(walker: Walker, blocked: EdgeSpec, position: Any = None) -> MissionState:
    """The state to replan from when ``blocked`` (a deterministic edge) is found blocked.

    ``visited`` and ``info`` are the walker's (``visited`` includes skipped targets; the
    edge letters are what the boat has learnt). ``at`` is a node of the current leg's route
    ``at → via… → to`` (all known open, so the boat can get there): the near node of the
    blocked hop when the edge is a hop of the route (and ahead of ``position`` (ENU m) when
    given); else the last route node the boat has passed (with ``position``) or the leg's
    start (without). A target not yet visited is never chosen (the walker samples at leg ends
    only): the route is walked back to the node before it. Idle (not started): the policy's
    root state. Refused (ReplanError) while attempting, sampling, returning after an abort
    and when the mission is over.
    """
    g = walker.policy.graph
    edge = resolve_edge(g, blocked)
    info = "".join(walker.edges)
    visited = frozenset(walker.visited)
    phase = walker.phase
    if phase == "idle":
        root = walker.policy.nodes[walker.policy.root]["state"]
        return MissionState(int(root["at"]), frozenset(root["visited"]) | visited, info)
    if phase in ("done", "aborted"):
        raise ReplanError(f"the mission is over (phase {phase})")
    if phase == "attempting":
        raise ReplanError(
            "crossing a stochastic edge: decide the attempt first (its timer or force), then replan"
        )
    if phase == "sampling":
        raise ReplanError("sampling (holding station): replan once the sample is done")
    if walker.snapshot().get("aborting"):
        raise ReplanError("returning home after an abort (over known-open edges): no replan")
    route, node_info = _route(walker)
    tol = walker.params.endpoint_tol_m
    # The route's hops and the arc length (m) of each route node along the leg's path.
    hops = [(a, b) for a, b in zip(route[:-1], route[1:], strict=True) if a != b]
    nodes = [route[0]] + [b for _, b in hops]
    arc = [0.0]
    hop_of_edge: int | None = None
    for i, (a, b) in enumerate(hops):
        ref = known_edge(g, a, b, node_info)
        if ref[0] == f"edges[{edge.index}]" and hop_of_edge is None:
            hop_of_edge = i
        arc.append(arc[-1] + polyline_length(edge_points(g, ref, a, tol)))
    passed: int | None = None
    if position is not None:
        pos = as_points(np.reshape(np.asarray(position, dtype=np.float64), (1, 2)), "position")
        s = project(route_path(g, route, node_info, endpoint_tol_m=tol), pos[0])[2]
        passed = max(i for i, a in enumerate(arc) if a <= s + 1e-6)
    if hop_of_edge is not None and (passed is None or hop_of_edge >= passed):
        idx = hop_of_edge
    elif passed is not None:
        idx = passed
    else:
        idx = 0
    targets = set(g.targets)
    while idx > 0 and nodes[idx] in targets and nodes[idx] not in visited:
        idx -= 1
    return MissionState(nodes[idx], visited, info)


def way_back(old: Walker, position: Any, node: Any) -> np.ndarray | None:
    """The way (n x 2 ENU m) from the boat at ``position`` back along ``old``'s current
    path to its point nearest ``node`` (the replanned root's node, a node of that path
    the boat has passed: :func:`replan_state`), densified; None without a position or a
    path, or when the boat is within ``goal_tolerance_m`` (the arrival radius of every
    published path) of the node already."""
    cmd = old.current_command()
    if position is None or not isinstance(cmd, PublishPath) or len(cmd.points) < 2:
        return None
    pos = np.reshape(np.asarray(position, float), 2)
    end = np.reshape(np.asarray(node, float), 2)
    if float(np.hypot(*(pos - end))) <= old.params.goal_tolerance_m:
        return None
    before, _ = split_at(cmd.points, pos)
    back, _ = split_at(before[::-1], end)
    return densify(concat([pos[None], back, end[None]]), old.params.max_step_m)


def handover(
    old: Walker, new_policy: Policy, t: float, position: Any = None
) -> tuple[Walker, list[Output]]:
    """The walker of ``new_policy`` (from :func:`replan`) continuing ``old``'s mission at
    clock time ``t`` (s), and its first outputs (the root's action event and path).

    It keeps ``old``'s visited / sampled / skipped targets, edge letters, last event and
    revision; an idle ``old`` gives an idle walker (start it as usual). When ``old`` was
    paused the new walker pauses at once (at ``position`` ENU m, when given). With
    ``position`` (not paused) the way back from it to the new root's node
    (:func:`way_back`) is the new walker's lead-in (``Walker.start``): a replan that
    leaves only the way home from a node the boat has passed takes the boat there, not
    "done" where it is. The new walker's ``start`` event is dropped (the caller records
    the replan event instead).
    ValueError (from :meth:`Walker.restore`) when the new policy does not fit the state.
    """
    snap = {
        "version": SNAPSHOT_VERSION,
        "t": float(t),
        "phase": "idle",
        "node": None,
        "leg": 0,
        "paused": False,
        "pause_point": None,
        "edges": "".join(old.edges),
        "visited": list(old.visited),
        "sampled": list(old.sampled),
        "skipped": list(old.skipped),
        "timer": None,
        "limit_s": 0.0,
        "outcome": None,
        "sample": None,
        "abort_path": None,
        "aborting": False,
        "last_event": old.last_event,
        "revision": old.revision,
    }
    w = Walker.restore(new_policy, snap, t, old.params)
    if old.phase == "idle":
        return w, []
    at = int(new_policy.nodes[new_policy.root]["state"]["at"])
    lead = way_back(old, position, node_xy(new_policy.graph, at))
    out = [o for o in w.start(t, lead_in=lead) if not (isinstance(o, Event) and o.kind == "start")]
    if old.paused:
        out += w.pause(t, position)
    return w, out
