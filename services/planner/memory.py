"""Obstacle memory: occupied cells the planner has seen stay obstacles for a while, even when
a later grid calls them free.

Source: this project's closed-loop tests (tests/integration/test_planner_loop.py): a
submerged rock left the fused grid (Huang et al., ICRA 2023, Sec. "Sensor Fusion with Local
Occupancy Grid") 4 m after it appeared — sonar rays grazing its edge report clear water
through it, the two-scan confirmation is per head angle and the boat's avoiding yaw moves
the rock to new angles, and inside the 2.5 m blind zone nothing is seen — so a planner
trusting only the newest grid steered back onto the rock. VT&R's planner keeps a costmap
history for the same reason (``cbit_config.hpp`` ``costmap_history``).

Cells are kept on the grid's own lattice (the mapper's origin moves in whole cells), as
integer ENU cell indices with the clock time they were last seen occupied; ``overlay``
marks every cell seen within ``memory_s`` as occupied in a copy of a grid.
"""

from __future__ import annotations

import numpy as np

from services.planner.collision import Grid

OCCUPIED = 255


class ObstacleMemory:
    """Occupied cells (value ≥ ``level``) seen within ``memory_s`` clock seconds."""

    def __init__(self, memory_s: float = 30.0, level: int = 166) -> None:
        self.memory_s, self.level = float(memory_s), int(level)
        self._cells: dict[tuple[int, int], float] = {}
        self._res: float | None = None

    def __len__(self) -> int:
        return len(self._cells)

    def _origin_cells(self, grid: Grid) -> tuple[int, int]:
        return (
            int(round(grid.origin_x / grid.resolution)),
            int(round(grid.origin_y / grid.resolution)),
        )

    def update(self, grid: Grid, now: float) -> None:
        """Remember the occupied cells of ``grid`` as seen at ``now``; forget old ones."""
        if self._res is not None and abs(grid.resolution - self._res) > 1e-9:
            self._cells.clear()  # another lattice: start over
        self._res = grid.resolution
        if self.memory_s > 0:
            cx, cy = self._origin_cells(grid)
            rows, cols = np.nonzero(grid.prob >= self.level)
            for ix, iy in zip((cols + cx).tolist(), (rows + cy).tolist(), strict=True):
                self._cells[(ix, iy)] = now
        old = [k for k, t in self._cells.items() if now - t > self.memory_s]
        for k in old:
            del self._cells[k]

    def overlay(self, grid: Grid) -> Grid:
        """``grid`` with every remembered cell inside it occupied (a copy when any is)."""
        if not self._cells or self._res is None or abs(grid.resolution - self._res) > 1e-9:
            return grid
        cx, cy = self._origin_cells(grid)
        ij = np.array(list(self._cells), dtype=np.int64)
        cols, rows = ij[:, 0] - cx, ij[:, 1] - cy
        h, w = grid.prob.shape
        inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
        if not inside.any():
            return grid
        prob = grid.prob.copy()
        prob[rows[inside], cols[inside]] = OCCUPIED
        return Grid(grid.origin_x, grid.origin_y, grid.resolution, prob)
