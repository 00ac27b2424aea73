"""Policy and strategy evaluation: exact expectations over every world of the stochastic edges.

Source: Huang, Dugmag, Barfoot, Shkurti, "Stochastic Planning for ASV Navigation Using
Satellite Images" (ICRA 2023), Sec. "Simulations": the expected distance of a policy or
an online strategy over the distribution of stochastic edge states.

A *world* is one realisation of the k stochastic edges, a ``tuple[bool, ...]`` of length k
(``True`` = traversable). The functions here are pure and independent of the solver: they walk
a policy DAG (the ``nodes`` list of ``mission.pcctp.Solution.policy()``) or an online
:class:`Strategy` in one world, re-deriving every travel cost from the graph, and sum over all
worlds weighted by their probability. All distances are in metres.

Semantics (``../shared/bench/README.md``, ``docs/architecture.md`` "Mission planner"): the boat
starts at ``graph.start`` with every edge ambiguous except ``p_block == 0`` edges (known open)
and ``p_block == 1`` edges (known blocked). It moves over the *known-open* graph (deterministic
edges plus edges known traversable) along shortest paths; a move marks only its destination as
visited. Attempting an ambiguous edge from one of its endpoints costs its ``length`` and lands
on the other endpoint (marked if a target) when the world has it traversable, or costs its
``blocked_cost`` and leaves the boat in place when blocked. The run must end at the start with
every target reachable from the start in the world's open graph (deterministic + traversable
stochastic edges) visited; targets cut off are given up.

The *privileged* (clairvoyant) cost of a world is the shortest closed walk from the start
through every reachable target on the world's open graph (Held–Karp); no policy can do better in
that world, so the regret ``run - privileged`` is >= 0.
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from mission.graph import MissionGraph

__all__ = [
    "Action",
    "Outcome",
    "Regret",
    "Strategy",
    "World",
    "all_worlds",
    "expected_cost",
    "expected_regret",
    "expected_strategy_cost",
    "initial_info",
    "open_ids",
    "privileged_cost",
    "run_policy",
    "run_strategy",
    "scenario_worlds",
    "worlds",
]

World = tuple[bool, ...]
"""State of each stochastic edge, by edge id: ``True`` traversable, ``False`` blocked."""

Action = tuple[Any, ...]
"""An online action: ``("move", node)``, ``("attempt", edge_id, from_node)`` or ``("home",)``."""

COST_TOL = 1e-6
"""Absolute tolerance (metres) between a stated travel cost and the recomputed one."""


@dataclass
class Outcome:
    """One run of a policy or strategy in one world.

    Attributes:
        distance: total distance travelled, metres (travel plus attempt costs).
        visited: the targets visited.
        path: graph node ids the boat was at, in order (start first; a blocked attempt
            repeats nothing: the boat stays).
        ok: the run was valid: consistent costs and states, ended at the start by a home
            action, and every target reachable in the world was visited.
        error: why ``ok`` is false, else ``None``.
    """

    distance: float
    visited: frozenset[int]
    path: list[int] = field(default_factory=list)
    ok: bool = True
    error: str | None = None


@dataclass
class Regret:
    """Regret of a policy against the clairvoyant tour, metres.

    Attributes:
        expected: E[run - privileged] over the worlds.
        worst: max over worlds (of non-zero probability) of run - privileged.
        worst_world: a world attaining ``worst``.
    """

    expected: float
    worst: float
    worst_world: World | None


class Strategy(Protocol):
    """An online strategy: picks the next action from what the boat knows.

    ``info`` is a string with one letter per stochastic edge: ``A`` ambiguous, ``T`` known
    traversable, ``U`` known blocked. ``visited`` holds the targets visited so far.
    """

    def decide(
        self, graph: MissionGraph, at: int, visited: frozenset[int], info: str
    ) -> Action:  # pragma: no cover - protocol
        """The next action: ``("move", node)``, ``("attempt", edge_id, from_node)`` or
        ``("home",)``."""
        ...


# --------------------------------------------------------------------------- worlds


def _world_probability(world: World, p_block: Sequence[float]) -> float:
    prob = 1.0
    for is_open, p in zip(world, p_block, strict=True):
        prob *= (1.0 - p) if is_open else p
    return prob


def all_worlds(graph: MissionGraph) -> Iterator[tuple[World, float]]:
    """Yield ``(world, probability)`` for the 2^k worlds, edges blocked independently.

    Uses each edge's own ``p_block``; worlds of probability zero (e.g. a ``p_block == 0``
    edge blocked) are skipped, so the yielded probabilities sum to 1.
    """
    ps = [e.p_block for e in graph.stochastic_edges]
    for world in itertools.product((True, False), repeat=len(ps)):
        prob = _world_probability(world, ps)
        if prob > 0.0:
            yield world, prob


def scenario_worlds(graph: MissionGraph) -> Iterator[tuple[World, float]]:
    """Yield ``(world, probability)`` under the graph's scenario mixture.

    probability = sum_s (weight_s / sum of weights) * prod_e P_s(edge e state); worlds of
    probability zero are skipped. A graph without scenarios falls back to :func:`all_worlds`.
    """
    if not graph.scenarios:
        yield from all_worlds(graph)
        return
    total = sum(s.weight for s in graph.scenarios)
    mixture = [(s.weight / total, s.p_block) for s in graph.scenarios if s.weight > 0]
    for world in itertools.product((True, False), repeat=graph.k):
        prob = sum(w * _world_probability(world, ps) for w, ps in mixture)
        if prob > 0.0:
            yield world, prob


def worlds(graph: MissionGraph) -> Iterator[tuple[World, float]]:
    """:func:`scenario_worlds` when the graph has scenarios, else :func:`all_worlds`."""
    return scenario_worlds(graph) if graph.scenarios else all_worlds(graph)


# --------------------------------------------------------------------------- graph helpers


def _marginal_p_block(graph: MissionGraph) -> list[float]:
    """Each edge's blocking probability: its own ``p_block``, or the scenario mixture's."""
    if not graph.scenarios:
        return [e.p_block for e in graph.stochastic_edges]
    total = sum(s.weight for s in graph.scenarios)
    return [sum(s.weight * s.p_block[i] for s in graph.scenarios) / total for i in range(graph.k)]


def initial_info(graph: MissionGraph) -> str:
    """The info string at the start: ``T`` for a surely open edge (p_block 0), ``U`` for a
    surely blocked one (p_block 1), else ``A``; with scenarios, by the mixture's marginal."""
    return "".join("T" if p == 0.0 else "U" if p == 1.0 else "A" for p in _marginal_p_block(graph))


