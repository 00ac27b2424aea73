"""The planner's collision model: which ENU points and motions are free, and where the map
is unknown, from an occupancy grid (DESIGN ``map/occupancy``).

Source: Huang, Dugmag, Barfoot, Shkurti, "Stochastic Planning for ASV Navigation Using
Satellite Images" (ICRA 2023), Sec. "Local Path Tracking and Control" (collision checking
the local planner against the fused occupancy grid); the clearance is the vehicle
description's hull half-width plus a margin (DESIGN "Files").

A cell is *occupied* when its value is ≥ ``occupied_level``, *unknown* when it lies in
[``unknown_level``, ``occupied_level``) (the mapper's never-seen 128 and the decayed cells
near it), free below. Outside the grid is unknown. Unknown cells are passable; the planner
makes motions through them dearer (``unknown_cost``).

A point is collision-free when its distance to every occupied cell (the whole square) is at
least the clearance. :class:`ClearanceField` decides that conservatively and exactly enough
for narrow gaps: the grid's region of interest is upsampled to ``field_resolution_m``
(0.125 m), a Euclidean distance transform (``scipy.ndimage``) gives each fine cell the
distance from its centre to the nearest occupied fine cell's centre, and a point is free
when that distance minus one fine-cell diagonal (the point's offset in its cell plus the
occupied cell's half-diagonal) is at least the clearance — so a free point is never closer
than the clearance to an occupied square, and at most 0.18 m is given away. Motions are
checked as ENU points at most ``check_step_m`` (0.25 m) apart.

**Disc cover.** Most motions a search tries are far from every obstacle, and sampling them
point by point costs tens of microseconds of numpy each. :meth:`ClearanceField.radii` gives
each fine cell a *free radius*: every point within it of any point of the cell is free by the
test above (the distance transform is 1-Lipschitz in the cell centre, so the radius is the
centre's distance minus the clearance minus two fine-cell diagonals, and no larger than the
distance to the field's edge), and likewise an *unknown radius* (no unknown cell within it).
A curve of length at most L from a to b lies in the union of the discs of radii r_a about a
and r_b about b when r_a + r_b ≥ L (a point at arc length s from a is within s of a and
within L − s of b), so such a motion is free and crosses no unknown cell without sampling it.
The test is conservative: when it fails, the motion is sampled as before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt

from common.messages import OccupancyGrid


@dataclass
class CollisionParams:
    """Collision settings (the planner service's [collision] TOML table)."""

    margin_m: float = 0.5
    """Clearance beyond the hull's half-width (m)."""
    occupied_level: int = 166
    """Grid values ≥ this are obstacles (p ≥ 0.65; DESIGN: 0 free, 255 occupied)."""
    unknown_level: int = 100
    """Grid values in [unknown_level, occupied_level) are unknown (128 = never seen)."""
    unknown_cost: float = 1.0
    """Extra cost per metre through unknown cells, relative to free water (≥ 0)."""
    check_step_m: float = 0.25
    """Largest ENU spacing of the points a motion is checked at (m)."""
    field_resolution_m: float = 0.125
    """Resolution of the clearance field (m; the grid is upsampled to it)."""
    relax_radius_m: float = 1.5
    """Within this distance of the boat the clearance is relaxed to the boat's own distance
    from the nearest occupied cell (:meth:`ClearanceField.relax_near`), so that a boat
    already closer than the clearance to an obstacle can still plan away from it or along
    it, but not closer than the hull's half-width."""
    relax_slack_m: float = 0.25
    """How much closer (m) than the boat itself a point within ``relax_radius_m`` may be to
    an occupied cell while the boat is farther than the hull's half-width from it (the
    distances are between 0.125 m cell centres)."""

    def __post_init__(self) -> None:
        if not 0 < self.unknown_level <= self.occupied_level <= 255:
            raise ValueError("need 0 < unknown_level <= occupied_level <= 255")
        if min(self.margin_m, self.unknown_cost, self.relax_radius_m, self.relax_slack_m) < 0:
            raise ValueError(
                "margin_m, unknown_cost, relax_radius_m and relax_slack_m must be >= 0"
            )
        if not (0 < self.check_step_m <= 0.25 + 1e-12):
            raise ValueError("check_step_m must be in (0, 0.25] m (the issue's contract)")
        if self.field_resolution_m <= 0:
            raise ValueError("field_resolution_m must be > 0")


@dataclass(frozen=True)
class Grid:
    """An occupancy grid in DESIGN's layout: ``origin_x``/``origin_y`` the ENU of the outer
    corner of cell [0, 0] (m), ``resolution`` m per cell, ``prob`` uint8 H×W (row = +y
    north, col = +x east; 0 free, 255 occupied, 128 unknown)."""

    origin_x: float
    origin_y: float
    resolution: float
    prob: np.ndarray

    @classmethod
    def from_message(cls, msg: OccupancyGrid) -> Grid:
        return cls(msg.origin_x, msg.origin_y, msg.resolution, np.asarray(msg.prob, np.uint8))


class ClearanceField:
    """Free/unknown lookup for ENU points inside ``box`` = (xmin, ymin, xmax, ymax) metres."""

    def __init__(
        self,
        grid: Grid,
        clearance_m: float,
        params: CollisionParams,
        box: tuple[float, float, float, float],
    ) -> None:
        self.grid, self.clearance, self.params = grid, float(clearance_m), params
        res = grid.resolution
        up = max(1, math.ceil(res / params.field_resolution_m - 1e-9))
        self.res = res / up
        pad = clearance_m + 2 * res
        xmin, ymin, xmax, ymax = box
        c0 = math.floor((xmin - pad - grid.origin_x) / res)
        c1 = math.ceil((xmax + pad - grid.origin_x) / res)
        r0 = math.floor((ymin - pad - grid.origin_y) / res)
        r1 = math.ceil((ymax + pad - grid.origin_y) / res)
        h, w = grid.prob.shape
        coarse = np.full((r1 - r0, c1 - c0), 128, dtype=np.uint8)  # outside the grid: unknown
        rr0, rr1, cc0, cc1 = max(r0, 0), min(r1, h), max(c0, 0), min(c1, w)
        if rr1 > rr0 and cc1 > cc0:
            coarse[rr0 - r0 : rr1 - r0, cc0 - c0 : cc1 - c0] = grid.prob[rr0:rr1, cc0:cc1]
        self.x0 = grid.origin_x + c0 * res
        self.y0 = grid.origin_y + r0 * res
        occ = coarse >= params.occupied_level
        unk = (coarse >= params.unknown_level) & ~occ
        occ_f = np.repeat(np.repeat(occ, up, axis=0), up, axis=1)
        self.unknown_mask = np.repeat(np.repeat(unk, up, axis=0), up, axis=1)
        self.occupied_mask = occ_f
        if occ_f.any():
            dist = distance_transform_edt(~occ_f) * self.res
        else:
            dist = np.full(occ_f.shape, np.inf)
        self.distance = dist
        """Distance (m) from each fine cell's centre to the nearest occupied fine centre."""
        self.free_mask = dist - self.res * math.sqrt(2.0) >= self.clearance
        self.shape = occ_f.shape
        self.any_unknown = bool(self.unknown_mask.any())
        diag = self.res * math.sqrt(2.0)
        rows = np.arange(self.shape[0], dtype=float) + 0.5
        cols = np.arange(self.shape[1], dtype=float) + 0.5
        to_edge = (
            np.minimum(
                np.minimum(rows, self.shape[0] - rows)[:, None],
                np.minimum(cols, self.shape[1] - cols)[None, :],
            )
            * self.res
            - 0.5 * diag
        )
        self._free_r = np.minimum(dist - 2.0 * diag - self.clearance, to_edge)
        if self.any_unknown:
            unk_r = distance_transform_edt(~self.unknown_mask) * self.res - diag - 1e-9
        else:
            unk_r = np.full(self.shape, np.inf)
        self._unknown_r = np.minimum(unk_r, to_edge)
        self._relax: tuple[float, float, float] | None = None
        self._relax_floor = 0.0
        """Within the relaxed disc a point is free when its ``distance`` is at least this."""
        # per fine cell: 0 blocked (occupied), 1 inside the clearance, 2 free; +4 unknown
        self._code = (
            np.where(occ_f, 0, np.where(self.free_mask, 2, 1)) + 4 * self.unknown_mask
        ).astype(np.uint8)

    def relax_near(self, x: float, y: float, radius_m: float) -> None:
        """Inside ``radius_m`` of (x, y) (the boat; :attr:`CollisionParams.relax_radius_m`)
        a point inside the clearance is free when its distance from the nearest occupied
        cell is at least

            floor = max(d − relax_slack_m, min(d, clearance − margin_m) − res / 2),

        d the distance at (x, y), res the field's cell (0.125 m): a boat inside the
        clearance can plan away from an obstacle or along it, a little closer (the slack)
        while it is farther than the hull's half-width (clearance − margin), no more than
        half a cell closer (the distances' rounding) once it is nearer than that.
        Occupied cells are never free.

        Why: with only occupied cells counting there (the rule before), a boat in the
        mouth of an opening narrower than its clearance could plan through it whenever
        the narrowest part was within ``radius_m``; in campaign rock-garden-01010, -01013
        and -01016 the hull's corner touched a rock bounding such an opening with the
        boat's centre 0.55-0.8 m from the rock's surface."""
        row, col, inside = self._index(np.array([x, y], float))
        d = float(self.distance[row, col]) if inside else 0.0
        hull = self.clearance - self.params.margin_m
        self._relax = (float(x), float(y), float(radius_m))
        self._relax_floor = max(d - self.params.relax_slack_m, min(d, hull) - self.res / 2)

    def free_point(self, x: float, y: float) -> bool:
        """:meth:`free` of one point, in plain Python (for OMPL's state checks)."""
        col = int((x - self.x0) // self.res)
        row = int((y - self.y0) // self.res)
        if not (0 <= row < self.shape[0] and 0 <= col < self.shape[1]):
            return False
        code = int(self._code[row, col]) & 3
        if code == 2:
            return True
        if self._relax is not None and code == 1:
            rx, ry, r = self._relax
            near = (x - rx) ** 2 + (y - ry) ** 2 <= r * r
            return near and float(self.distance[row, col]) >= self._relax_floor
        return False

    def radii(self, x: float, y: float) -> tuple[float, float]:
        """(free radius, unknown radius) in metres at the ENU point (x, y) (module doc,
        "Disc cover"; -inf outside the field), in plain Python for OMPL's callbacks."""
        col = int((x - self.x0) // self.res)
        row = int((y - self.y0) // self.res)
        if not (0 <= row < self.shape[0] and 0 <= col < self.shape[1]):
            return -math.inf, -math.inf
        return float(self._free_r[row, col]), float(self._unknown_r[row, col])

    def free_radius(self, xy: np.ndarray) -> np.ndarray:
        """The free radius (m) at ENU points ``xy`` (…×2; module doc, "Disc cover"): how
        far each point is from losing its clearance; -inf outside the field."""
        row, col, inside = self._index(np.asarray(xy, float))
        return np.where(inside, self._free_r[row, col], -np.inf)

    def covers(self, a: tuple[float, float], b: tuple[float, float], length_m: float) -> bool:
        """True when every curve of length ≤ ``length_m`` from ``a`` to ``b`` (ENU m) is
        free and crosses no unknown cell, by the disc cover (module doc); False: unknown."""
        fa, ua = self.radii(*a)
        fb, ub = self.radii(*b)
        return fa + fb >= length_m and ua + ub >= length_m

    def check(self, xy: np.ndarray) -> tuple[bool, float]:
        """(all of ``xy`` (n×2) free, fraction of ``xy`` in unknown cells), with as few
        numpy calls as possible (points outside the field: not free, unknown)."""
        col = ((xy[:, 0] - self.x0) // self.res).astype(np.intp)
        row = ((xy[:, 1] - self.y0) // self.res).astype(np.intp)
        h, w = self.shape
        if row.min() < 0 or col.min() < 0 or row.max() >= h or col.max() >= w:
            return False, 1.0
        code = self._code[row, col]
        unknown = float(np.count_nonzero(code >= 4)) / len(code)
        c = code & 3
        if (c == 2).all():
            return True, unknown
        if self._relax is None or (c == 0).any():
            return False, unknown
        rx, ry, r = self._relax
        near = (xy[:, 0] - rx) ** 2 + (xy[:, 1] - ry) ** 2 <= r * r
        near &= self.distance[row, col] >= self._relax_floor
        return bool(((c == 2) | near).all()), unknown

    def _index(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        col = np.floor((xy[..., 0] - self.x0) / self.res).astype(np.int64)
        row = np.floor((xy[..., 1] - self.y0) / self.res).astype(np.int64)
        inside = (row >= 0) & (row < self.shape[0]) & (col >= 0) & (col < self.shape[1])
        return np.where(inside, row, 0), np.where(inside, col, 0), inside

    def free(self, xy: np.ndarray) -> np.ndarray:
        """True where ENU points (…×2) are at least the clearance from every occupied
        square (points outside the field's box are not free)."""
        xy = np.asarray(xy, float)
        row, col, inside = self._index(xy)
        ok = self.free_mask[row, col] & inside
        if self._relax is not None:
            x, y, r = self._relax
            near = np.hypot(xy[..., 0] - x, xy[..., 1] - y) <= r
            if near.any():
                # inside the clearance there: free when no nearer than the floor
                keep = ~self.occupied_mask[row, col] & (
                    self.distance[row, col] >= self._relax_floor
                )
                ok = ok | (near & inside & keep)
        return ok

    def unknown(self, xy: np.ndarray) -> np.ndarray:
        """True where ENU points lie in unknown cells (or outside the field)."""
        row, col, inside = self._index(np.asarray(xy, float))
        return self.unknown_mask[row, col] | ~inside

    def densify(self, xy: np.ndarray) -> np.ndarray:
        """The polyline ``xy`` (n×2) resampled so that consecutive points are at most
        ``check_step_m`` apart (its vertices kept)."""
        xy = np.asarray(xy, float)
        if len(xy) < 2:
            return xy
        seg = np.hypot(*np.diff(xy, axis=0).T)
        k = np.maximum(1, np.ceil(seg / self.params.check_step_m).astype(int))
        t = np.concatenate([np.arange(n) / n for n in k])
        i = np.repeat(np.arange(len(seg)), k)
        out = xy[i] + t[:, None] * (xy[i + 1] - xy[i])
        return np.vstack([out, xy[-1:]])

    def path_free(self, xy: np.ndarray) -> bool:
        """True when the whole polyline ``xy`` (checked at ≤ ``check_step_m``) is free."""
        return bool(self.free(self.densify(xy)).all())
