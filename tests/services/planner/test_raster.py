"""Raster neighbour pairs and the connectivity check's knight-move fallback."""

from __future__ import annotations

import numpy as np
from support.planner_grids import GridBuilder

from services.planner import raster
from services.planner.collision import CollisionParams
from services.planner.curvilinear import CurvilinearFrame
from services.planner.lateral_bitstar import LateralPlanner, PlannerParams


def test_pairs_are_the_cells_at_the_offset_both_in_the_mask() -> None:
    mask = np.zeros((4, 5), dtype=bool)
    mask[1, 1] = mask[2, 3] = mask[3, 1] = True
    a, b = raster.pairs(mask, 1, 2)  # (1, 1) -> (2, 3)
    assert list(zip(a, b, strict=True)) == [(1 * 5 + 1, 2 * 5 + 3)]
    a, b = raster.pairs(mask, 2, 0)  # (1, 1) -> (3, 1)
    assert list(zip(a, b, strict=True)) == [(1 * 5 + 1, 3 * 5 + 1)]
    assert raster.pairs(mask, 1, 0)[0].size == 0
    # every offset pair of a full mask, counted
    full = np.ones((4, 5), dtype=bool)
    assert raster.pairs(full, 1, -2)[0].size == 3 * 3


def test_knight_labels_only_merge_the_eight_neighbour_components() -> None:
    rng = np.random.default_rng(5)
    gb = GridBuilder()
    for x, y, r in zip(
        rng.uniform(5, 40, 25), rng.uniform(-14, 14, 25), rng.uniform(0.5, 2, 25), strict=True
    ):
        gb.disc(x, y, r)
    pl = LateralPlanner(PlannerParams(), CollisionParams(), 0.99)
    frame = CurvilinearFrame(np.column_stack([np.linspace(0, 60, 61), np.zeros(61)]))
    boat = np.array([1.0, 0.0])
    w = pl.window(frame, boat, False, None)
    fld = pl.search_field(gb.grid(), frame, w, boat)
    king, *_ = pl.connectivity(frame, fld, w)
    both, *_ = pl.connectivity(frame, fld, w, knight=True)
    assert ((king > 0) == (both > 0)).all()  # the same free cells
    # each 8-neighbour component lies inside one knight component
    for lab in np.unique(king[king > 0]):
        assert np.unique(both[king == lab]).size == 1
    assert np.unique(both[both > 0]).size <= np.unique(king[king > 0]).size
