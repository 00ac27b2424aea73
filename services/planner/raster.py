"""Neighbour pairs on the planner's (p, q) raster (the connectivity check's, the lattice's
and the guide's grid graphs): which raster cells are joined to which, as flat indices.

Offsets are (Δi, Δj) raster steps, one of each ± pair (edges are undirected): the 8
neighbours (:data:`KING`) and the 8 knight moves (:data:`KNIGHT`, headings ±26.6° and
±63.4°), as in :mod:`.lattice`.
"""

from __future__ import annotations

import numpy as np

KING = ((1, 0), (0, 1), (1, 1), (1, -1))
"""One of each ± pair of the 8-neighbourhood."""
KNIGHT = ((1, 2), (2, 1), (1, -2), (2, -1))
"""One of each ± pair of the knight moves."""


def blocks(shape: tuple[int, int], di: int, dj: int) -> tuple[tuple[slice, slice], ...]:
    """The (start, end) blocks of the cells joined by offset (di, dj): cell [a] ↔ [b]."""
    n_p, n_q = shape
    i0, i1 = max(0, -di), n_p - max(0, di)
    j0, j1 = max(0, -dj), n_q - max(0, dj)
    return (slice(i0, i1), slice(j0, j1)), (slice(i0 + di, i1 + di), slice(j0 + dj, j1 + dj))


def pairs(mask: np.ndarray, di: int, dj: int) -> tuple[np.ndarray, np.ndarray]:
    """Flat indices (a, b) of the cell pairs at offset (di, dj) that are both in ``mask``."""
    a, b = blocks(mask.shape, di, dj)
    ids = np.arange(mask.size).reshape(mask.shape)
    ok = mask[a] & mask[b]
    return ids[a][ok], ids[b][ok]
