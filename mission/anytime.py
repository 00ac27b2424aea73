"""Anytime mode: an executable policy from an unfinished search.

Source: the AO* search of Huang, Dugmag, Barfoot, Shkurti, "Stochastic Planning for ASV
Navigation Using Satellite Images" (ICRA 2023), Sec. III, stopped early and completed by
an online baseline (this project's addition; anytime AND/OR search after Hansen and
Zilberstein, "LAO*", AIJ 2001).

When ``solve`` stops at its time limit, the best partial policy of the AO*
graph is followed as far as it was expanded; every open leaf is completed by
unrolling an online baseline (``mission.baselines``, optimistic TSP by
default) over both outcomes of every edge it attempts. The result executes in
every world. Its expected cost, computed exactly by recursion over the DAG
(AND probabilities), is an upper bound on the optimum; the search's root bound
is a proven lower bound; the gap is their difference (metres).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from mission.baselines import OptimisticTSPStrategy, optimistic_paths
from mission.evaluate import Strategy
from mission.graph import MissionGraph
from mission.pcctp import Solution, SolverError
from mission.policy import expected_value


@dataclass
class AnytimePolicy:
    """A complete policy with its exact expected cost (upper bound) and the proven bound."""

    policy: dict[str, Any]
    upper_bound: float
    lower_bound: float

    @property
    def gap(self) -> float:
        return self.upper_bound - self.lower_bound


def known_distances(graph: MissionGraph, info: str, src: int) -> list[float]:
    """Shortest distances from ``src`` over deterministic and known-traversable edges."""
    return optimistic_paths(graph, info.replace("A", "U"), src)[0]


def baseline_completer(
    graph: MissionGraph, strategy: Strategy
) -> Callable[[dict[str, Any], Callable[[dict[str, Any]], int]], int]:
    """A ``complete(state, new)`` hook for ``Problem.policy`` unrolling ``strategy``."""
    memo: dict[tuple[int, frozenset[int], str], int] = {}
    targets = set(graph.targets)

    def unroll(
        at: int,
        visited: frozenset[int],
        info: str,
        new: Callable[[dict[str, Any]], int],
        stack: set[Any],
    ) -> int:
        key = (at, visited, info)
        if key in memo:
            return memo[key]
        if key in stack:
            raise SolverError(f"baseline loops at node {at} (visited {sorted(visited)})")
        stack.add(key)
        act = strategy.decide(graph, at, visited, info)
        dist = known_distances(graph, info, at)
        state = {"at": at, "visited": sorted(visited), "info": info}
        node: dict[str, Any] = {"kind": "or", "state": state, "next": None}
        if act[0] == "home":
            node["action"] = {
                "kind": "home",
                "to": graph.start,
                "edge_id": -1,
                "cost": dist[graph.start],
            }
            nid = new(node)
        elif act[0] == "move":
            to = int(act[1])
            node["action"] = {"kind": "move", "to": to, "edge_id": -1, "cost": dist[to]}
            nid = new(node)
            seen = visited | {to} if to in targets else visited
            node["next"] = unroll(to, seen, info, new, stack)
        else:
            e, u = int(act[1]), int(act[2])
            edge = graph.stochastic_edges[e]
            v = edge.v if u == edge.u else edge.u
            node["action"] = {"kind": "attempt", "to": u, "edge_id": e, "cost": dist[u]}
            nid = new(node)
            and_node: dict[str, Any] = {
                "kind": "and",
                "edge_id": e,
                "p_traversable": 1.0 - edge.p_block,
            }
            node["next"] = new(and_node)
            s1 = visited | {u} if u in targets else visited
            s2 = s1 | {v} if v in targets else s1
            ti = info[:e] + "T" + info[e + 1 :]
            ui = info[:e] + "U" + info[e + 1 :]
            and_node["traversable"] = unroll(v, s2, ti, new, stack)
            and_node["blocked"] = unroll(u, s1, ui, new, stack)
        stack.discard(key)
        memo[key] = nid
        return nid

    def complete(state: dict[str, Any], new: Callable[[dict[str, Any]], int]) -> int:
        return unroll(int(state["at"]), frozenset(state["visited"]), state["info"], new, set())

    return complete


def policy_expected_cost(graph: MissionGraph, nodes: list[dict[str, Any]], root: int) -> float:
    """Exact expected cost of a policy DAG (the AND probabilities), metres: what
    ``mission.policy`` checks a file's ``expected_cost`` against."""
    return expected_value(graph, {n["id"]: n for n in nodes}, root)


def anytime_policy(
    graph: MissionGraph, sol: Solution, strategy: Strategy | None = None
) -> AnytimePolicy:
    """The solver's policy when solved; else the partial policy completed by a baseline."""
    if sol.status == "ok":
        pol = sol.policy()
        return AnytimePolicy(pol, pol["expected_cost"], pol["expected_cost"])
    complete = baseline_completer(graph, strategy or OptimisticTSPStrategy())
    pol = sol.problem.policy(sol.root, sol.lower_bound, complete=complete)
    ub = policy_expected_cost(graph, pol["nodes"], pol["root"])
    pol["expected_cost"] = ub
    pol["lower_bound"] = min(sol.lower_bound, ub)
    return AnytimePolicy(pol, ub, pol["lower_bound"])
