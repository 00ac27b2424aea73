"""The onboard replan's progress watch (pure: paths, positions and clock time in).

The executor replans on its own when the boat stops progressing on a route leg
(:mod:`.replan`, ``node._watch_progress``). This module decides *whether it progresses*.
Found in the campaign's rock-garden-01007 (docs/campaign/missions/): a line of rocks
crossed the leg, the local planner (Lateral BIT*, ``planner/local_path``) led the boat
round it by an opening 39 m to the side, and measured on the global path alone (arc
length of the boat's projection minus its distance off the path) that detour was "no
progress" for 120 s: the edge was declared blocked and the mission went home with 1 of 3
targets.

Remaining distance
------------------
A *way* is a polyline ``w`` (ENU m). The boat's remaining distance by ``w`` from position
``b`` is :func:`remaining`: ``|b - q| + (length(w) - s)``, ``q`` the projection of ``b``
on ``w`` and ``s`` its arc length (m): the distance back to the way plus the rest of it.
By the planner's way (:func:`remaining_by_planner`) it is the remaining distance along the
local path plus the global path's remaining distance from the local path's end (its gap
to the global path included): the distance to the leg's end if the boat follows the
planner.

Progress
--------
The watch is fed one observation per tick: the leg's key, the clock time ``t`` (s), the
global path, the boat's position and the planner's local path when a fresh one is known
(:func:`planner_way`: feasible, at least two points, stamped within ``max_age_s`` of
``t``), else None. The progress of a step from the previous observation (position
``b0``) to this one (``b1``) is measured on *this* observation's way:

* a fresh local path, the same points as at the previous observation:
  ``remaining_by_planner(b0) - remaining_by_planner(b1)`` — the planner's way;
* a fresh local path new since the previous observation (another path, or the first
  after none): 0. A new path is no progress by itself: the planner plans from where the
  boat is, so a path changing under a boat holding station (GPS noise) must not count;
* no fresh local path: ``remaining(global, b0) - remaining(global, b1)`` — the progress
  on the global path as before this module (the arc length minus the distance off the
  path, whose growth it is exactly; the global path is the same all through a leg).

The leg's progress ``P`` (m) is the signed sum of its steps since the leg's first
observation; it must grow by more than ``min_progress_m`` within every ``after_s`` (the
best ``P`` and the time it was reached are kept). A boat holding station gains nothing,
one circling on the planner's path (or back and forth on it) only what the circle spans
once, and one off the planner's path loses what it drifts away.

Backstop. A planner that changes its mind back and forth (round a line by the left, then
by the right, ...) with the boat following each path would grow ``P`` without end. So the
remaining distance on the global path alone must still shrink by more than
``min_progress_m`` within every ``detour_max_s`` (600 s: 480 m at the 0.8 m/s cruise;
the 39 m detour of rock-garden-01007 keeps the global measure still for its ~80 m out and
back, 100 s at the cruise): a stall either way is a :class:`Stall`. After a stall both
clocks start again (a refused replan is tried again after another period).

Why steps and not the least remaining distance by the planner's way seen so far: the
detour is found mid-leg (in rock-garden-01007 after some 40 s on the leg, at the line),
and the planner's new way is longer than the straight one by the detour's extra length
(~80 m there); against the least remaining seen so far the boat would have to eat all of
it before counting any progress (100 s at the cruise, more at the line's slow end).

A new key (another leg, policy or action) starts the watch again; :meth:`ProgressWatch.reset`
stops it (not on a route leg, paused, no fix: it starts again when fed). Distances are
metres, times clock seconds.
"""

from __future__ import annotations

import math
from collections.abc import Hashable
from dataclasses import dataclass

import numpy as np

from common.config import require_positive
from services.executor.paths import as_points, polyline_length, project


def remaining(points: np.ndarray, pos: np.ndarray) -> float:
    """The remaining distance (m) by polyline ``points`` (n×2 ENU m) from ``pos`` (ENU m):
    the distance to its closest point plus the polyline's length beyond that point."""
    pts = as_points(points)
    _, q, s = project(pts, pos)
    p = np.asarray(pos, dtype=np.float64).reshape(2)
    return math.hypot(float(p[0] - q[0]), float(p[1] - q[1])) + polyline_length(pts) - s


