"""Obstacle memory: a rock the newest grid lost is still an obstacle for memory_s, on the
moving grid's lattice, and then forgotten."""

from __future__ import annotations

import numpy as np

from services.planner.collision import Grid
from services.planner.memory import ObstacleMemory


def grid(ox: float, oy: float, occupied: list[tuple[float, float]] = ()) -> Grid:  # noqa: B006
    prob = np.full((80, 80), 40, np.uint8)
    for x, y in occupied:
        prob[int((y - oy) // 0.5), int((x - ox) // 0.5)] = 255
    return Grid(ox, oy, 0.5, prob)


def test_a_lost_rock_stays_on_the_moved_grid_then_is_forgotten() -> None:
    mem = ObstacleMemory(memory_s=10.0)
    mem.update(grid(0.0, 0.0, [(10.2, 20.3)]), now=100.0)
    # 2 s later the grid has rolled 3 m east and 1.5 m north and lost the rock
    later = grid(3.0, 1.5)
    mem.update(later, now=102.0)
    out = mem.overlay(later)
    assert out.prob[int((20.3 - 1.5) // 0.5), int((10.2 - 3.0) // 0.5)] == 255
    assert (out.prob == 255).sum() == 1 and (later.prob == 255).sum() == 0  # a copy
    mem.update(later, now=110.5)  # 10.5 s after it was last seen
    assert len(mem) == 0 and (mem.overlay(later).prob == 255).sum() == 0


def test_seen_again_refreshes_and_cells_outside_the_grid_are_skipped() -> None:
    mem = ObstacleMemory(memory_s=5.0)
    mem.update(grid(0.0, 0.0, [(1.0, 1.0)]), now=0.0)
    mem.update(grid(0.0, 0.0, [(1.0, 1.0)]), now=4.0)
    mem.update(grid(0.0, 0.0), now=8.0)
    assert len(mem) == 1
    far = grid(100.0, 100.0)
    assert mem.overlay(far) is far  # nothing remembered inside: the same grid


def test_zero_memory_remembers_nothing() -> None:
    mem = ObstacleMemory(memory_s=0.0)
    g = grid(0.0, 0.0, [(1.0, 1.0)])
    mem.update(g, now=0.0)
    assert len(mem) == 0 and mem.overlay(g) is g