def _normalise_info(graph: MissionGraph, info: str) -> str:
    """An ``A`` on a sure edge (p_block 0 or 1) means the known state: rewrite it so."""
    sure = initial_info(graph)
    return "".join(s if c == "A" and s != "A" else c for c, s in zip(info, sure, strict=True))


def settle_info(graph: MissionGraph, info: str) -> str:
    """With scenarios, an ``A`` edge whose posterior p_block given the observed letters is 0
    or 1 is as good as known (the solver and the oracle settle it the same way)."""
    if not graph.scenarios:
        return info
    like = []
    for sc in graph.scenarios:
        w = sc.weight
        for c, p in zip(info, sc.p_block, strict=True):
            w *= (1.0 - p) if c == "T" else p if c == "U" else 1.0
        like.append(w)
    total = sum(like)
    if total <= 0.0:
        return info
    out = []
    for i, c in enumerate(info):
        if c == "A":
            pb = sum(w * sc.p_block[i] for w, sc in zip(like, graph.scenarios, strict=True))
            pb /= total
            c = "T" if pb <= 0.0 else "U" if pb >= 1.0 else "A"
        out.append(c)
    return "".join(out)


def open_ids(world: World) -> frozenset[int]:
    """Ids of the stochastic edges traversable in ``world``."""
    return frozenset(i for i, is_open in enumerate(world) if is_open)


def known_open(info: str) -> frozenset[int]:
    """The stochastic edge ids an info string (one of A/T/U per edge) marks traversable."""
    return frozenset(i for i, c in enumerate(info) if c == "T")


