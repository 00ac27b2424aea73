"""Online baselines a field team would otherwise use (paper Sec. "Simulations").

Each is a ``mission.evaluate.Strategy``: from what the boat knows (node,
visited targets, A/T/U per stochastic edge) it picks the next action, and
completes the mission in every world: it visits every target reachable given
what it has learnt, gives a target up only when its knowledge proves it
unreachable (no path even with every ambiguous edge open), then returns.

- ``GreedyStrategy``: nearest remaining target assuming ambiguous edges open.
- ``OptimisticTSPStrategy``: exact tour (Held–Karp) over the remaining targets
  assuming ambiguous edges open, replanned at every step; heads for the
  tour's first target.

Both walk the optimistic shortest path to their goal over known edges up to
the first ambiguous edge on it, attempt that edge, and replan after every
discovery. Distances in metres.
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Sequence

from mission.evaluate import Action
from mission.graph import MissionGraph

INF = math.inf


def optimistic_paths(
    graph: MissionGraph, info: str, src: int
) -> tuple[list[float], list[tuple[int, int | None] | None]]:
    """Dijkstra from ``src`` over deterministic, 'T' and 'A' edges (not 'U').

    Returns (distance per node, predecessor arc per node as (previous node,
    stochastic edge id or None)). Ties prefer paths with fewer ambiguous edges.
    """
    n = graph.n_nodes
    dist = [INF] * n
    amb = [INF] * n
    pred: list[tuple[int, int | None] | None] = [None] * n
    dist[src], amb[src] = 0.0, 0
    heap = [(0.0, 0, src)]
    adj = graph.adjacency(stochastic=True)
    while heap:
        d, a, u = heapq.heappop(heap)
        if (d, a) > (dist[u], amb[u]):
            continue
        for arc in adj[u]:
            e = arc.edge_id
            if e is not None and info[e] == "U":
                continue
            na = a + (1 if e is not None and info[e] == "A" else 0)
            nd = d + arc.length
            if (nd, na) < (dist[arc.to], amb[arc.to]):
                dist[arc.to], amb[arc.to] = nd, na
                pred[arc.to] = (u, e)
                heapq.heappush(heap, (nd, na, arc.to))
    return dist, pred


def step_towards(
    graph: MissionGraph,
    info: str,
    at: int,
    goal: int,
    pred: Sequence[tuple[int, int | None] | None],
) -> Action:
    """The action that follows the optimistic path at → goal: move to the goal when the
    path is known-open, else move to (or attempt from) the first ambiguous edge on it."""
    path: list[tuple[int, int | None]] = []  # (node reached, edge used) from at to goal
    v = goal
    while v != at:
        p = pred[v]
        if p is None:
            raise ValueError(f"no optimistic path from {at} to {goal}")
        path.append((v, p[1]))
        v = p[0]
    path.reverse()
    prev = at
    for node, e in path:
        if e is not None and info[e] == "A":
            return ("attempt", e, prev) if prev == at else ("move", prev)
        prev = node
    return ("move", goal)


class _Optimistic:
    """Shared skeleton: pick a goal among remaining targets, walk there optimistically."""

    def goal(
        self, dist: list[float], at: int, remaining: list[int], graph: MissionGraph, info: str
    ) -> int:
        raise NotImplementedError

    def decide(self, graph: MissionGraph, at: int, visited: frozenset[int], info: str) -> Action:
        dist, pred = optimistic_paths(graph, info, at)
        remaining = [t for t in graph.targets if t not in visited and dist[t] < INF]
        if not remaining:
            if at == graph.start:
                return ("home",)
            act = step_towards(graph, info, at, graph.start, pred)
            return ("home",) if act == ("move", graph.start) else act
        if at in remaining:  # standing on an unvisited target: it counts once we "move" here
            return ("move", at)
        return step_towards(graph, info, at, self.goal(dist, at, remaining, graph, info), pred)


class GreedyStrategy(_Optimistic):
    """Nearest remaining target in the optimistic graph (ties: lowest node id)."""

    name = "greedy"

    def goal(
        self, dist: list[float], at: int, remaining: list[int], graph: MissionGraph, info: str
    ) -> int:
        return min(remaining, key=lambda t: (dist[t], t))


class OptimisticTSPStrategy(_Optimistic):
    """First target of the exact optimistic tour at → remaining → start (Held–Karp)."""

    name = "tsp"

    def goal(
        self, dist: list[float], at: int, remaining: list[int], graph: MissionGraph, info: str
    ) -> int:
        nodes = [at, *remaining, graph.start]
        d = [optimistic_paths(graph, info, x)[0] for x in nodes]
        m = len(remaining)
        # best[(mask, j)] = cheapest from remaining[j] through mask (excluding j) to start
        best: dict[tuple[int, int], float] = {}
        for j in range(m):
            best[(0, j)] = d[1 + j][graph.start]
        for size in range(1, m):
            for combo in itertools.combinations(range(m), size):
                mask = sum(1 << i for i in combo)
                for j in range(m):
                    if mask >> j & 1:
                        continue
                    best[(mask, j)] = min(
                        d[1 + j][remaining[i]] + best[(mask ^ (1 << i), i)] for i in combo
                    )
        full = (1 << m) - 1
        return min(
            remaining,
            key=lambda t: (
                dist[t] + best[(full ^ (1 << remaining.index(t)), remaining.index(t))],
                t,
            ),
        )


STRATEGIES = {"greedy": GreedyStrategy, "tsp": OptimisticTSPStrategy}
