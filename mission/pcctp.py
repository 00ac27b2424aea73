"""Exact PCCTP solver: AO* over OR (action) and AND (disambiguation) nodes.

Problem (the paper's formulation, restated in ``../shared/bench/README.md``):
an undirected graph with deterministic edges and k stochastic edges, each
blocked independently with probability ``p_block``. A state is x = (a, S, I):
the boat's node, the visited targets and the information vector
I ∈ {A, T, U}^k (ambiguous, traversable, untraversable). The boat moves over
deterministic and known-traversable edges; attempting an ambiguous edge from
one of its endpoints costs its length and lands on the other endpoint when it
is open, or costs ``cost_blocked`` and leaves the boat where it was when it is
blocked. The mission ends at the start once no unvisited target is reachable
in the optimistic graph (deterministic + edges not known blocked): targets cut
off by blocked edges are given up. The solver minimises the expected distance.

Edges with p_block = 0 are known traversable from the start and edges with
p_block = 1 known blocked (a sure outcome needs no attempt); a mid-mission
state's 'A' on such an edge means the same, and 'T'/'U' contradicting it is
refused.

Search (PCCTP-AO*, paper Sec. III): OR nodes are states with actions "go to an
unvisited reachable target", "go to an endpoint of an ambiguous edge and
attempt it" (an AND node with outcomes T and U) and "return home"; the search
space is a DAG (each action visits a target or resolves an edge), so states are
memoised and solved once. Costs between the key nodes (start, targets, edge
endpoints) come from all-pairs shortest paths per set of open edges, built
incrementally and cached by bitmask.

Heuristic (admissible; proof sketch). In every realisation of the blocked
edges, the boat's remaining route is a closed walk in the true open graph from
a to the start that visits every unvisited target it can reach, plus the
costs of blocked attempts (≥ 0). (1) Targets already reachable over known-open
edges are reachable in every realisation, so the walk visits all of them; the
optimistic graph contains the true open graph, so the walk is at least the
shortest optimistic tour a → those targets → start (Held–Karp). (2) If some
unvisited target is reachable only through ambiguous edges, the boat must
attempt at least one ambiguous edge leaving its known component (to reach the
target or to learn it is cut off), so the walk passes an endpoint b of such an
edge inside the component: cost ≥ min_b d_opt(a, b) + d_opt(b, start).
(3) Partial clairvoyance: fix a realisation ω of the ambiguous edges. The walk
visits every target reachable in ω and uses only edges open in ω, so it is at
least the tour a → (known-reachable ∪ reachable-in-ω targets) → start in any
supergraph of ω's open graph. We take the supergraph in which the
``clairvoyant_edges`` most influential ambiguous edges (p_block × detour they
save) have their ω state and all other ambiguous edges are open, and average
over ω (edges independent): h = Σ_ω P(ω) · tour_ω, with (2) as the floor of
the outcomes in which no pending target becomes reachable. Every term bounds
its realisation, so h bounds the expectation of any policy: admissible. It
is never below (1) or (2). Unlike the paper's literal relaxed problem, it
never charges a target that may turn out to be unreachable.

A state with no potentially reachable target left whose optimistic tour equals
its known-graph tour is solved at once: no attempt can beat the lower bound.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from mission.graph import MissionGraph

INF = math.inf
EPS = 1e-9


class SolverError(ValueError):
    """The graph or mid-mission state cannot be solved (the text says why)."""


@dataclass(frozen=True)
class MissionState:
    """A mid-mission state: node ``at``, visited target ids, info string of A/T/U per edge."""

    at: int
    visited: frozenset[int] = frozenset()
    info: str | None = None


@dataclass
class SolverConfig:
    """Limits: wall seconds and expansions (None = unlimited)."""

    time_limit_s: float | None = None
    max_expansions: int | None = None
    clairvoyant_edges: int = 2


# -- shortest paths and tours ------------------------------------------------------------
def floyd_warshall(w: np.ndarray) -> np.ndarray:
    """All-pairs shortest path lengths of a dense symmetric weight matrix (inf = no edge)."""
    d = w.copy()
    for k in range(d.shape[0]):
        np.minimum(d, d[:, k, None] + d[None, k, :], out=d)
    return d


def add_edge(d: np.ndarray, u: int, v: int, length: float) -> np.ndarray:
    """Shortest paths after adding undirected edge (u, v): exact one-edge update."""
    via_uv = d[:, u, None] + length + d[None, v, :]
    via_vu = d[:, v, None] + length + d[None, u, :]
    return np.minimum(d, np.minimum(via_uv, via_vu))


class Tours:
    """Held–Karp tables: cheapest walk from a key node through a target subset to the start.

    Targets are key nodes 1..n_t (the start is key node 0). ``G[X, j]`` is the
    cost from target j through every target of bitmask X (j ∉ X) ending at the
    start; ``row(a)[X]`` the same from any key node a. Layers by popcount are
    vectorised with numpy.
    """

    def __init__(
        self,
        d: np.ndarray,
        n_t: int,
        layers: list[list[tuple[int, np.ndarray]]],
        with_bit: list[np.ndarray],
    ) -> None:
        self.d = d
        self.n_t = n_t
        full = 1 << n_t
        g = np.full((full, max(n_t, 1)), INF)
        if n_t:
            g[0, :] = d[1 : n_t + 1, 0]
            dt = d[1 : n_t + 1, 1 : n_t + 1]  # dt[j, i]
            for layer in layers[1:n_t]:
                for i, xs in layer:
                    cand = dt[:, i][None, :] + g[xs ^ (1 << i), i][:, None]
                    np.minimum(g[xs], cand, out=cand)
                    g[xs] = cand
        self.g = g
        self.with_bit = with_bit
        self._rows: dict[int, np.ndarray] = {}
        self._lists: dict[int, list[float]] = {}

    def row(self, a: int) -> np.ndarray:
        """Cheapest cost from key node a through each target subset (index = bitmask)."""
        r = self._rows.get(a)
        if r is None:
            r = np.full(1 << self.n_t, INF)
            r[0] = self.d[a, 0]
            for j, xs in enumerate(self.with_bit):
                r[xs] = np.minimum(r[xs], self.d[a, j + 1] + self.g[xs ^ (1 << j), j])
            self._rows[a] = r
        return r

    def rowlist(self, a: int) -> list[float]:
        """``row(a)`` as a Python list (fast scalar indexing in the search loop)."""
        r = self._lists.get(a)
        if r is None:
            r = self.row(a).tolist()
            self._lists[a] = r
        return r

    def order(self, a: int, x: int) -> list[int]:
        """Target indices (0-based) in the optimal order from key node a through mask x."""
        seq: list[int] = []
        cur = a
        while x:
            best, bj = INF, -1
            for j in range(self.n_t):
                if x >> j & 1:
                    c = self.d[cur, j + 1] + self.g[x ^ (1 << j), j]
                    if c < best - 1e-12 or bj < 0:
                        best, bj = c, j
            seq.append(bj)
            x ^= 1 << bj
            cur = bj + 1
        return seq


# -- the search graph ----------------------------------------------------------------------
MOVE, ATTEMPT, HOME = 0, 1, 2
KIND_NAMES = {MOVE: "move", ATTEMPT: "attempt", HOME: "home"}


class Action:
    """An OR node's option: MOVE to a target, ATTEMPT an edge from an endpoint, HOME.

    An ATTEMPT is the AND node: outcome ``child`` (traversable, probability q, cost
    ``len_t``) and ``blocked`` (probability p, cost ``cost_b``). ``node`` is the key node
    moved to (the attempt's endpoint), ``cost`` the travel cost to it.
    """

    __slots__ = ("kind", "node", "cost", "edge", "child", "blocked", "p", "q", "len_t", "cost_b")

    def __init__(
        self,
        kind: int,
        node: int,
        cost: float,
        edge: int = -1,
        child: OrNode | None = None,
        blocked: OrNode | None = None,
        p: float = 0.0,
        q: float = 1.0,
        len_t: float = 0.0,
        cost_b: float = 0.0,
    ) -> None:
        self.kind = kind
        self.node = node
        self.cost = cost
        self.edge = edge
        self.child = child
        self.blocked = blocked
        self.p = p
        self.q = q
        self.len_t = len_t
        self.cost_b = cost_b

    def children(self) -> tuple[OrNode, ...]:
        if self.kind == ATTEMPT:
            return (self.child, self.blocked)  # type: ignore[return-value]
        if self.kind == MOVE:
            return (self.child,)  # type: ignore[return-value]
        return ()


class OrNode:
    """A state (a, s, plan.tm, plan.um) with its bound ``f`` (exact once ``solved``).

    A plain slotted class rather than a dataclass: millions are created per solve.
    ``tour``: solved by its known-graph tour (no attempt can help).
    """

    __slots__ = ("a", "s", "plan", "f", "solved", "tour", "actions", "best", "parents")

    def __init__(self, a: int, s: int, plan: Plan, f: float, exact: bool) -> None:
        self.a = a
        self.s = s
        self.plan = plan
        self.f = f
        self.solved = exact
        self.tour = exact
        self.actions: list[Action] | None = None
        self.best: Action | None = None
        self.parents: list[OrNode] = []

    @property
    def tm(self) -> int:
        return self.plan.tm

    @property
    def um(self) -> int:
        return self.plan.um


@dataclass(slots=True, eq=False)
class Plan:
    """Per information state (known-open mask tm, known-blocked mask um): reachability,
    tour tables (optimistic, known, and per outcome group), boundary bound, distances."""

    tm: int
    um: int
    reach_k: int
    pend_all: int
    opt: Tours
    known: Tours
    exact_opt: bool
    groups: list[tuple[Tours, float, list[tuple[int, float]]]]
    bmin: list[float] | None
    d: np.ndarray
    pblock: list[float]  # posterior p_block per edge given tm, um (the AND probabilities)
    rows: dict[int, Any] = field(default_factory=dict)
    # Per stochastic edge: the plans after it is found traversable / blocked (memoised).
    succ: dict[int, tuple[Plan, Plan]] = field(default_factory=dict)
    # Per key node: its row of known distances as a Python list.
    dlists: dict[int, list[float]] = field(default_factory=dict)  # per key node: cached tour rows


@dataclass
class Solution:
    """Result of ``solve``: expected cost, bound, counters, and the solved search graph."""

    status: Literal["ok", "timeout"]
    expected_cost: float | None
    lower_bound: float
    expansions: int
    states: int
    seconds: float
    problem: Problem
    root: OrNode

    def policy(self) -> dict[str, Any]:
        """The optimal policy as a DAG of OR/AND nodes (DESIGN "Files", minimal form)."""
        if self.status != "ok":
            raise SolverError("no policy: the search did not finish")
        return self.problem.policy(self.root, self.expected_cost or 0.0)


class Problem:
    """A graph compiled to key nodes and bitmasks, with the distance/tour caches."""

    def __init__(
        self, graph: MissionGraph, state: MissionState | None = None, clairvoyant: int = 4
    ) -> None:
        self.graph = graph
        k = len(graph.stochastic_edges)
        self.k = k
        targets = list(graph.targets)
        self.n_t = len(targets)
        key = [graph.start, *targets]
        for e in graph.stochastic_edges:
            for x in (e.u, e.v):
                if x not in key:
                    key.append(x)
        if state is not None and state.at not in key:
            if not 0 <= state.at < graph.n_nodes:
                raise SolverError(f"state.at {state.at} is not a node of the graph")
            key.append(state.at)
        self.key = key
        self.index = {v: i for i, v in enumerate(key)}
        n = graph.n_nodes
        w = np.full((n, n), INF)
        np.fill_diagonal(w, 0.0)
        for e in graph.edges:
            if e.length < w[e.u, e.v]:
                w[e.u, e.v] = w[e.v, e.u] = e.length
        full = floyd_warshall(w)
        self.d_det_full = full
        ki = np.array(key)
        self.d0 = full[np.ix_(ki, ki)]
        self.eu = [self.index[e.u] for e in graph.stochastic_edges]
        self.ev = [self.index[e.v] for e in graph.stochastic_edges]
        self.elen = [float(e.length) for e in graph.stochastic_edges]
        self.ecb = [float(e.blocked_cost) for e in graph.stochastic_edges]
        # Correlated blocking (DESIGN "scenarios"): a mixture of joint assumptions, weights
        # w_s and p_block per edge. Independent edges are the one-scenario case.
        if graph.scenarios:
            w = np.array([sc.weight for sc in graph.scenarios], float)
            self.mix_w = w / w.sum()
            self.mix_p = np.array([sc.p_block for sc in graph.scenarios], float).reshape(len(w), k)
        else:
            self.mix_w = np.ones(1)
            self.mix_p = np.array(
                [[float(e.p_block) for e in graph.stochastic_edges]], float
            ).reshape(1, k)
        self.ep = (self.mix_w @ self.mix_p).tolist()  # prior marginal p_block per edge
        self.all_edges = (1 << k) - 1
        # Held–Karp index sets: per target bit the masks containing it; per popcount layer.
        n_t = self.n_t
        masks = np.arange(1 << n_t)
        self.with_bit = [masks[(masks >> j) & 1 == 1] for j in range(n_t)]
        pop = np.array([bin(int(m)).count("1") for m in masks]) if n_t else np.zeros(1, int)
        self.layers = [
            [(i, masks[(pop == c) & ((masks >> i) & 1 == 1)]) for i in range(n_t)]
            for c in range(n_t + 1)
        ]
        self._dist: dict[int, np.ndarray] = {0: self.d0}
        self._tours: dict[bytes, Tours] = {}
        self._tours_by_mask: dict[int, Tours] = {}
        self._reach: dict[int, int] = {}
        self._plans: dict[tuple[int, int], Plan] = {}
        self._paths: dict[tuple[str, int], dict[int, list[int]]] = {}
        self._reach_all: np.ndarray | None = None
        # Deterministic component label of each key node (index of its first member).
        fin = np.isfinite(self.d0)
        self.label = [int(np.argmax(fin[i])) for i in range(len(key))]
        # Influence of an edge on distances: p_block times the detour it saves (capped).
        span = float(np.max(self.d0[np.isfinite(self.d0)], initial=1.0)) * 2.0 + 1.0
        self.score = [
            p * min(span, float(self.d0[u, v]) - ln)
            for p, u, v, ln in zip(self.ep, self.eu, self.ev, self.elen, strict=True)
        ]
        self.clairvoyant = clairvoyant
        self.tm0, self.um0, self.s0, self.a0 = self._initial(state)

    # -- initial state -------------------------------------------------------------------
    def _initial(self, state: MissionState | None) -> tuple[int, int, int, int]:
        tm = um = 0
        for e, p in enumerate(self.ep):
            if p <= 0.0:
                tm |= 1 << e
            elif p >= 1.0:
                um |= 1 << e
        s = 0
        a = 0
        if state is not None:
            info = state.info if state.info is not None else "A" * self.k
            if len(info) != self.k or set(info) - set("ATU"):
                raise SolverError(f"state.info must be {self.k} letters of A/T/U, got {info!r}")
            for e, c in enumerate(info):
                if (c == "T" and self.ep[e] >= 1.0) or (c == "U" and self.ep[e] <= 0.0):
                    raise SolverError(
                        f"state.info[{e}] = {c!r} contradicts p_block {self.ep[e]:g} of "
                        f"stochastic edge {e}"
                    )
                if c == "T":
                    tm |= 1 << e
                    um &= ~(1 << e)
                elif c == "U":
                    um |= 1 << e
                    tm &= ~(1 << e)
            tpos = {t: i for i, t in enumerate(self.graph.targets)}
            for t in state.visited:
                if t not in tpos:
                    raise SolverError(f"state.visited: {t} is not a target")
                s |= 1 << tpos[t]
            a = self.index[state.at]
            if not math.isfinite(self.dist(tm)[0, a]):
                raise SolverError(
                    f"state.at {state.at} is not connected to the start over known-open edges"
                )
        if 1 <= a <= self.n_t:
            s |= 1 << (a - 1)
        tm, um = self.settle(tm, um)
        return tm, um, s, a

    # -- caches ----------------------------------------------------------------------------
    def dist(self, open_mask: int) -> np.ndarray:
        """Key-node distances with deterministic edges plus the stochastic edges of the mask."""
        d = self._dist.get(open_mask)
        if d is None:
            top = open_mask.bit_length() - 1
            base = self.dist(open_mask & ~(1 << top))
            d = add_edge(base, self.eu[top], self.ev[top], self.elen[top])
            self._dist[open_mask] = d
        return d

    def tours(self, open_mask: int) -> Tours:
        t = self._tours_by_mask.get(open_mask)
        if t is None:
            d = self.dist(open_mask)
            sub = d[: self.n_t + 1, : self.n_t + 1].tobytes()
            t = self._tours.get(sub)
            if t is None:
                t = Tours(d, self.n_t, self.layers, self.with_bit)
                self._tours[sub] = t
            else:  # same target distances: share G, rows differ only through d[a, :]
                t = _SharedTours(t, d)
            self._tours_by_mask[open_mask] = t
        return t

    def reach(self, open_mask: int) -> int:
        """Bitmask of targets reachable from the start with the given open edges.

        Connectivity only: deterministic components (labels) joined by the open
        stochastic edges, grown from the start's component until nothing changes.
        """
        r = self._reach.get(open_mask)
        if r is None:
            lab, eu, ev = self.label, self.eu, self.ev
            comp = 1 << lab[0]
            edges = [
                (1 << lab[eu[e]], 1 << lab[ev[e]]) for e in range(self.k) if open_mask >> e & 1
            ]
            grown = True
            while grown:
                grown = False
                for bu, bv in edges:
                    if (comp & bu) and not (comp & bv):
                        comp |= bv
                        grown = True
                    elif (comp & bv) and not (comp & bu):
                        comp |= bu
                        grown = True
            r = 0
            for j in range(self.n_t):
                if comp >> lab[j + 1] & 1:
                    r |= 1 << j
            self._reach[open_mask] = r
        return r

    def reach_all(self) -> np.ndarray | None:
        """``reach`` of every open mask at once (numpy, bit-parallel growth); None if k > 16."""
        if self._reach_all is None and self.k <= 16:
            masks = np.arange(1 << self.k, dtype=np.int64)
            lab = self.label
            comp = np.full(masks.shape, 1 << lab[0], dtype=np.int64)
            bits = [(masks >> e) & 1 == 1 for e in range(self.k)]
            ends = [(1 << lab[self.eu[e]], 1 << lab[self.ev[e]]) for e in range(self.k)]
            for _ in range(self.k + 1):
                before = comp.copy()
                for e, (bu, bv) in enumerate(ends):
                    hu = bits[e] & ((comp & bu) != 0)
                    hv = bits[e] & ((comp & bv) != 0)
                    comp |= np.where(hu, bv, 0) | np.where(hv, bu, 0)
                if np.array_equal(before, comp):
                    break
            r = np.zeros(masks.shape, dtype=np.int64)
            for j in range(self.n_t):
                r |= ((comp >> lab[j + 1]) & 1) << j
            self._reach_all = r
        return self._reach_all

    def outcomes(self, tm: int, um: int) -> list[tuple[int, float, list[tuple[int, float]]]]:
        """Partially clairvoyant outcome groups of the ambiguous edges (edges independent).

        The ``clairvoyant`` most influential ambiguous edges are enumerated open/blocked;
        the others count as open for distances. Each group is (open mask for distances,
        the group's probability, [(bitmask Z of targets outside the known component that
        the full realisation connects, probability)]).
        """
        amb = [e for e in range(self.k) if (self.all_edges & ~tm & ~um) >> e & 1]
        chosen = sorted(amb, key=lambda e: -self.score[e])[: self.clairvoyant]
        cmask = sum(1 << e for e in chosen)
        rest = sum(1 << e for e in amb) & ~cmask
        # An edge with both endpoints already reachable over known-open edges cannot change
        # reachability: unless it is one of the clairvoyant ones it is summed out (its two
        # outcomes' probabilities add to one), which keeps the enumeration small.
        dk0 = self.dist(tm)[0]
        enum = [
            e
            for e in amb
            if (cmask >> e & 1) or not (dk0[self.eu[e]] < INF and dk0[self.ev[e]] < INF)
        ]
        m = len(enum)
        combos = (np.arange(1 << m, dtype=np.int64)[:, None] >> np.arange(m)) & 1  # 2^m × m
        bits = np.array([1 << e for e in enum], dtype=np.int64)
        masks = tm | (combos @ bits if m else np.zeros(1, dtype=np.int64))
        post, _ = self.posterior(tm, um)
        pe = self.mix_p[:, enum]  # scenarios × m; edges independent given the scenario
        per = np.where(combos[None, :, :] == 1, 1.0 - pe[:, None, :], pe[:, None, :])
        probs = post @ np.prod(per, axis=2)
        known = self.reach(tm)
        table = self.reach_all()
        if table is not None:
            z = table[masks] & ~known
        else:
            z = np.array([self.reach(int(x)) & ~known for x in masks], dtype=np.int64)
        gkey = masks & cmask
        keys, inv = np.unique(gkey * (1 << self.n_t) + z, return_inverse=True)
        pk = np.bincount(inv, weights=probs, minlength=len(keys))
        groups: dict[int, list[tuple[int, float]]] = {}
        for key_, pp in zip(keys.tolist(), pk.tolist(), strict=True):
            groups.setdefault(key_ >> self.n_t, []).append((key_ & ((1 << self.n_t) - 1), pp))
        return [(int(tm | g | rest), sum(pp for _, pp in zl), zl) for g, zl in groups.items()]

    def boundary_bound(self, tm: int, um: int) -> list[float] | None:
        """Per key node a: min over endpoints b (inside the known component) of ambiguous
        edges leaving it of d_opt(a, b) + d_opt(b, start); None when there is none."""
        dk0 = self.dist(tm)[0]
        do = self.dist(self.all_edges & ~um)
        bs = []
        amb = self.all_edges & ~tm & ~um
        for e in range(self.k):
            if amb >> e & 1:
                iu, iv = math.isfinite(dk0[self.eu[e]]), math.isfinite(dk0[self.ev[e]])
                if iu and not iv:
                    bs.append(self.eu[e])
                elif iv and not iu:
                    bs.append(self.ev[e])
        if not bs:
            return None
        b = np.array(bs)
        return np.min(do[:, b] + do[b, 0][None, :], axis=1).tolist()

    def posterior(self, tm: int, um: int) -> tuple[np.ndarray, list[float]]:
        """Scenario weights given the observations (Bayes) and each edge's p_block then."""
        like = self.mix_w.copy()
        for e in range(self.k):
            if tm >> e & 1:
                like *= 1.0 - self.mix_p[:, e]
            elif um >> e & 1:
                like *= self.mix_p[:, e]
        total = like.sum()
        post = like / total if total > 0 else self.mix_w  # zero-probability branch: any
        return post, (post @ self.mix_p).tolist()

    def settle(self, tm: int, um: int) -> tuple[int, int]:
        """Ambiguous edges whose posterior p_block is 0 or 1 are as good as known."""
        _, pb = self.posterior(tm, um)
        for e in range(self.k):
            if not (tm | um) >> e & 1:
                if pb[e] <= 0.0:
                    tm |= 1 << e
                elif pb[e] >= 1.0:
                    um |= 1 << e
        return tm, um

    def plan(self, tm: int, um: int) -> Plan:
        """Everything the heuristic and the expansion need for one information state
        (the masks settled first, so equivalent information shares one plan)."""
        key = (tm, um)
        pl = self._plans.get(key)
        if pl is None and len(self.mix_w) > 1:
            st = self.settle(tm, um)
            if st != key:
                pl = self._plans[key] = self.plan(*st)
                return pl
        if pl is None:
            opt = self.all_edges & ~um
            reach_k = self.reach(tm)
            pend = self.reach(opt) & ~reach_k
            exact_opt = opt == tm
            pl = Plan(
                tm=tm,
                um=um,
                reach_k=reach_k,
                pend_all=pend,
                opt=self.tours(opt),
                known=self.tours(tm),
                exact_opt=exact_opt,
                groups=[]
                if exact_opt
                else [(self.tours(m), pg, zl) for m, pg, zl in self.outcomes(tm, um)],
                bmin=self.boundary_bound(tm, um) if pend else None,
                d=self.dist(tm),
                pblock=self.posterior(tm, um)[1],
            )
            self._plans[key] = pl
        return pl

    # -- heuristic ---------------------------------------------------------------------------
    def evaluate(self, a: int, s: int, pl: Plan) -> tuple[float, bool]:
        """(lower bound, exact?) for state (a, s) under information ``pl``; see the module
        docstring. Pure Python over cached rows: this runs once per created state."""
        rows = pl.rows.get(a)
        if rows is None:
            rows = (
                pl.opt.rowlist(a),
                [(t.rowlist(a), pg, zl) for t, pg, zl in pl.groups],
                pl.known.rowlist(a),
            )
            pl.rows[a] = rows
        opt_row, groups, known_row = rows
        r = pl.reach_k & ~s
        pending = pl.pend_all & ~s
        h1 = opt_row[r]
        if pl.exact_opt:
            return h1, not pending
        h = 0.0
        if pending:
            bm = pl.bmin
            floor = h1 if bm is None or bm[a] < h1 else bm[a]
            for row, _pg, zl in groups:
                base = row[r]
                if base < floor:
                    base = floor
                for z, pz in zl:
                    q = z & ~s
                    h += pz * (row[r | q] if q else base)
            return (h if h > floor else floor), False
        for row, pg, _zl in groups:
            h += pg * row[r]
        if h < h1:
            h = h1
        ub = known_row[r]
        if ub <= h + EPS * max(1.0, ub):
            return ub, True
        return h, False

    # -- policy output ------------------------------------------------------------------------
    def info_str(self, tm: int, um: int) -> str:
        return "".join("T" if tm >> e & 1 else "U" if um >> e & 1 else "A" for e in range(self.k))

    def visited_ids(self, s: int) -> list[int]:
        return [t for j, t in enumerate(self.graph.targets) if s >> j & 1]

    def policy(
        self,
        root: OrNode,
        expected: float,
        complete: Callable[[dict[str, Any], Callable[[dict[str, Any]], int]], int] | None = None,
    ) -> dict[str, Any]:
        """Walk the best actions from the root into a DAG of OR/AND nodes with ids.

        ``complete(state, new)`` continues the policy from an unexpanded state of an
        unfinished search (anytime mode), appending nodes with ``new(node) -> id`` and
        returning the id of the first; without it every reached state must be solved.
        """
        nodes: list[dict[str, Any]] = []
        ids: dict[tuple[int, int, int, int], int] = {}

        def new(node: dict[str, Any]) -> int:
            node["id"] = len(nodes)
            nodes.append(node)
            return node["id"]

        def emit(n: OrNode) -> int:
            keyt = (n.a, n.s, n.tm, n.um)
            if keyt in ids:
                return ids[keyt]
            state = {
                "at": self.key[n.a],
                "visited": self.visited_ids(n.s),
                "info": self.info_str(n.tm, n.um),
            }
            if not n.tour and (n.actions is None or n.best is None):
                if complete is None:
                    raise SolverError("policy reaches an unexpanded state; pass complete=")
                nid = complete(state, new)
                ids[keyt] = nid
                return nid
            if n.tour or n.best is None:
                return emit_tour(n, state, keyt)
            act = n.best
            node: dict[str, Any] = {"kind": "or", "state": state, "action": None, "next": None}
            nid = new(node)
            ids[keyt] = nid
            to = self.key[act.node]
            if act.kind == HOME:
                node["action"] = {
                    "kind": "home",
                    "to": self.graph.start,
                    "edge_id": -1,
                    "cost": act.cost,
                }
            elif act.kind == MOVE:
                node["action"] = {"kind": "move", "to": to, "edge_id": -1, "cost": act.cost}
                node["next"] = emit(act.child)  # type: ignore[arg-type]
            else:
                node["action"] = {
                    "kind": "attempt",
                    "to": to,
                    "edge_id": act.edge,
                    "cost": act.cost,
                }
                and_node: dict[str, Any] = {
                    "kind": "and",
                    "edge_id": act.edge,
                    "p_traversable": 1.0 - act.p,
                }
                node["next"] = new(and_node)
                and_node["traversable"] = emit(act.child)  # type: ignore[arg-type]
                and_node["blocked"] = emit(act.blocked)  # type: ignore[arg-type]
            return nid

        def emit_tour(n: OrNode, state: dict[str, Any], keyt: tuple[int, int, int, int]) -> int:
            r = self.reach(n.tm) & ~n.s
            tours = self.tours(n.tm)
            order = tours.order(n.a, r)
            d = self.dist(n.tm)
            first = None
            prev: dict[str, Any] | None = None
            cur, s = n.a, n.s
            for j in [*order, None]:
                st = {"at": self.key[cur], "visited": self.visited_ids(s), "info": state["info"]}
                if j is None:
                    act = {
                        "kind": "home",
                        "to": self.graph.start,
                        "edge_id": -1,
                        "cost": float(d[cur, 0]),
                    }
                else:
                    act = {
                        "kind": "move",
                        "to": self.graph.targets[j],
                        "edge_id": -1,
                        "cost": float(d[cur, j + 1]),
                    }
                nid = new({"kind": "or", "state": st, "action": act, "next": None})
                if prev is not None:
                    prev["next"] = nid
                prev = nodes[nid]
                if first is None:
                    first = nid
                    ids[keyt] = nid
                if j is not None:
                    cur, s = j + 1, s | (1 << j)
            assert first is not None
            return first

        root_id = emit(root)
        for node in nodes:
            if node["kind"] == "or":
                node["action"]["via"] = self.via(node)
        return {"expected_cost": expected, "lower_bound": expected, "root": root_id, "nodes": nodes}

    def via(self, node: dict[str, Any]) -> list[int]:
        """Intermediate node ids of the action's shortest known-open path (graph node ids)."""
        src, dst = node["state"]["at"], node["action"]["to"]
        if src == dst:
            return []
        paths = self._paths.get((node["state"]["info"], src))
        if paths is None:
            import networkx as nx

            paths = nx.single_source_dijkstra_path(
                self.known_graph(node["state"]["info"]), src, weight="w"
            )
            self._paths[(node["state"]["info"], src)] = paths
        return [int(x) for x in paths[dst][1:-1]]

    def known_graph(self, info: str) -> Any:
        """networkx graph of the deterministic edges plus the edges known traversable."""
        import networkx as nx

        g = nx.Graph()
        g.add_nodes_from(range(self.graph.n_nodes))
        known = [(e.u, e.v, e.length) for e in self.graph.edges]
        known += [
            (e.u, e.v, e.length)
            for i, e in enumerate(self.graph.stochastic_edges)
            if info[i] == "T"
        ]
        for u, v, w in known:
            if not g.has_edge(u, v) or g[u][v]["w"] > w:
                g.add_edge(u, v, w=w)
        return g