def _dijkstra(
    graph: MissionGraph, stochastic_open: frozenset[int], src: int
) -> tuple[list[float], list[int]]:
    """Shortest distances (metres) and predecessors from ``src`` over the deterministic edges
    plus the stochastic edges in ``stochastic_open``. Unreachable: ``inf`` / ``-1``."""
    adj = graph.adjacency()
    dist = [math.inf] * graph.n_nodes
    prev = [-1] * graph.n_nodes
    dist[src] = 0.0
    heap = [(0.0, src)]
    while heap:
        d, a = heapq.heappop(heap)
        if d > dist[a]:
            continue
        for arc in adj[a]:
            if arc.edge_id is not None and arc.edge_id not in stochastic_open:
                continue
            nd = d + arc.length
            if nd < dist[arc.to]:
                dist[arc.to] = nd
                prev[arc.to] = a
                heapq.heappush(heap, (nd, arc.to))
    return dist, prev


def shortest_open(
    graph: MissionGraph, stochastic_open: frozenset[int], src: int, dst: int
) -> tuple[float, list[int]]:
    """Length (metres) and node path ``src .. dst`` of a shortest path; ``inf, []`` if none."""
    dist, prev = _dijkstra(graph, stochastic_open, src)
    if math.isinf(dist[dst]):
        return math.inf, []
    path = [dst]
    while path[-1] != src:
        path.append(prev[path[-1]])
    return dist[dst], path[::-1]


def _reachable(graph: MissionGraph, stochastic_open: frozenset[int], src: int) -> set[int]:
    dist, _ = _dijkstra(graph, stochastic_open, src)
    return {v for v, d in enumerate(dist) if not math.isinf(d)}


def _check_world(graph: MissionGraph, world: World) -> str | None:
    if len(world) != graph.k:
        return f"world has {len(world)} entries for {graph.k} stochastic edges"
    for i, (is_open, p) in enumerate(zip(world, _marginal_p_block(graph), strict=True)):
        if (p == 0.0 and not is_open) or (p == 1.0 and is_open):
            return f"world contradicts stochastic edge {i} (p_block {p:g})"
    return None


class _Run:
    """Mutable state of one run: position, visited targets, info letters, distance, path."""

    def __init__(self, graph: MissionGraph, world: World) -> None:
        self.graph = graph
        self.world = world
        self.targets = frozenset(graph.targets)
        self.at = graph.start
        self.visited: set[int] = set()
        self.info = list(initial_info(graph))
        self.distance = 0.0
        self.path = [graph.start]

    def info_str(self) -> str:
        return "".join(self.info)

    def arrive(self, node: int) -> None:
        if node in self.targets:
            self.visited.add(node)

    def travel(self, dst: int, stated: float | None = None) -> str | None:
        """Go to ``dst`` over the known-open graph; checks ``stated`` cost if given."""
        cost, nodes = shortest_open(self.graph, known_open(self.info_str()), self.at, dst)
        if math.isinf(cost):
            return f"node {dst} is not reachable from {self.at} over known-open edges"
        if stated is not None:
            if not math.isfinite(stated) or abs(stated - cost) > COST_TOL + 1e-9 * abs(cost):
                return (
                    f"travel {self.at} -> {dst} stated cost {stated!r} but the shortest "
                    f"known-open path is {cost!r}"
                )
            self.distance += stated
        else:
            self.distance += cost
        self.path.extend(nodes[1:])
        self.at = dst
        self.arrive(dst)
        return None

    def attempt(self, edge_id: int) -> tuple[bool | None, str | None]:
        """Attempt ambiguous ``edge_id`` from the current node; resolves it by the world."""
        if not 0 <= edge_id < self.graph.k:
            return None, f"attempt of unknown stochastic edge {edge_id}"
        e = self.graph.stochastic_edges[edge_id]
        if self.at not in (e.u, e.v):
            return None, f"attempt of edge {edge_id} from node {self.at}, not an endpoint"
        if self.info[edge_id] != "A":
            return None, f"attempt of edge {edge_id} already known {self.info[edge_id]}"
        if self.world[edge_id]:
            self.info[edge_id] = "T"
            self.info = list(settle_info(self.graph, self.info_str()))
            self.distance += e.length
            self.at = e.v if self.at == e.u else e.u
            self.path.append(self.at)
            self.arrive(self.at)
            return True, None
        self.info[edge_id] = "U"
        self.info = list(settle_info(self.graph, self.info_str()))
        self.distance += e.blocked_cost
        return False, None

    def finish_error(self) -> str | None:
        """Error if the run did not end at the start with every reachable target visited."""
        if self.at != self.graph.start:
            return f"run ends at node {self.at}, not at the start {self.graph.start}"
        reach = _reachable(self.graph, open_ids(self.world), self.graph.start)
        missed = sorted(t for t in self.graph.targets if t in reach and t not in self.visited)
        if missed:
            return f"reachable target(s) {missed} not visited"
        return None

    def outcome(self, error: str | None) -> Outcome:
        return Outcome(
            distance=self.distance,
            visited=frozenset(self.visited),
            path=self.path,
            ok=error is None,
            error=error,
        )


