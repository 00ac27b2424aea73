"""The curvilinear frame of a global path: arc length ``p`` and signed lateral offset ``q``.

Lateral BIT* plans in (p, q) rather than in ENU, so that "follow the path" is the straight
line q = 0 and deviating from it is what the metric penalises.

Source: Sehn, Collier, Barfoot, "Off the Beaten Track: Laterally Weighted Motion Planning
for Local Obstacle Avoidance" (2023), the curvilinear (p, q) coordinates of Lateral BIT*;
VT&R 3's ``cbit/generate_pq.cpp`` and ``curve_to_euclid`` (read, not copied).

The path is a polyline P_0..P_{n-1} (ENU metres) with cumulative arc length s_i. Each
vertex carries a *miter* vector m_i: the left normal at the ends, the bisector of the two
adjacent left normals scaled by 1 / cos(half the turn) at interior vertices (clamped to
``max_miter``), so that within segment i

    xy(p, q) = (1 - t) (P_i + q m_i) + t (P_{i+1} + q m_{i+1}),   t = (p - s_i) / L_i,

and a curve of constant q is the polyline offset by exactly q (left positive) from every
straight stretch. The map is continuous; on the inside of a turn it folds where |q| exceeds
the local radius (two (p, q) for one ENU point) — harmless for planning, since collisions
are checked in ENU. Beyond the ends p extrapolates along the end segments.

The inverse (ENU → (p, q)) solves the bilinear equation above exactly per candidate
segment (a quadratic in t) and keeps the solution with the smallest |q|; candidates can be
restricted to arc lengths near a hint (the last known progress) so that hairpins and loops
do not make the projection jump to another leg of the path.
"""

from __future__ import annotations

import bisect
import functools

import numpy as np


@functools.lru_cache(maxsize=4096)
def _unit_steps(n: int) -> np.ndarray:
    """linspace(0, 1, n), cached (read-only)."""
    t = np.linspace(0.0, 1.0, n)
    t.setflags(write=False)
    return t


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