class _SharedTours(Tours):
    """A ``Tours`` sharing another's target table G but with its own rows ``d[a, :]``."""

    def __init__(self, base: Tours, d: np.ndarray) -> None:  # noqa: D107
        self.d = d
        self.n_t = base.n_t
        self.g = base.g
        self.with_bit = base.with_bit
        self._rows = {}
        self._lists = {}


# -- AO* -----------------------------------------------------------------------------------------
class AOStar:
    """AO* over the PCCTP state DAG (see the module docstring)."""

    def __init__(self, problem: Problem, config: SolverConfig | None = None) -> None:
        self.p = problem
        self.config = config or SolverConfig()
        self.nodes: dict[int, OrNode] = {}
        self.expansions = 0
        p = problem
        self._sa = max(1, len(p.key)).bit_length()
        self._ss = self._sa + p.n_t
        self._st = self._ss + p.k

    def node(self, a: int, s: int, pl: Plan) -> OrNode:
        """The unique node of a state, created with its heuristic bound on first sight."""
        key = a | s << self._sa | pl.tm << self._ss | pl.um << self._st
        n = self.nodes.get(key)
        if n is None:
            f, exact = self.p.evaluate(a, s, pl)
            n = OrNode(a, s, pl, f, exact)
            self.nodes[key] = n
        return n

    def expand(self, n: OrNode) -> None:
        """Create n's actions and children (new children get their bound), then back up."""
        p = self.p
        self.expansions += 1
        nodes, evaluate = self.nodes, p.evaluate
        sa, ss, st = self._sa, self._ss, self._st
        pl = n.plan
        tm, um, s = pl.tm, pl.um, n.s
        d = pl.d
        da = pl.dlists.get(n.a)
        if da is None:
            da = pl.dlists[n.a] = d[n.a].tolist()
        r = pl.reach_k & ~s
        pending = pl.pend_all & ~s
        acts: list[Action] = []

        def child(a: int, sv: int, cpl: Plan) -> OrNode:
            key = a | sv << sa | cpl.tm << ss | cpl.um << st
            c = nodes.get(key)
            if c is None:
                f, exact = evaluate(a, sv, cpl)
                c = nodes[key] = OrNode(a, sv, cpl, f, exact)
            c.parents.append(n)
            return c

        j = 0
        rr = r
        while rr:
            if rr & 1:
                t = j + 1
                acts.append(Action(MOVE, t, da[t], -1, child(t, s | (1 << j), pl)))
            rr >>= 1
            j += 1
        amb = p.all_edges & ~tm & ~um
        n_t = p.n_t
        e = 0
        while amb >> e:
            # An edge no shorter than the known path between its endpoints is useless:
            # opening it changes no distance or reachability, so attempting it is dominated.
            if amb >> e & 1 and d[p.eu[e], p.ev[e]] > p.elen[e]:
                pe = pl.pblock[e]
                nxt = pl.succ.get(e)
                if nxt is None:
                    nxt = pl.succ[e] = (p.plan(tm | (1 << e), um), p.plan(tm, um | (1 << e)))
                pl_t, pl_b = nxt
                for u, v in ((p.eu[e], p.ev[e]), (p.ev[e], p.eu[e])):
                    cu = da[u]
                    if cu == INF:
                        continue
                    s1 = s | (1 << (u - 1)) if 1 <= u <= n_t else s
                    s2 = s1 | (1 << (v - 1)) if 1 <= v <= n_t else s1
                    acts.append(
                        Action(
                            ATTEMPT,
                            u,
                            cu,
                            e,
                            child(v, s2, pl_t),
                            child(u, s1, pl_b),
                            pe,
                            1.0 - pe,
                            p.elen[e],
                            p.ecb[e],
                        )
                    )
            e += 1
        if not r and not pending:
            acts.append(Action(HOME, 0, da[0]))
        n.actions = acts
        self.update(n)
        self.backup(n)

    def update(self, n: OrNode) -> bool:
        """Recompute n's bound and solved flag from its actions; True when either changed."""
        best, bv = None, INF
        for act in n.actions:  # type: ignore[union-attr]
            k = act.kind
            if k == ATTEMPT:
                v = (
                    act.cost
                    + act.q * (act.len_t + act.child.f)  # type: ignore[union-attr]
                    + act.p * (act.cost_b + act.blocked.f)
                )  # type: ignore[union-attr]
            elif k == MOVE:
                v = act.cost + act.child.f  # type: ignore[union-attr]
            else:
                v = act.cost
            if v < bv:
                best, bv = act, v
        if best is None:
            solved = False
        elif best.kind == ATTEMPT:
            solved = best.child.solved and best.blocked.solved  # type: ignore[union-attr]
        elif best.kind == MOVE:
            solved = best.child.solved  # type: ignore[union-attr]
        else:
            solved = True
        new_f = bv if solved else (bv if bv > n.f else n.f)
        changed = new_f != n.f or solved != n.solved or best is not n.best
        n.f, n.best, n.solved = new_f, best, solved
        return changed

    def backup(self, n: OrNode) -> None:
        """Propagate a change of n up the DAG, only through parents whose best action uses
        the changed node: bounds only grow, so a parent's minimum moves only through its
        best action, and a child becoming solved matters only there."""
        stack = [n]
        while stack:
            c = stack.pop()
            for m in c.parents:
                b = m.best
                if b is None or (b.child is not c and b.blocked is not c):
                    continue
                if self.update(m):
                    stack.append(m)

    def tip(self, root: OrNode) -> OrNode | None:
        """An unexpanded, unsolved node of the current best partial policy (None: solved)."""
        n = root
        while not root.solved:
            if n.actions is None:
                return n
            best = n.best
            assert best is not None
            kids = [c for c in best.children() if not c.solved]
            if not kids:
                # All children of the best action are solved but n was not refreshed.
                if self.update(n):
                    self.backup(n)
                n = root
                continue
            if len(kids) == 2:
                # The attempt's outcome with the larger probability-weighted bound first.
                wt = (1.0 - best.p) * (kids[0].f + 1.0)
                wb = best.p * (kids[1].f + 1.0)
                n = kids[0] if wt >= wb else kids[1]
            else:
                n = kids[0]
        return None

    def run(self) -> tuple[OrNode, bool]:
        p = self.p
        root = self.node(p.a0, p.s0, p.plan(p.tm0, p.um0))
        cfg = self.config
        t_end = None if cfg.time_limit_s is None else time.perf_counter() + cfg.time_limit_s
        while not root.solved:
            tip = self.tip(root)
            if tip is None:
                break
            self.expand(tip)
            if (self.expansions & 63) == 0:
                if t_end is not None and time.perf_counter() > t_end:
                    return root, False
            if cfg.max_expansions is not None and self.expansions >= cfg.max_expansions:
                return root, False
        return root, True


def solve(
    graph: MissionGraph,
    state: MissionState | None = None,
    config: SolverConfig | None = None,
) -> Solution:
    """Solve the PCCTP exactly from the start (or a mid-mission ``state``)."""
    t0 = time.perf_counter()
    problem = Problem(graph, state, clairvoyant=(config or SolverConfig()).clairvoyant_edges)
    search = AOStar(problem, config)
    root, done = search.run()
    return Solution(
        status="ok" if done else "timeout",
        expected_cost=root.f if done else None,
        lower_bound=root.f,
        expansions=search.expansions,
        states=len(search.nodes),
        seconds=time.perf_counter() - t0,
        problem=problem,
        root=root,
    )
