"""The reference solver for Lateral BIT*: a grid Dijkstra on the same metric, in the same
(p, q) window and clearance field, for benchmarks and tests to compare the planner with.

Source: Dijkstra, "A note on two problems in connexion with graphs", Numerische Mathematik
1 (1959) — shortest paths, here ``scipy.sparse.csgraph.dijkstra``; on the 16-connected
lattice (the 8 neighbours plus the 8 knight moves, which add the headings ±26.6° and
±63.4° to the 8-neighbourhood's multiples of 45°), the usual refinement of a grid graph
towards continuous shortest paths. The metric, window and field are
:mod:`.lateral_bitstar`'s.

**Graph.** Nodes are the (p, q) raster of the planner's :class:`~.lateral_bitstar.Window`
at ``spacing_m`` (0.25 m; the same raster as :meth:`LateralPlanner.connectivity`) where
:meth:`ClearanceField.free` holds at the node's ENU point, plus two exact nodes: the boat's
(p, q) and (p_end, 0). The field is the planner's own (:meth:`LateralPlanner.window`,
:meth:`LateralPlanner.search_field`: :meth:`~LateralPlanner.field_for` relaxed around the
boat exactly as :meth:`LateralPlanner.plan` does). Raster edges join each node to its 16
neighbours (±1/±2 steps: the 8 neighbours and the 8 knight moves); the two exact nodes are
joined to every raster node within a knight move (√5 · spacing). An edge exists when its
straight (p, q) motion is free at ENU points at most ``check_step_m`` (0.25 m) apart — the
count from :meth:`CurvilinearFrame.enu_length_bound`, as ``Search.edge`` — evaluated
for all edges of one direction at once. Its weight is :func:`~.lateral_bitstar.lateral_cost`
(metres of weighted length), times 1 + ``unknown_cost`` · (fraction of the motion's check
points in unknown cells) when the field has unknown cells, as ``Search.motion_cost`` (the
count of points comes from the bound of a whole lattice direction, so it can exceed the
planner's count for the same motion by a point or two).

**Root.** Dijkstra runs from the boat. The root is (p_end, 0) when it is reached; otherwise
the reached raster node with the largest p, then the smallest |q| (the rule of
:meth:`LateralPlanner.plan` when (p_end, 0) is blocked or not reachable from the boat); and
the window is unsolvable when nothing within ``min_reach_m`` (the planner's
max(window_length / 4, 2 m)) of p_end is reached, or the boat is not free.

**Known bias.** Lattice paths can only turn at nodes and run in 16 headings, so lattice
costs are ≥ the continuous optimum in the same metric, typically by ~1–3 % (the 16-heading
bound on a straight run is 1/cos(13.3°) − 1 ≈ 2.8 %; zig-zags over many nodes average
lower); a corridor narrower than the raster can resolve (no free node inside it) is
missed, so the reference may call a window unsolvable that a continuous planner threads.
Costs are in metres of the lateral metric, (p, q) in metres.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from services.planner import raster
from services.planner.collision import ClearanceField, Grid
from services.planner.curvilinear import CurvilinearFrame
from services.planner.lateral_bitstar import LateralPlanner, Window, lateral_cost, motion_samples

DIRECTIONS = (*raster.KING, *raster.KNIGHT)
"""One of each ± pair of the 16-neighbourhood (edges are undirected)."""


def _samples(bound_m: float, step_m: float) -> np.ndarray:
    """Fractions along a motion of ENU length ≤ ``bound_m`` at which it is checked (the
    planner's count, :func:`~.lateral_bitstar.motion_samples`)."""
    return np.linspace(0.0, 1.0, motion_samples(bound_m, step_m))


def _weights(
    frame: CurvilinearFrame,
    fld: ClearanceField,
    p1: np.ndarray,
    q1: np.ndarray,
    p2: np.ndarray,
    q2: np.ndarray,
    alpha: float,
    unknown_cost: float,
) -> np.ndarray:
    """Weights of the straight (p, q) motions p1,q1 → p2,q2 (broadcast arrays of one
    shape); inf where a motion is not free."""
    p1, q1, p2, q2 = np.broadcast_arrays(*(np.asarray(a, float) for a in (p1, q1, p2, q2)))
    dp, dq = p2 - p1, q2 - q1
    qmax = float(max(np.abs(q1).max(initial=0.0), np.abs(q2).max(initial=0.0)))
    dpm, dqm = float(np.abs(dp).max(initial=0.0)), float(np.abs(dq).max(initial=0.0))
    bound = frame.enu_length_bound(dpm, dqm, qmax)
    t = _samples(bound, fld.params.check_step_m)
    xy = frame.to_enu(p1[..., None] + t * dp[..., None], q1[..., None] + t * dq[..., None])
    free = fld.free(xy).all(axis=-1)
    w = np.asarray(lateral_cost(p1, q1, p2, q2, alpha), float)
    if unknown_cost > 0 and fld.any_unknown:
        w = w * (1.0 + unknown_cost * fld.unknown(xy).mean(axis=-1))
    return np.where(free, np.maximum(w, 1e-12), np.inf)


def _block_weights(
    frame: CurvilinearFrame,
    fld: ClearanceField,
    p_a: np.ndarray,
    q_b: np.ndarray,
    dp: float,
    dq: float,
    alpha: float,
    unknown_cost: float,
    unknown_ends: tuple[np.ndarray, np.ndarray],
) -> np.ndarray:
    """Weights (a×b) of the motions (p_a[i], q_b[j]) → (p_a[i] + dp, q_b[j] + dq), one
    lattice direction at once; inf where a motion is not free. ENU points come from the
    frame's linearity in q at fixed p (xy = base(p) + q · miter(p)), so ``to_enu`` runs on
    the a × n arc lengths only; ``unknown_ends``: the unknown flags (a×b) of the motions'
    start and end nodes."""
    qmax = float(max(np.abs(q_b).max(), np.abs(q_b + dq).max()))
    bound = frame.enu_length_bound(dp, dq, qmax)

    def enu(t: np.ndarray) -> np.ndarray:
        p = p_a[:, None] + t * dp  # a×n
        base = frame.to_enu(p, np.zeros_like(p))
        miter = frame.to_enu(p, np.ones_like(p)) - base
        q = q_b[:, None] + t * dq  # b×n
        return base[:, None] + q[None, :, :, None] * miter[:, None]  # a×b×n×2

    inner = _samples(bound, fld.params.check_step_m)[1:-1]  # the endpoints are nodes
    shape = (len(p_a), len(q_b))
    free = fld.free(enu(inner)).all(axis=-1) if inner.size else np.ones(shape, dtype=bool)
    w = np.asarray(
        lateral_cost(p_a[:, None], q_b[None, :], p_a[:, None] + dp, q_b[None, :] + dq, alpha)
    )
    if unknown_cost > 0 and fld.any_unknown:
        ends = unknown_ends[0].astype(float) + unknown_ends[1]
        inner_unk = fld.unknown(enu(inner)).sum(axis=-1) if inner.size else 0.0
        w = w * (1.0 + unknown_cost * (ends + inner_unk) / (inner.size + 2))
    return np.where(free, np.maximum(w, 1e-12), np.inf)


def lattice_solve(
    frame: CurvilinearFrame,
    fld: ClearanceField,
    w: Window,
    alpha: float,
    unknown_cost: float,
    spacing_m: float = 0.25,
    min_reach_m: float = 10.0,
) -> tuple[bool, float, np.ndarray]:
    """Dijkstra over the window ``w`` of ``frame`` in the field ``fld`` (module doc):
    (solvable, cost in metres of the metric, path as (p, q) vertices m×2 from the boat to
    the root; inf and 0×2 when unsolvable)."""
    none = (False, math.inf, np.zeros((0, 2)))
    pb, qb = w.boat
    if not fld.free(frame.to_enu(np.array([pb]), np.array([qb])))[0]:
        return none
    step, unk = spacing_m, unknown_cost
    ps = np.arange(w.p_min, w.p_max + 1e-9, step)
    qs = np.arange(w.q_min, w.q_max + 1e-9, step)
    n_p, n_q = len(ps), len(qs)
    pp, qq = np.meshgrid(ps, qs, indexing="ij")
    node_xy = frame.to_enu(pp, qq)
    node_free = fld.free(node_xy)
    node_unk = fld.unknown(node_xy)
    ids = np.arange(n_p * n_q).reshape(n_p, n_q)
    boat, end = n_p * n_q, n_p * n_q + 1
    rows, cols, vals = [], [], []
    for di, dj in DIRECTIONS:
        a, b = raster.blocks((n_p, n_q), di, dj)
        (i0, i1), (j0, j1) = (a[0].start, a[0].stop), (a[1].start, a[1].stop)
        if i1 <= i0 or j1 <= j0:
            continue
        both = node_free[a] & node_free[b]
        if not both.any():
            continue
        wt = _block_weights(
            frame,
            fld,
            ps[i0:i1],
            qs[j0:j1],
            di * step,
            dj * step,
            alpha,
            unk,
            (node_unk[a], node_unk[b]),
        )
        ok = both & np.isfinite(wt)
        rows.append(ids[a][ok])
        cols.append(ids[b][ok])
        vals.append(wt[ok])
    # the exact boat and (p_end, 0) nodes, joined to free raster nodes within a knight move
    reach_r = math.sqrt(5.0) * spacing_m + 1e-9
    end_free = bool(fld.free(frame.to_enu(np.array([w.p_end]), np.zeros(1)))[0])
    for node, (p0, q0) in ((boat, (pb, qb)), (end, (w.p_end, 0.0))):
        if node == end and not end_free:
            continue
        near = node_free & (np.hypot(pp - p0, qq - q0) <= reach_r)
        if not near.any():
            continue
        wt = _weights(frame, fld, p0, q0, pp[near], qq[near], alpha, unknown_cost)
        ok = np.isfinite(wt)
        rows.append(np.full(int(ok.sum()), node))
        cols.append(ids[near][ok])
        vals.append(wt[ok])
    if end_free and math.hypot(w.p_end - pb, qb) <= reach_r:
        wt = _weights(frame, fld, pb, qb, w.p_end, 0.0, alpha, unknown_cost)
        if np.isfinite(wt):
            rows.append(np.array([boat]))
            cols.append(np.array([end]))
            vals.append(np.atleast_1d(wt))
    n = n_p * n_q + 2
    if rows:
        graph = coo_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
        ).tocsr()
    else:
        graph = coo_matrix((n, n)).tocsr()
    dist, pred = dijkstra(graph, directed=False, indices=boat, return_predecessors=True)
    if math.isfinite(dist[end]):
        root = end
    else:
        reached = np.isfinite(dist[: n_p * n_q]).reshape(n_p, n_q)
        cols_reached = np.nonzero(reached.any(axis=1))[0]
        if cols_reached.size == 0 or ps[cols_reached.max()] < w.p_end - min_reach_m:
            return none
        i = int(cols_reached.max())
        j = int(np.argmin(np.where(reached[i], np.abs(qs), np.inf)))
        root = int(ids[i, j])
    chain = [root]
    while chain[-1] != boat:
        chain.append(int(pred[chain[-1]]))
    chain.reverse()

    def pq(k: int) -> tuple[float, float]:
        if k == boat:
            return (pb, qb)
        if k == end:
            return (w.p_end, 0.0)
        return (float(ps[k // n_q]), float(qs[k % n_q]))

    return True, float(dist[root]), np.array([pq(k) for k in chain], dtype=np.float64)


def lattice_plan(
    planner: LateralPlanner,
    grid: Grid,
    global_path: np.ndarray | CurvilinearFrame,
    boat_xy: np.ndarray,
    edge_id: int = -1,
    p_hint: float | None = None,
    spacing_m: float = 0.25,
) -> tuple[bool, float, np.ndarray]:
    """:func:`lattice_solve` on the window and field ``planner.plan`` would search for the
    same arguments: (solvable, cost (m of the metric), path (p, q) m×2 boat → root)."""
    frame = (
        global_path if isinstance(global_path, CurvilinearFrame) else CurvilinearFrame(global_path)
    )
    w = planner.window(frame, np.asarray(boat_xy, float), edge_id >= 0, p_hint)
    fld = planner.search_field(grid, frame, w, np.asarray(boat_xy, float))
    P = planner.params
    return lattice_solve(
        frame,
        fld,
        w,
        P.lateral_weight,
        planner.collision.unknown_cost,
        spacing_m,
        max(P.window_length_m / 4, 2.0),
    )
