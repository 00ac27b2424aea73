"""What the campaign's obstacle placement may not break, and its failure.

:class:`_Space`: the true world's water on its grid and what the solid obstacles placed
so far leave of it - no rock or log closes a passage: wherever two graph nodes were joined
by water an opening of ``2 * half_gap`` metres joined them, one still does afterwards
(step 6 of :mod:`sim.campaign.world`; used by the random scatter and by the hard cases of
:mod:`sim.campaign.hardcases`). :class:`WorldError`: a mission that could not be drawn.
Units: metres, ENU about the graph's origin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import ndimage

from sim.world import World

KEY_REACH_M = 5.0
"""A graph node belongs to the opening region of the nearest free cell within this."""


class WorldError(ValueError):
    """A mission that could not be drawn: ``"seed S: STEP failed: reason"``."""

    def __init__(self, seed: int, step: str, reason: str) -> None:
        super().__init__(f"seed {seed}: {step} failed: {reason}")
        self.seed = seed
        self.step = step
        self.reason = reason


@dataclass
class _Space:
    """The true world's water on its grid and what the solid obstacles placed so far leave
    of it: the opening rule of step 6 (module docstring)."""

    world: World
    half_gap: float
    keys: np.ndarray  # (n, 2) ENU m: the graph's nodes
    d_land: np.ndarray = field(init=False)  # m, cell centre to the nearest land cell's edge
    d_obs: np.ndarray = field(init=False)  # m, to the nearest placed rock or log
    groups: list[int] = field(init=False)  # each key's region at the start (0: none)

    def __post_init__(self) -> None:
        g = self.world.grid
        self.d_land = (ndimage.distance_transform_edt(g.water) - 0.5) * g.res
        self.d_obs = np.full(g.water.shape, np.inf)
        self.groups = self._groups(self.d_obs)

    def _groups(self, d_obs: np.ndarray) -> list[int]:
        free = (self.d_land >= self.half_gap) & (d_obs >= self.half_gap)
        labels, _ = ndimage.label(free)
        g = self.world.grid
        r, c, _ = g.index(self.keys[:, 0], self.keys[:, 1])
        m = max(1, int(math.ceil(KEY_REACH_M / g.res)))  # a node may sit off the opening
        out = []
        for rr, cc in zip(r, c, strict=True):
            r0, c0 = max(0, rr - m), max(0, cc - m)
            win = labels[r0 : rr + m + 1, c0 : cc + m + 1]
            if not win.any():
                out.append(0)
                continue
            wr, wc = np.nonzero(win)  # the free cell nearest the node gives its region
            k = int(np.argmin((wr + r0 - rr) ** 2 + (wc + c0 - cc) ** 2))
            out.append(int(win[wr[k], wc[k]]))
        return out

    def window(self, x0: float, y0: float, x1: float, y1: float) -> tuple[slice, slice]:
        g = self.world.grid
        pad = self.half_gap + 2 * g.res
        r0, c0, _ = g.index(np.array([x0 - pad]), np.array([y0 - pad]))
        r1, c1, _ = g.index(np.array([x1 + pad]), np.array([y1 + pad]))
        return slice(int(r0[0]), int(r1[0]) + 1), slice(int(c0[0]), int(c1[0]) + 1)

    def centres(self, rs: slice, cs: slice) -> tuple[np.ndarray, np.ndarray]:
        g = self.world.grid
        ys = g.y0 + (np.arange(rs.start, rs.stop) + 0.5) * g.res
        xs = g.x0 + (np.arange(cs.start, cs.stop) + 0.5) * g.res
        return np.meshgrid(xs, ys)

    def add(self, dist: Any, box: tuple[float, float, float, float]) -> bool:
        """Place a solid obstacle whose surface distance is ``dist(X, Y)`` (m) if it leaves
        every opening the rule keeps; True when placed."""
        rs, cs = self.window(*box)
        X, Y = self.centres(rs, cs)
        d_new = dist(X, Y)
        hg = self.half_gap
        blocked_before = (self.d_land[rs, cs] < hg) | (self.d_obs[rs, cs] < hg)
        grown = ndimage.binary_dilation(d_new < hg, structure=np.ones((3, 3), bool))
        x0, y0, x1, y1 = box
        reach = hg + 2 * self.world.grid.res + KEY_REACH_M
        near_key = (
            (self.keys[:, 0] > x0 - reach)
            & (self.keys[:, 0] < x1 + reach)
            & (self.keys[:, 1] > y0 - reach)
            & (self.keys[:, 1] < y1 + reach)
        ).any()
        # A hole in open water away from the nodes cannot cut any two nodes apart.
        if near_key or (grown & blocked_before).any():
            trial = self.d_obs.copy()
            trial[rs, cs] = np.minimum(trial[rs, cs], d_new)
            after = self._groups(trial)
            for i, gi in enumerate(self.groups):
                if gi == 0:
                    continue
                if after[i] == 0:
                    return False
                for j in range(i):
                    if self.groups[j] == gi and after[j] != after[i]:
                        return False
        self.d_obs[rs, cs] = np.minimum(self.d_obs[rs, cs], d_new)
        return True