class CurvilinearFrame:
    """(p, q) coordinates along the polyline ``points`` (n×2 ENU metres, n ≥ 2)."""

    def __init__(self, points: np.ndarray, max_miter: float = 3.0) -> None:
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or not np.isfinite(pts).all():
            raise ValueError("a path is an n×2 array of finite ENU metres")
        keep = np.ones(len(pts), dtype=bool)
        keep[1:] = np.hypot(*np.diff(pts, axis=0).T) > 1e-9
        pts = pts[keep]
        if len(pts) < 2:
            raise ValueError("a path needs at least two distinct points")
        self.points = pts
        d = np.diff(pts, axis=0)
        self.seg_len = np.hypot(d[:, 0], d[:, 1])
        self.s = np.concatenate([[0.0], np.cumsum(self.seg_len)])
        self.tangents = d / self.seg_len[:, None]
        normals = np.column_stack([-self.tangents[:, 1], self.tangents[:, 0]])
        miter = np.empty_like(pts)
        miter[0], miter[-1] = normals[0], normals[-1]
        if len(pts) > 2:
            b = normals[:-1] + normals[1:]
            nb = np.hypot(b[:, 0], b[:, 1])
            b = np.where(nb[:, None] > 1e-9, b / np.maximum(nb, 1e-12)[:, None], normals[1:])
            cos_half = np.clip((b * normals[1:]).sum(axis=1), 1.0 / max_miter, 1.0)
            miter[1:-1] = b / cos_half[:, None]
        self.miters = miter
        dm = np.hypot(*np.diff(miter, axis=0).T) / self.seg_len
        self.bend = float(dm.max()) if dm.size else 0.0
        """max |m_{i+1} − m_i| / L_i (1/m): how fast the offset curves bend."""
        self.max_miter = float(np.hypot(miter[:, 0], miter[:, 1]).max())
        # plain-Python copies for the scalar fast path (OMPL's callbacks, one state each)
        self._s = self.s.tolist()
        self._px, self._py = pts[:, 0].tolist(), pts[:, 1].tolist()
        self._mx, self._my = miter[:, 0].tolist(), miter[:, 1].tolist()
        self._len = self.seg_len.tolist()

    @property
    def length(self) -> float:
        """Arc length of the whole path (m)."""
        return float(self.s[-1])

    def _segment(self, p: np.ndarray) -> np.ndarray:
        return np.clip(np.searchsorted(self.s, p, side="right") - 1, 0, len(self.seg_len) - 1)

    def to_enu(self, p: np.ndarray | float, q: np.ndarray | float) -> np.ndarray:
        """ENU points (…×2, m) of curvilinear coordinates ``p`` (m along), ``q`` (m left)."""
        p_arr, q_arr = np.broadcast_arrays(np.asarray(p, float), np.asarray(q, float))
        i = self._segment(p_arr)
        t = (p_arr - self.s[i]) / self.seg_len[i]
        a = self.points[i] + q_arr[..., None] * self.miters[i]
        b = self.points[i + 1] + q_arr[..., None] * self.miters[i + 1]
        return (1.0 - t)[..., None] * a + t[..., None] * b

    def motion(self, p1: float, q1: float, p2: float, q2: float, n: int) -> np.ndarray:
        """ENU points (n×2) of the straight (p, q) motion from (p1, q1) to (p2, q2), evenly
        spaced in (p, q), ends included (:meth:`to_enu` with fewer numpy calls)."""
        t = _unit_steps(n)
        p = p1 + t * (p2 - p1)
        q = (q1 + t * (q2 - q1))[:, None]
        i = np.searchsorted(self.s, p, side="right") - 1
        np.clip(i, 0, len(self.seg_len) - 1, out=i)
        u = ((p - self.s[i]) / self.seg_len[i])[:, None]
        a = self.points[i] + q * self.miters[i]
        return a + u * (self.points[i + 1] + q * self.miters[i + 1] - a)

    def point(self, p: float, q: float) -> tuple[float, float]:
        """:meth:`to_enu` of one (p, q), in plain Python (a few µs; for OMPL's callbacks)."""
        i = min(max(bisect.bisect_right(self._s, p) - 1, 0), len(self._len) - 1)
        t = (p - self._s[i]) / self._len[i]
        u = 1.0 - t
        x = u * (self._px[i] + q * self._mx[i]) + t * (self._px[i + 1] + q * self._mx[i + 1])
        y = u * (self._py[i] + q * self._my[i]) + t * (self._py[i + 1] + q * self._my[i + 1])
        return x, y

    def enu_length_bound(self, dp: float, dq: float, q_abs_max: float) -> float:
        """An upper bound (m) of the ENU length of a straight (p, q) motion of extent
        (``dp``, ``dq``) whose |q| stays below ``q_abs_max``."""
        return abs(dp) * (1.0 + q_abs_max * self.bend) + abs(dq) * self.max_miter

    def tangent_at(self, p: np.ndarray | float) -> np.ndarray:
        """Unit tangent (…×2) of the segment holding arc length ``p``."""
        return self.tangents[self._segment(np.asarray(p, float))]

    def from_enu(
        self,
        xy: np.ndarray,
        p_hint: float | None = None,
        search_m: float = 20.0,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(p, q) of ENU points ``xy`` (…×2). With ``p_hint``, only segments within
        ``search_m`` of arc length of the hint are candidates (a projection near the last
        known progress); points no candidate segment covers extrapolate from the nearest
        one."""
        xy = np.asarray(xy, dtype=np.float64)
        flat = xy.reshape(-1, 2)
        nseg = len(self.seg_len)
        seg = np.arange(nseg)
        if p_hint is not None:
            near = (self.s[1:] >= p_hint - search_m) & (self.s[:-1] <= p_hint + search_m)
            if near.any():
                seg = seg[near]
        A, D = self.points[seg], self.points[seg + 1] - self.points[seg]
        M0, dM = self.miters[seg], self.miters[seg + 1] - self.miters[seg]
        r = flat[:, None, :] - A[None]  # N×K×2
        # r = t D + q (M0 + t dM)  ⇒  a t² + b t + c = 0 (cross with M0 + t dM)
        a = -_cross(D, dM)[None].repeat(len(flat), 0)
        b = _cross(r, dM[None]) - _cross(D, M0)[None]
        c = _cross(r, M0[None])
        lin = np.abs(a) < 1e-12
        disc = np.maximum(b * b - 4 * a * c, 0.0)
        sq = np.sqrt(disc)
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = np.where(lin, -c / np.where(np.abs(b) > 1e-15, b, 1e-15), (-b + sq) / (2 * a))
            t2 = np.where(lin, t1, (-b - sq) / (2 * a))
        best_p = np.full(len(flat), np.nan)
        best_q = np.full(len(flat), np.nan)
        best_score = np.full(len(flat), np.inf)
        for t in (t1, t2):
            M = M0[None] + t[..., None] * dM[None]
            mm = (M * M).sum(-1)
            q = ((r - t[..., None] * D[None]) * M).sum(-1) / np.maximum(mm, 1e-12)
            inside = (t >= -1e-9) & (t <= 1 + 1e-9) & np.isfinite(t)
            score = np.where(inside, np.abs(q), np.inf)
            k = np.argmin(score, axis=1)
            rows = np.arange(len(flat))
            s_k = score[rows, k]
            better = s_k < best_score
            p_k = self.s[seg[k]] + np.clip(t[rows, k], 0, 1) * self.seg_len[seg[k]]
            best_p = np.where(better, p_k, best_p)
            best_q = np.where(better, q[rows, k], best_q)
            best_score = np.minimum(best_score, s_k)
        miss = ~np.isfinite(best_score)
        if miss.any():  # beyond the ends (or the candidates): extrapolate the nearest segment
            pm, qm = self._extrapolate(flat[miss], seg)
            best_p[miss], best_q[miss] = pm, qm
        shape = xy.shape[:-1]
        return best_p.reshape(shape), best_q.reshape(shape)

    def _extrapolate(self, xy: np.ndarray, seg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        A, T = self.points[seg], self.tangents[seg]
        r = xy[:, None, :] - A[None]
        along = (r * T[None]).sum(-1)
        clamped = np.clip(along, 0, self.seg_len[seg][None])
        foot = A[None] + clamped[..., None] * T[None]
        k = np.argmin(np.hypot(*(xy[:, None, :] - foot).transpose(2, 0, 1)), axis=1)
        rows = np.arange(len(xy))
        sk = seg[k]
        p = self.s[sk] + along[rows, k]
        q = _cross(T[k], r[rows, k])
        return p, q

    def resample(self, p0: float, p1: float, step_m: float = 0.5) -> np.ndarray:
        """ENU points of the path itself (q = 0) from arc length ``p0`` to ``p1``, at most
        ``step_m`` apart, keeping the path's own vertices in between."""
        p0, p1 = max(0.0, p0), min(self.length, p1)
        if p1 <= p0:
            return self.to_enu(np.array([p0]), np.zeros(1))
        n = max(2, int(np.ceil((p1 - p0) / step_m)) + 1)
        ps = np.union1d(np.linspace(p0, p1, n), self.s[(self.s > p0) & (self.s < p1)])
        return self.to_enu(ps, np.zeros_like(ps))