# --------------------------------------------------------------------------- policies


def _check_state(run: _Run, node: dict[str, Any]) -> str | None:
    """Error if the OR node's stated state disagrees with the run's actual state."""
    state = node.get("state")
    if state is None:
        return None
    nid = node.get("id")
    if state.get("at", run.at) != run.at:
        return f"OR node {nid}: state at {state['at']} but the boat is at {run.at}"
    if "visited" in state and frozenset(state["visited"]) != frozenset(run.visited):
        return (
            f"OR node {nid}: state visited {sorted(state['visited'])} "
            f"but the run visited {sorted(run.visited)}"
        )
    if "info" in state:
        info = str(state["info"])
        if len(info) != run.graph.k:
            return f"OR node {nid}: info {info!r} has not {run.graph.k} letters"
        if _normalise_info(run.graph, info) != run.info_str():
            return f"OR node {nid}: state info {info!r} but the run knows {run.info_str()!r}"
    return None


def run_policy(
    graph: MissionGraph, nodes: Sequence[dict[str, Any]], root: int, world: World
) -> Outcome:
    """Walk the policy DAG from ``root`` in ``world``; distance in metres.

    ``nodes`` is the ``nodes`` list of ``Solution.policy()``, indexed by id. The distance is
    the sum of the stated action costs plus, for attempts, the edge ``length`` (traversable)
    or ``blocked_cost`` (blocked). Each stated travel cost is checked against the shortest
    path over deterministic + known-open edges (``COST_TOL``); each OR node's stated state
    against the run's; the run must end with a ``home`` action at the start having visited
    every target reachable in the world. Any violation gives ``ok=False`` and an ``error``.
    """
    run = _Run(graph, world)
    error = _check_world(graph, world)
    if error:
        return run.outcome(error)
    nid: Any = root
    for _ in range(len(nodes) + 1):
        if not isinstance(nid, int) or not 0 <= nid < len(nodes):
            return run.outcome(f"policy refers to missing node {nid!r}")
        node = nodes[nid]
        if node.get("kind") != "or":
            return run.outcome(f"node {nid} is {node.get('kind')!r}, expected an OR node")
        error = _check_state(run, node)
        if error:
            return run.outcome(error)
        action = node.get("action") or {}
        kind = action.get("kind")
        if kind in ("home", "move", "attempt") and not isinstance(action.get("cost"), int | float):
            return run.outcome(f"OR node {nid}: action has no numeric cost")
        if kind == "home":
            error = run.travel(graph.start, action.get("cost"))
            return run.outcome(error or run.finish_error())
        if kind == "move":
            error = run.travel(action.get("to"), action.get("cost"))
            if error:
                return run.outcome(f"OR node {nid}: {error}")
            nid = node.get("next")
            continue
        if kind != "attempt":
            return run.outcome(f"OR node {nid}: unknown action kind {kind!r}")
        error = run.travel(action.get("to"), action.get("cost"))
        if error:
            return run.outcome(f"OR node {nid}: {error}")
        edge_id = action.get("edge_id")
        is_open, error = run.attempt(edge_id)
        if error:
            return run.outcome(f"OR node {nid}: {error}")
        and_id = node.get("next")
        if not isinstance(and_id, int) or not 0 <= and_id < len(nodes):
            return run.outcome(f"OR node {nid}: attempt leads to missing node {and_id!r}")
        and_node = nodes[and_id]
        if and_node.get("kind") != "and" or and_node.get("edge_id") != edge_id:
            return run.outcome(f"node {and_id} is not the AND node of edge {edge_id}")
        nid = and_node.get("traversable" if is_open else "blocked")
    return run.outcome("policy does not terminate (cycle or too long)")


