"""Synthetic occupancy grids for the planner's tests (DESIGN ``map/occupancy`` layout), and
an independent geometric check of a path against them."""

from __future__ import annotations

import numpy as np

from services.planner.collision import Grid

FREE, OCC = 40, 255


class GridBuilder:
    """A square grid of ``size_m`` at ``res`` m per cell with its corner at ``origin``,
    all free (value 40) until obstacles are drawn."""

    def __init__(self, size_m: float = 80.0, res: float = 0.5, origin=(-20.0, -40.0)) -> None:  # noqa: ANN001
        n = int(round(size_m / res))
        self.res, self.ox, self.oy = res, float(origin[0]), float(origin[1])
        self.prob = np.full((n, n), FREE, dtype=np.uint8)
        yy, xx = (np.mgrid[0:n, 0:n] + 0.5) * res
        self.xx, self.yy = xx + self.ox, yy + self.oy

    def disc(self, x: float, y: float, r: float, value: int = OCC) -> GridBuilder:
        self.prob[np.hypot(self.xx - x, self.yy - y) <= r] = value
        return self

    def box(self, x0: float, y0: float, x1: float, y1: float, value: int = OCC) -> GridBuilder:
        m = (self.xx >= x0) & (self.xx <= x1) & (self.yy >= y0) & (self.yy <= y1)
        self.prob[m] = value
        return self

    def grid(self) -> Grid:
        return Grid(self.ox, self.oy, self.res, self.prob.copy())


def densify(xy: np.ndarray, step: float = 0.05) -> np.ndarray:
    """Points along the polyline ``xy`` at most ``step`` m apart."""
    out = [xy[:1]]
    for a, b in zip(xy[:-1], xy[1:], strict=True):
        n = max(1, int(np.ceil(np.hypot(*(b - a)) / step)))
        t = np.arange(1, n + 1)[:, None] / n
        out.append(a + t * (b - a))
    return np.vstack(out)


def distance_to_occupied(grid: Grid, xy: np.ndarray, level: int = 166) -> np.ndarray:
    """Exact distance (m) from each point to the nearest occupied cell *square* (geometry,
    not the planner's distance transform)."""
    rows, cols = np.nonzero(grid.prob >= level)
    if rows.size == 0:
        return np.full(len(xy), np.inf)
    h = grid.resolution / 2
    cx = grid.origin_x + (cols + 0.5) * grid.resolution
    cy = grid.origin_y + (rows + 0.5) * grid.resolution
    out = np.empty(len(xy))
    for k in range(0, len(xy), 256):
        p = xy[k : k + 256]
        dx = np.maximum(np.abs(p[:, None, 0] - cx[None]) - h, 0)
        dy = np.maximum(np.abs(p[:, None, 1] - cy[None]) - h, 0)
        out[k : k + 256] = np.hypot(dx, dy).min(axis=1)
    return out


def distance_to_polyline(path: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Distance (m) from each point to the polyline ``path``."""
    a, b = path[:-1], path[1:]
    ab = b - a
    L2 = np.maximum((ab * ab).sum(1), 1e-12)
    t = np.clip(((xy[:, None] - a[None]) * ab[None]).sum(-1) / L2[None], 0, 1)
    foot = a[None] + t[..., None] * ab[None]
    return np.hypot(*(xy[:, None] - foot).transpose(2, 0, 1)).min(axis=1)
