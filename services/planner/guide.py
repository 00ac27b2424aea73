"""Guided sampling for Lateral BIT*'s first solution: a coarse route through the window's
free raster, and the acceptance rule that concentrates BIT*'s first batches around it and
around the global path.

Source: Huang, Dugmag, Barfoot, Shkurti, "Stochastic Planning for ASV Navigation Using
Satellite Images" (ICRA 2023), Sec. "Local Path Tracking and Control" (the seeded first
batch this replaces); Hsu, Jiang, Reif, Sun, "The bridge test for sampling narrow passages
with probabilistic roadmap planners" (ICRA 2003) — sampling biased towards narrow passages;
Gammell, Srinivasa, Barfoot, "Batch Informed Trees (BIT*)" (ICRA 2015) as OMPL implements it
(its radius from the kept samples, ``ImplicitGraph::updateNearestTerms``).

Why. Lateral BIT* pre-seeds samples along the global path (q = 0, every 0.5 m) before the
random ones (Huang et al., ICRA 2023, Sec. "Local Path Tracking and Control"; Sehn et al.
2023, Sec. III) so that its first solution comes fast. OMPL 2.0.1's Python bindings give no
hook into BIT*'s sampler (``lateral_bitstar``'s module doc), and uniform samples thread a
narrow gap — a 2.5 m opening leaves a corridor a few decimetres wide once the clearance is
taken off both sides — only after many batches. Biased sampling for narrow passages is the
usual remedy (Hsu et al.); BIT* keeps its guarantees for any sampling of the first batches
as long as later ones cover the informed set.

How. The search starts as the paper's: uniform batches. Only when it has no solution after
``after_s`` does the guide start (``lateral_bitstar.LateralPlanner.plan``). The coarse route
is the shortest path in the lateral metric (1 + α q̄²)·length through the free cells of the
planner's (p, q) connectivity raster (``LateralPlanner.connectivity``; 8 neighbours and
knight moves), from the boat's cell to the root's (``scipy.sparse.csgraph.dijkstra``). Its
*bottlenecks* are the route points in a narrow gap: less than ``narrow_share`` of the raster
square of side ``narrow_box_m`` around them is free (a route along one wall sees about half
of it free) and their free radius (``ClearanceField.free_radius``: how far the point is
from losing its clearance) is below ``bottleneck_m``. The *tubes* are the raster cells
within ``tube_m`` of a route point at most ``extend_m`` of route length from a bottleneck (the
passage and its approaches). OMPL's BITstar draws each batch's candidates uniformly in the
window and keeps those its state validity checker accepts; while guided, the checker also
*thins*: a free candidate in the tubes is always kept, one outside with probability
``outside_accept`` (rejection sampling: the kept samples have density ∝ 1 in the tubes and
∝ ``outside_accept`` elsewhere). The guided batches have ``candidates`` candidates, and
``outside_accept`` keeps about the configured batch size outside the tubes. From the first
solution on, the checker stops thinning and BIT*'s own informed sampling covers the informed
set uniformly, as without a guide. The route is only a sampling density: it is never
published or collision-checked as a path; BIT*'s motions are checked as always. Units:
metres in (p, q).
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from services.planner import raster


@dataclass
class GuideParams:
    """Guided-sampling settings (``[planner.guide]`` in TOML; module doc)."""

    enabled: bool = True
    """Guide a search whose uniform batches find nothing in ``after_s``."""
    after_s: float = 0.1
    """Wall time (s) of plain uniform batches before the guide starts."""
    bottleneck_m: float = 0.5
    """Route points with less free radius than this (m) can be bottlenecks."""
    narrow_box_m: float = 2.0
    """Side (m) of the square around a route point whose free share is measured."""
    narrow_share: float = 0.35
    """Route points whose square is less free than this share are bottlenecks (a route
    along one wall sees about half of it free, a narrow gap much less)."""
    extend_m: float = 2.0
    """Tubes run this far (m of route) either side of a bottleneck."""
    tube_m: float = 0.4
    """Half-width (m) of the tubes."""
    candidates: int = 3000
    """BIT*'s candidates per guided batch."""

    def __post_init__(self) -> None:
        if self.after_s < 0 or self.candidates < 1:
            raise ValueError("guide after_s must be >= 0 and candidates >= 1")
        if min(self.bottleneck_m, self.narrow_box_m, self.extend_m, self.tube_m) <= 0:
            raise ValueError("guide bottleneck_m, narrow_box_m, extend_m, tube_m must be > 0")
        if not 0 < self.narrow_share < 1:
            raise ValueError("guide narrow_share must be in (0, 1)")