def expected_cost(graph: MissionGraph, nodes: Sequence[dict[str, Any]], root: int) -> float:
    """Exact expected run distance (metres) of the policy over :func:`worlds`.

    Raises:
        ValueError: the policy's run is invalid in some world of non-zero probability.
    """
    total = 0.0
    for world, prob in worlds(graph):
        out = run_policy(graph, nodes, root, world)
        if not out.ok:
            raise ValueError(f"world {world}: {out.error}")
        total += prob * out.distance
    return total


# --------------------------------------------------------------------------- privileged


def privileged_cost(graph: MissionGraph, world: World) -> float:
    """The clairvoyant cost of ``world``, metres: the cheapest closed walk from the start
    through every target reachable in the world's open graph (deterministic + traversable
    stochastic edges), by plain Held–Karp over shortest-path distances (fine for <= ~12
    targets)."""
    opened = open_ids(world)
    dist0, _ = _dijkstra(graph, opened, graph.start)
    ts = [t for t in graph.targets if not math.isinf(dist0[t])]
    n = len(ts)
    if n == 0:
        return 0.0
    d = [_dijkstra(graph, opened, t)[0] for t in ts]  # d[i][v]: target i -> node v
    # best[(mask, j)]: cheapest walk start -> every target of mask, ending at target j in mask.
    best: dict[tuple[int, int], float] = {(1 << j, j): dist0[ts[j]] for j in range(n)}
    for size in range(2, n + 1):
        for combo in itertools.combinations(range(n), size):
            mask = sum(1 << j for j in combo)
            for j in combo:
                rest = mask ^ (1 << j)
                best[(mask, j)] = min(best[(rest, i)] + d[i][ts[j]] for i in combo if i != j)
    full = (1 << n) - 1
    return min(best[(full, j)] + d[j][graph.start] for j in range(n))


def expected_regret(graph: MissionGraph, nodes: Sequence[dict[str, Any]], root: int) -> Regret:
    """E[run - privileged] and the worst case over worlds of the policy, metres.

    Raises:
        ValueError: the policy's run is invalid in some world of non-zero probability.
    """
    expected, worst, worst_world = 0.0, -math.inf, None
    for world, prob in worlds(graph):
        out = run_policy(graph, nodes, root, world)
        if not out.ok:
            raise ValueError(f"world {world}: {out.error}")
        regret = out.distance - privileged_cost(graph, world)
        expected += prob * regret
        if regret > worst:
            worst, worst_world = regret, world
    return Regret(expected=expected, worst=worst, worst_world=worst_world)


# --------------------------------------------------------------------------- strategies


def run_strategy(
    graph: MissionGraph, strategy: Strategy, world: World, max_steps: int = 10_000
) -> Outcome:
    """Execute an online strategy in ``world``; distance in metres.

    Each step calls ``strategy.decide(graph, at, visited, info)``. ``("move", node)`` goes
    to ``node`` along a shortest known-open path; ``("attempt", edge_id, from_node)`` goes to
    ``from_node`` the same way and attempts the edge (resolved by the world); ``("home",)``
    goes to the start and ends the run, which is then checked like :func:`run_policy`. More
    than ``max_steps`` decisions, or an impossible action, gives ``ok=False``.
    """
    run = _Run(graph, world)
    error = _check_world(graph, world)
    if error:
        return run.outcome(error)
    for step in range(max_steps):
        action = tuple(strategy.decide(graph, run.at, frozenset(run.visited), run.info_str()))
        kind = action[0] if action else None
        if kind == "home" and len(action) == 1:
            error = run.travel(graph.start)
            return run.outcome(error or run.finish_error())
        if kind == "move" and len(action) == 2:
            error = run.travel(int(action[1]))
        elif kind == "attempt" and len(action) == 3:
            error = run.travel(int(action[2]))
            if error is None:
                _, error = run.attempt(int(action[1]))
        else:
            error = f"unknown action {action!r}"
        if error:
            return run.outcome(f"step {step}: {error}")
    return run.outcome(f"no home action within {max_steps} steps")


def expected_strategy_cost(graph: MissionGraph, strategy: Strategy) -> float:
    """Exact expected distance (metres) of an online strategy over :func:`worlds`.

    Raises:
        ValueError: the strategy's run is invalid in some world of non-zero probability.
    """
    total = 0.0
    for world, prob in worlds(graph):
        out = run_strategy(graph, strategy, world)
        if not out.ok:
            raise ValueError(f"world {world}: {out.error}")
        total += prob * out.distance
    return total
