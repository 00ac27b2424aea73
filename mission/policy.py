"""Policy files (DESIGN "Files", ``*.policy.json``): load, validate, save, inspect, render.

A policy file is what ``asv mission solve`` writes (:func:`policy_document`):
the mission graph inline, the expected cost, the solver's counters and the optimal
policy as a DAG of nodes with ids:

* OR nodes ``{id, kind: "or", state {at, visited, info}, action {kind, to, via,
  edge_id, cost}, next}``: in state ``(at, visited, info)`` do the action; ``move``
  and ``attempt`` continue at ``next``, ``home`` ends the branch (``next`` null);
* AND nodes ``{id, kind: "and", edge_id, p_traversable, traversable, blocked}``:
  the outcome of attempting stochastic edge ``edge_id``.

:meth:`Policy.from_dict` checks the JSON Schema ``docs/policy.schema.json``, then the
semantics (references, acyclicity, info strings, probabilities) and then that the policy
agrees with its graph (:meth:`Policy.check_costs`): each action's route ``at → via… → to``
is a walk over the edges its state knows open and its ``cost`` that walk's length, and
``expected_cost`` is the policy's expectation over the AND probabilities (costs within
:data:`COST_RTOL`); so a graph that lost or changed an edge a route uses, an edited cost
or a ``via`` off the graph is refused.
Everything refused raises :class:`PolicyError` whose message names the node:
``"node 7: next 99 is not a node id"``.
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import jsonschema

from common.fileio import atomic_write_json
from mission.graph import Arc, GraphError, MissionGraph
from mission.inputs import InputError, read_json

POLICY_VERSION = 1
SCHEMA_PATH = Path(__file__).resolve().parents[1] / "docs" / "policy.schema.json"
"""The JSON Schema of a policy file (``docs/`` is not a package: found from this file)."""

P_TOL = 1e-9
"""Tolerance of ``p_traversable == 1 - p_block``."""

COST_RTOL = 1e-6
"""Relative tolerance (of the recomputed value, at least 1 m) between a cost a policy
states in metres (an action's ``cost``, ``expected_cost``) and the one recomputed from
its graph."""


class PolicyError(ValueError):
    """An invalid policy or policy file; the message names the offending item."""


@lru_cache(maxsize=1)
def schema() -> dict[str, Any]:
    """The policy JSON Schema (draft 2020-12), loaded once."""
    try:
        return json.loads(SCHEMA_PATH.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:  # pragma: no cover - broken installation
        raise PolicyError(f"cannot load the policy schema {SCHEMA_PATH}: {exc}") from exc


def _schema_errors(d: Any) -> None:
    """Raise PolicyError for the most relevant schema violation of ``d``, if any."""
    validator = jsonschema.Draft202012Validator(schema())
    err = jsonschema.exceptions.best_match(validator.iter_errors(d))
    if err is None:
        return
    path = list(err.absolute_path)
    where = "policy"
    if len(path) >= 2 and path[0] == "nodes" and isinstance(path[1], int):
        node = d["nodes"][path[1]]
        nid = node.get("id") if isinstance(node, Mapping) else None
        where = f"nodes[{path[1]}]" + (f" (node {nid})" if nid is not None else "")
        path = path[2:]
    rest = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in path).lstrip(".")
    raise PolicyError(f"{where}{': ' + rest if rest else ''}: {err.message}")


def _same_cost(stated: float, computed: float) -> bool:
    """``stated`` equals ``computed`` (metres) within :data:`COST_RTOL`."""
    return abs(stated - computed) <= COST_RTOL * max(1.0, abs(computed))


class KnownRoutes:
    """Travel hop by hop over the known-open graph of an info string (one letter A/T/U per
    stochastic edge): the deterministic edges plus the stochastic edges whose letter is
    ``T``. Each hop ``a → b`` takes the shortest such edge joining ``a`` and ``b``, as the
    executor's paths (``services/executor/paths.py``) and the solver's distances do."""

    def __init__(self, graph: MissionGraph) -> None:
        self.adj: list[list[Arc]] = graph.adjacency()

    def hop(self, info: str, a: int, b: int) -> float:
        """Length (metres) of the shortest known-open edge joining ``a`` and ``b``; ``inf``
        when there is none."""
        return min(
            (
                arc.length
                for arc in self.adj[a]
                if arc.to == b and (arc.edge_id is None or info[arc.edge_id] == "T")
            ),
            default=math.inf,
        )

    def walk_length(self, info: str, walk: Sequence[int]) -> tuple[float, tuple[int, int] | None]:
        """Length (metres) of ``walk`` (node ids) and ``None``, or ``inf`` and the first hop
        no known-open edge joins; a lone node is a walk of 0 m."""
        total = 0.0
        for a, b in zip(walk[:-1], walk[1:], strict=True):
            h = self.hop(info, a, b)
            if math.isinf(h):
                return math.inf, (a, b)
            total += h
        return total, None


def _successors(node: Mapping[str, Any]) -> list[int]:
    """The ids a node leads to: ``[next]`` (or none) for OR, both outcomes for AND."""
    if node["kind"] == "and":
        return [node["traversable"], node["blocked"]]
    return [] if node["next"] is None else [node["next"]]


def expected_value(graph: MissionGraph, nodes: Mapping[int, Mapping[str, Any]], root: int) -> float:
    """Expected cost (metres) of the policy DAG ``nodes`` (by id) from ``root``: an OR node's
    action cost plus its successor's value; an AND node's value over its edge's outcomes,
    ``p_traversable`` × (``length`` + open branch) + the rest × (``blocked_cost`` + blocked
    branch). Iterative (no recursion limit); PolicyError on a cycle or a dangling id."""
    value: dict[int, float] = {}
    busy: set[int] = set()
    stack: list[int] = [root]
    while stack:
        nid = stack[-1]
        if nid in value:
            stack.pop()
            continue
        node = nodes.get(nid)
        if node is None:
            raise PolicyError(f"node {nid} is not a node id")
        succ = _successors(node)
        todo = [c for c in succ if c not in value]
        if todo:
            if nid in busy or any(c in busy for c in todo):
                raise PolicyError(f"node {nid}: cycle in the policy")
            busy.add(nid)
            stack.extend(todo)
            continue
        stack.pop()
        busy.discard(nid)
        if node["kind"] == "or":
            value[nid] = node["action"]["cost"] + (value[succ[0]] if succ else 0.0)
        else:
            e = graph.stochastic_edges[node["edge_id"]]
            q = node["p_traversable"]
            value[nid] = q * (e.length + value[succ[0]]) + (1.0 - q) * (
                e.blocked_cost + value[succ[1]]
            )
    return value[root]


@dataclass
class Policy:
    """A validated policy: the graph, costs (metres), solver info and the node DAG.

    Attributes:
        graph: the mission graph the policy was solved on.
        expected_cost: expected mission cost, metres.
        lower_bound: the solver's lower bound, metres (= expected_cost when exact).
        root: id of the first OR node.
        nodes: node id -> node dict (as in the file), in file order.
        solver: ``{name, expansions, states, seconds}``.
        version: file format version (1).
    """

    graph: MissionGraph
    expected_cost: float
    lower_bound: float
    root: int
    nodes: dict[int, dict[str, Any]]
    solver: dict[str, Any] = field(default_factory=dict)
    version: int = POLICY_VERSION

    # ----------------------------------------------------------------- (de)serialisation

    @classmethod
    def from_dict(cls, d: Any) -> Policy:
        """Parse a policy object: schema first, then the semantic checks (PolicyError)."""
        _schema_errors(d)
        try:
            graph = MissionGraph.from_dict(d["graph"])
        except GraphError as exc:
            raise PolicyError(f"graph: {exc}") from exc
        nodes: dict[int, dict[str, Any]] = {}
        for i, node in enumerate(d["nodes"]):
            nid = node["id"]
            if nid in nodes:
                raise PolicyError(f"nodes[{i}]: duplicate node id {nid}")
            nodes[nid] = copy.deepcopy(node)
        pol = cls(
            graph=graph,
            expected_cost=d["expected_cost"],
            lower_bound=d["lower_bound"],
            root=d["root"],
            nodes=nodes,
            solver=copy.deepcopy(d["solver"]),
            version=d["version"],
        )
        pol.check()
        return pol

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of the policy; ``Policy.from_dict(p.to_dict()) == p``."""
        return {
            "version": self.version,
            "graph": self.graph.to_dict(),
            "expected_cost": self.expected_cost,
            "lower_bound": self.lower_bound,
            "solver": copy.deepcopy(self.solver),
            "root": self.root,
            "nodes": [copy.deepcopy(n) for n in self.nodes.values()],
        }

    @classmethod
    def load(cls, path: str | Path) -> Policy:
        """Read and validate a ``*.policy.json``; PolicyError ``"<path>: <reason>"``."""
        p = Path(path)
        try:
            return cls.from_dict(read_json(p))
        except (PolicyError, InputError) as exc:
            raise PolicyError(f"{p}: {exc}") from exc

    def validate(self) -> None:
        """Check this policy as :meth:`from_dict` would (schema and semantics)."""
        d = self.to_dict()
        _schema_errors(d)
        for i, (nid, node) in enumerate(self.nodes.items()):
            if node.get("id") != nid:
                raise PolicyError(f"nodes[{i}]: key {nid} but id {node.get('id')}")
        self.graph.validate()
        self.check()

    def save(self, path: str | Path) -> None:
        """Validate, then write atomically (temp file, fsync, rename)."""
        self.validate()
        atomic_write_json(path, self.to_dict())

    # ----------------------------------------------------------------- semantics

    def _ref(self, nid: int, key: str, target: Any, kind: str) -> dict[str, Any]:
        """The node ``target`` referred to by ``nid``'s ``key``; it must be a ``kind`` node."""
        if target not in self.nodes:
            raise PolicyError(f"node {nid}: {key} {target} is not a node id")
        node = self.nodes[target]
        if node["kind"] != kind:
            raise PolicyError(f"node {nid}: {key} {target} is an {node['kind']} node, not {kind}")
        return node

    def check(self) -> None:
        """The semantic checks (the structure is assumed to match the schema)."""
        g = self.graph
        n, k = g.n_nodes, g.k
        targets = set(g.targets)
        if not (math.isfinite(self.expected_cost) and math.isfinite(self.lower_bound)):
            raise PolicyError("expected_cost and lower_bound must be finite")
        if self.lower_bound > self.expected_cost + 1e-6 * max(1.0, self.expected_cost):
            raise PolicyError(
                f"lower_bound {self.lower_bound} exceeds expected_cost {self.expected_cost}"
            )
        if self.root not in self.nodes:
            raise PolicyError(f"root {self.root} is not a node id")
        if self.nodes[self.root]["kind"] != "or":
            raise PolicyError(f"root {self.root} is an AND node; the root must be an OR node")
        for nid, node in self.nodes.items():
            if node["kind"] == "or":
                self._check_or(nid, node, n, k, targets)
            else:
                self._check_and(nid, node, k)
        self.topological_order()
        self.check_costs()

    def check_costs(self) -> None:
        """The policy agrees with its graph (the structure is assumed checked).

        Every OR node's route ``state.at``, ``action.via``..., ``action.to`` is a walk over
        known-open edges (the deterministic ones and the stochastic ones its info marks
        ``T``; hop by hop the shortest edge joining two nodes) and its ``action.cost`` is
        that walk's length; ``expected_cost`` is :func:`expected_value` from the root.
        Costs are compared within :data:`COST_RTOL`. So a graph that lost or changed an edge
        a route uses, an edited cost or a ``via`` off the graph is refused.
        """
        routes = KnownRoutes(self.graph)
        for nid, node in self.nodes.items():
            if node["kind"] == "or":
                self._check_route(nid, node, routes)
        expected = expected_value(self.graph, self.nodes, self.root)
        if not _same_cost(self.expected_cost, expected):
            raise PolicyError(
                f"expected_cost {self.expected_cost:.9g} m, but the policy's actions over its "
                f"graph cost {expected:.9g} m in expectation"
            )

    def _check_route(self, nid: int, node: dict, routes: KnownRoutes) -> None:
        st, act = node["state"], node["action"]
        at, to, via, info = st["at"], act["to"], act["via"], st["info"]
        walk = [at, *via, to] if via or at != to else [at]
        where = f"node {nid}: {act['kind']} {at} → {to}"
        length, gap = routes.walk_length(info, walk)
        if gap is not None:
            raise PolicyError(
                f"{where}: action.via {via} is not a path in the graph: no known-open edge "
                f"{gap[0]}–{gap[1]} (info {info!r})"
            )
        if not _same_cost(act["cost"], length):
            raise PolicyError(
                f"{where}: action.cost {act['cost']:.9g} m, but its path "
                f"{' → '.join(map(str, walk))} is {length:.9g} m over the graph's edges"
            )

    def _check_or(self, nid: int, node: dict, n: int, k: int, targets: set[int]) -> None:
        g = self.graph
        st, act = node["state"], node["action"]
        if st["at"] >= n:
            raise PolicyError(f"node {nid}: state.at {st['at']} is not a graph node (n_nodes {n})")
        stray = sorted(set(st["visited"]) - targets)
        if stray:
            raise PolicyError(f"node {nid}: state.visited holds non-target(s) {stray}")
        if len(st["info"]) != k:
            raise PolicyError(
                f"node {nid}: state.info {st['info']!r} has length {len(st['info'])}, "
                f"the graph has {k} stochastic edge(s)"
            )
        for key, x in [("to", act["to"])] + [(f"via[{i}]", v) for i, v in enumerate(act["via"])]:
            if x >= n:
                raise PolicyError(f"node {nid}: action.{key} {x} is not a graph node (n_nodes {n})")
        kind, eid, nxt = act["kind"], act["edge_id"], node["next"]
        if kind != "attempt" and eid != -1:
            raise PolicyError(f"node {nid}: {kind} action with edge_id {eid} (expected -1)")
        if kind == "home":
            if nxt is not None:
                raise PolicyError(f"node {nid}: home action must end the branch (next is {nxt})")
            if act["to"] != g.start:
                raise PolicyError(
                    f"node {nid}: home action goes to {act['to']}, not the start {g.start}"
                )
            return
        if nxt is None:
            raise PolicyError(f"node {nid}: {kind} action has no next node")
        if kind == "move":
            child = self._ref(nid, "next", nxt, "or")
            if child["state"]["info"] != st["info"]:
                raise PolicyError(
                    f"node {nid}: info changes from {st['info']!r} to "
                    f"{child['state']['info']!r} without an attempt"
                )
            self._check_visited(nid, st, child, nxt)
            return
        if not 0 <= eid < k:
            raise PolicyError(f"node {nid}: attempt of edge_id {eid}, not a stochastic edge id")
        e = g.stochastic_edges[eid]
        if act["to"] not in (e.u, e.v):
            raise PolicyError(
                f"node {nid}: attempt of edge {eid} ({e.u}–{e.v}) from {act['to']}, "
                "not one of its endpoints"
            )
        if st["info"][eid] != "A":
            raise PolicyError(
                f"node {nid}: attempt of edge {eid} whose state is {st['info'][eid]!r}, not 'A'"
            )
        and_node = self._ref(nid, "next", nxt, "and")
        if and_node["edge_id"] != eid:
            raise PolicyError(
                f"node {nid}: attempts edge {eid} but its AND node {nxt} "
                f"is for edge {and_node['edge_id']}"
            )
        for key, letter in (("traversable", "T"), ("blocked", "U")):
            cid = and_node[key]
            child = self._ref(nxt, key, cid, "or")
            want = st["info"][:eid] + letter + st["info"][eid + 1 :]
            if child["state"]["info"] != want:
                raise PolicyError(
                    f"node {nxt}: {key} child {cid} has info {child['state']['info']!r}, "
                    f"expected {want!r} (edge {eid} '{letter}' after the attempt in node {nid})"
                )
            self._check_visited(nid, st, child, cid)

    def _check_visited(self, nid: int, st: dict, child: dict, cid: int) -> None:
        lost = sorted(set(st["visited"]) - set(child["state"]["visited"]))
        if lost:
            raise PolicyError(f"node {cid}: forgets visited target(s) {lost} of node {nid}")

    def _check_and(self, nid: int, node: dict, k: int) -> None:
        eid = node["edge_id"]
        if eid >= k:
            raise PolicyError(f"node {nid}: edge_id {eid} is not a stochastic edge id (k {k})")
        for key in ("traversable", "blocked"):
            self._ref(nid, key, node[key], "or")
        if self.graph.scenarios is None:
            want = 1.0 - self.graph.stochastic_edges[eid].p_block
            if abs(node["p_traversable"] - want) > P_TOL:
                raise PolicyError(
                    f"node {nid}: p_traversable {node['p_traversable']} != 1 - p_block "
                    f"of edge {eid} ({want})"
                )

    # ----------------------------------------------------------------- structure

    def successors(self, nid: int) -> list[int]:
        """The ids a node leads to: ``[next]`` (or none) for OR, both outcomes for AND."""
        return _successors(self.nodes[nid])

    def topological_order(self) -> list[int]:
        """Ids of the nodes reachable from the root, parents before children.

        Raises PolicyError naming a node on a cycle.
        """
        WHITE, GREY, BLACK = 0, 1, 2
        color = dict.fromkeys(self.nodes, WHITE)
        post: list[int] = []
        stack: list[tuple[int, Iterator[int]]] = [(self.root, iter(self.successors(self.root)))]
        color[self.root] = GREY
        while stack:
            nid, it = stack[-1]
            for c in it:
                if c not in self.nodes:
                    raise PolicyError(f"node {nid}: refers to {c}, not a node id")
                if color[c] == GREY:
                    raise PolicyError(f"node {nid}: cycle back to node {c}")
                if color[c] == WHITE:
                    color[c] = GREY
                    stack.append((c, iter(self.successors(c))))
                    break
            else:
                color[nid] = BLACK
                post.append(nid)
                stack.pop()
        return post[::-1]

    def contingencies(self) -> int:
        """Number of distinct root-to-leaf paths (leaf outcomes), by DP over the DAG."""
        count: dict[int, int] = {}
        for nid in reversed(self.topological_order()):
            succ = self.successors(nid)
            count[nid] = sum(count[c] for c in succ) if succ else 1
        return count[self.root]

    def depth(self) -> int:
        """Maximal number of OR decisions (actions, home included) on a root-to-leaf path."""
        best: dict[int, int] = {}
        for nid in reversed(self.topological_order()):
            succ = self.successors(nid)
            below = max((best[c] for c in succ), default=0)
            best[nid] = below + (self.nodes[nid]["kind"] == "or")
        return best[self.root]


# --------------------------------------------------------------------------- rendering


def _name(graph: MissionGraph, i: int) -> str:
    """``"T3 (node 3)"`` when the graph names node i, else ``"node 3"``."""
    if graph.nodes is not None and 0 <= i < len(graph.nodes):
        name = graph.nodes[i].get("name")
        if name:
            return f"{name} (node {i})"
    return f"node {i}"


def _via(act: Mapping) -> str:
    return f" via {', '.join(map(str, act['via']))}" if act["via"] else ""


def render_text(policy: Policy) -> str:
    """An indented, numbered text rendering of the policy.

    Steps of the main line are numbered ``1.``, ``2.``...; after the attempt at step
    ``L`` the open branch is numbered ``La.1``, ``La.2``... and the blocked branch
    ``Lb.1``... A node already rendered is referenced (``… continue as in step 2a.3``)
    rather than repeated, so shared sub-DAGs appear once.
    """
    g = policy.graph
    lines = [
        f"Policy{' for ' + g.name if g.name else ''}: expected cost {policy.expected_cost:.1f} m,"
        f" {len(policy.nodes)} nodes, {policy.contingencies()} contingencies,"
        f" depth {policy.depth()}"
    ]
    label: dict[int, str] = {}

    def branch(nid: int | None, prefix: str, indent: str) -> None:
        step = 0
        while nid is not None:
            if nid in label:
                lines.append(f"{indent}… continue as in step {label[nid]}")
                return
            step += 1
            lab = f"{prefix}{step}"
            label[nid] = lab
            node = policy.nodes[nid]
            act = node["action"]
            cost = act["cost"]
            if act["kind"] == "move":
                lines.append(
                    f"{indent}{lab}. go to {_name(g, act['to'])}{_via(act)} — {cost:.0f} m"
                )
                nid = node["next"]
                continue
            if act["kind"] == "home":
                lines.append(f"{indent}{lab}. return home{_via(act)} — {cost:.0f} m")
                return
            e = g.stochastic_edges[act["edge_id"]]
            getting = f" (after {cost:.0f} m{_via(act)})" if cost > 0 or act["via"] else ""
            lines.append(
                f"{indent}{lab}. attempt edge {act['edge_id']} ({e.kind} {e.u}–{e.v}, "
                f"p_block {e.p_block:.2f}) from {_name(g, act['to'])}{getting}"
            )
            and_node = policy.nodes[node["next"]]
            p = and_node["p_traversable"]
            lines.append(f"{indent}   if open (p {p:.2f}, {e.length:.0f} m):")
            branch(and_node["traversable"], f"{lab}a.", indent + "      ")
            lines.append(f"{indent}   if blocked (p {1 - p:.2f}, {e.blocked_cost:.0f} m):")
            branch(and_node["blocked"], f"{lab}b.", indent + "      ")
            return

    branch(policy.root, "", "")
    return "\n".join(lines) + "\n"


def policy_document(
    graph: MissionGraph, sol: Any, pol: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The policy file: version, graph inline, costs, solver counters and the DAG.

    ``pol`` (from ``mission.anytime``) replaces the solver's own when the search was cut
    short: its expected cost is then an upper bound and ``lower_bound`` the proven bound.
    """
    pol = pol if pol is not None else sol.policy()
    return {
        "version": POLICY_VERSION,
        "graph": graph.to_dict(),
        "expected_cost": pol["expected_cost"],
        "lower_bound": pol["lower_bound"],
        "solver": {
            "name": "pcctp-ao*" if sol.status == "ok" else "pcctp-ao*+tsp-completion",
            "expansions": sol.expansions,
            "states": sol.states,
            "seconds": sol.seconds,
        },
        "root": pol["root"],
        "nodes": pol["nodes"],
    }