def remaining_by_planner(global_points: np.ndarray, local: np.ndarray, pos: np.ndarray) -> float:
    """The remaining distance (m) to the end of ``global_points`` by the planner's way from
    ``pos``: :func:`remaining` along the ``local`` path, then from the local path's end
    along the global path (all ENU m)."""
    loc = as_points(local, "local path")
    return remaining(loc, pos) + remaining(global_points, loc[-1])


def planner_way(
    points: np.ndarray, feasible: bool, stamp: float, t: float, max_age_s: float
) -> np.ndarray | None:
    """The local path ``points`` (n×2 ENU m) as the planner's way at clock ``t`` (s), or None
    when it does not lead anywhere: not ``feasible``, fewer than two points (the planner's
    hold), non-finite, or ``stamp`` (clock s) more than ``max_age_s`` away from ``t``."""
    if not feasible or not abs(float(t) - float(stamp)) <= max_age_s:
        return None
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2 or not np.all(np.isfinite(pts)):
        return None
    return pts


@dataclass(frozen=True)
class ProgressParams:
    """The watch's limits: progress of more than ``min_progress_m`` (m) within every
    ``after_s`` (clock s) on the boat's way, and on the global path alone within every
    ``detour_max_s`` (clock s); ``math.inf`` turns a clock off."""

    after_s: float = 120.0
    min_progress_m: float = 2.0
    detour_max_s: float = 600.0

    def __post_init__(self) -> None:
        require_positive(self, ("after_s", "min_progress_m", "detour_max_s"), "ProgressParams.")


@dataclass(frozen=True)
class Stall:
    """The boat stalled: ``stalled_s`` clock s without progress; ``detour`` True when the
    backstop fired (progress on the planner's way, none on the global path for
    ``detour_max_s``)."""

    stalled_s: float
    detour: bool = False


class ProgressWatch:
    """The progress watch of the current route leg (see the module's doc)."""

    def __init__(self, params: ProgressParams | None = None) -> None:
        self.params = params or ProgressParams()
        self.reset()

    def reset(self) -> None:
        """Stop watching: the next :meth:`update` starts the watch again."""
        self._key: Hashable | None = None
        self._pos = np.zeros(2)
        self._way: np.ndarray | None = None  # the previous observation's local path
        self.progress_m = 0.0
        """The leg's progress ``P`` so far (m)."""
        self._best = 0.0
        self._best_t = 0.0
        self._global_best = math.inf  # least remaining distance on the global path (m)
        self._global_t = 0.0

    @property
    def watching(self) -> bool:
        """True once fed and not reset since."""
        return self._key is not None

    def update(
        self,
        key: Hashable,
        t: float,
        global_points: np.ndarray,
        pos: np.ndarray,
        local: np.ndarray | None = None,
    ) -> Stall | None:
        """One observation at clock ``t`` (s): leg ``key``, its ``global_points`` (n×2 ENU m),
        the boat at ``pos`` (ENU m), the planner's fresh ``local`` path (:func:`planner_way`)
        or None. Returns a :class:`Stall` when the boat made no progress for too long."""
        p = np.asarray(pos, dtype=np.float64).reshape(2).copy()
        way = None if local is None else as_points(local, "local path")
        g = remaining(global_points, p)
        if key != self._key:
            self.reset()
            self._key, self._pos, self._way = key, p, way
            self._best_t = self._global_t = t
            self._global_best = g
            return None
        prev, prev_way = self._pos, self._way
        if way is None:
            step = remaining(global_points, prev) - g
        elif prev_way is not None and np.array_equal(way, prev_way):
            step = remaining_by_planner(global_points, way, prev) - remaining_by_planner(
                global_points, way, p
            )
        else:
            step = 0.0  # a new path of the planner's
        self._pos, self._way = p, way
        self.progress_m += step
        prm = self.params
        if self.progress_m > self._best + prm.min_progress_m:
            self._best, self._best_t = self.progress_m, t
        if g < self._global_best - prm.min_progress_m:
            self._global_best, self._global_t = g, t
        stall: Stall | None = None
        if t - self._best_t >= prm.after_s:
            stall = Stall(t - self._best_t)
        elif t - self._global_t >= prm.detour_max_s:
            stall = Stall(t - self._global_t, detour=True)
        if stall is not None:  # both clocks start again: a refused replan is retried later
            self._best_t = self._global_t = t
        return stall