def coarse_route(
    reach: np.ndarray,
    ps: np.ndarray,
    qs: np.ndarray,
    start: tuple[int, int],
    goal: tuple[int, int],
    alpha: float,
) -> np.ndarray:
    """The cheapest route in the lateral metric through the cells ``reach`` (n_p × n_q bool,
    the raster ``ps`` × ``qs`` in m; 8 neighbours and knight moves, as the connectivity
    check) from raster cell ``start`` to ``goal``: (p, q) points m×2 (empty when ``goal``
    is not reached)."""
    n_p, n_q = reach.shape
    step = float(ps[1] - ps[0]) if n_p > 1 else float(qs[1] - qs[0])
    rows, cols, vals = [], [], []
    for di, dj in (*raster.KING, *raster.KNIGHT):
        a, b = raster.pairs(reach, di, dj)
        qa, qb = qs[a % n_q], qs[b % n_q]
        w = (1.0 + alpha * (qa * qa + qa * qb + qb * qb) / 3.0) * (step * math.hypot(di, dj))
        rows.append(a)
        cols.append(b)
        vals.append(w)
    n = n_p * n_q
    graph = coo_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
    ).tocsr()
    s, g = start[0] * n_q + start[1], goal[0] * n_q + goal[1]
    dist, pred = dijkstra(graph, directed=False, indices=s, return_predecessors=True)
    if not math.isfinite(dist[g]):
        return np.zeros((0, 2))
    chain = [g]
    while chain[-1] != s:
        chain.append(int(pred[chain[-1]]))
    k = np.asarray(chain[::-1])
    return np.column_stack([ps[k // n_q], qs[k % n_q]])


@dataclass
class SamplingGuide:
    """The tubes on the (p, q) raster and the thinning rule (module doc)."""

    tubes: np.ndarray
    """n_p × n_q bool: raster cells within ``tube_m`` of the route near a bottleneck."""
    p0: float
    q0: float
    step: float
    candidates: int
    """BIT*'s candidates per guided batch."""
    outside_accept: float
    """Probability that a free candidate outside the tubes is kept."""
    route: np.ndarray
    """The coarse route, (p, q) m×2 from the boat (for drawing and tests)."""
    bottlenecks: np.ndarray
    """The route's bottleneck points, (p, q) k×2."""
    seed: int = 0
    active: bool = True
    """Thinning on (until the search's first solution)."""

    def __post_init__(self) -> None:
        self._rng = random.Random(self.seed or None)
        self._tubes = self.tubes.tolist()  # plain lists: the lookup runs per BIT* candidate
        self._shape = self.tubes.shape

    @classmethod
    def build(
        cls,
        reach: np.ndarray,
        ps: np.ndarray,
        qs: np.ndarray,
        free_radius: Callable[[np.ndarray, np.ndarray], np.ndarray],
        cells: tuple[tuple[int, int], tuple[int, int]],
        alpha: float,
        params: GuideParams,
        samples: int,
        seed: int = 0,
    ) -> SamplingGuide | None:
        """The guide for the raster ``reach`` (module doc) from the boat's to the root's
        raster cell (``cells``); ``free_radius(p, q)`` the free radius (m) at (p, q) points;
        ``samples`` to keep per guided batch. None when the route does not reach the root
        or has no bottleneck (uniform batches will do)."""
        route = coarse_route(reach, ps, qs, cells[0], cells[1], alpha)
        if len(route) == 0:
            return None
        step = float(ps[1] - ps[0])
        ij = np.rint((route - (ps[0], qs[0])) / step).astype(int)
        size = 2 * int(round(params.narrow_box_m / (2 * step))) + 1
        share_free = ndimage.uniform_filter(reach.astype(float), size=size, mode="constant")
        tight = share_free[ij[:, 0], ij[:, 1]] < params.narrow_share
        if free_radius is not None:
            tight &= free_radius(route[:, 0], route[:, 1]) < params.bottleneck_m
        if not tight.any():
            return None
        along = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(route, axis=0).T))])
        near = np.abs(along[:, None] - along[tight][None, :]).min(axis=1) <= params.extend_m
        on = np.zeros(reach.shape, dtype=bool)
        on[ij[near, 0], ij[near, 1]] = True
        tubes = ndimage.distance_transform_edt(~on) * step <= max(params.tube_m, step)
        share = float(tubes.mean())
        n = int(params.candidates)
        outside = min(1.0, max(0.0, samples - n * share) / max(n * (1.0 - share), 1.0))
        return cls(
            tubes=tubes,
            p0=float(ps[0]),
            q0=float(qs[0]),
            step=step,
            candidates=max(n, samples),
            outside_accept=outside,
            route=route,
            bottlenecks=route[tight],
            seed=seed,
        )

    def keep(self, p: float, q: float) -> bool:
        """Whether to keep a (free) candidate at (p, q) while thinning (random outside the
        tubes); always True once :attr:`active` is off."""
        if not self.active:
            return True
        i = min(max(int((p - self.p0) / self.step + 0.5), 0), self._shape[0] - 1)
        j = min(max(int((q - self.q0) / self.step + 0.5), 0), self._shape[1] - 1)
        if self._tubes[i][j]:
            return True
        return self._rng.random() < self.outside_accept
