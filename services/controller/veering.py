"""Slower while veering: the speed cap on a local path that leaves the global path (pure).

Why: a local path away from the executor's global path is the planner going around an
obstacle it has just mapped (DESIGN "planner": Lateral BIT* veers around obstacles in
the occupancy grid). Near it the map is still filling in (the rock grows as sonar and
camera see more of it, cutting the path again and again), the detour hugs the clearance,
and a boat that is held or backs off there drifts in the wind. The paper's boat made
~0.6 m/s there; with the tracking at full speed (``pose_filter``, the MPC weights) the
simulated boat reached the example scenario's rock at 0.8 m/s and once (1 of 4 missions)
ended pinned on it after the planner lost its path. Slowing down gives the mapper and
the planner time: the common practice of an obstacle-avoidance speed.

What: :func:`max_offset` is the largest distance (m) from a point of the local path to
the global polyline; when it exceeds ``offset_m`` (1 m) the local path is a detour
(:func:`is_detour`) and the controller's path speed is capped at ``speed_mps`` (0.5 m/s)
while it is the current path; counter ``veer_paths`` (detours entered).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike


@dataclass
class VeerConfig:
    """The speed while veering (TOML section ``[veer]``; module doc)."""

    enabled: bool = True
    """False: the speed hint applies on detours too."""
    offset_m: float = 1.0
    """A local path farther than this (m) from the global path is a detour."""
    speed_mps: float = 0.5
    """Path speed (m/s) on a detour (the smaller of this and the speed hint)."""

    def __post_init__(self) -> None:
        for name in ("offset_m", "speed_mps"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"veer {name} must be a finite number > 0, got {value!r}")


def max_offset(local: ArrayLike, global_path: ArrayLike) -> float:
    """Largest distance (m) from a point of ``local`` (n×2 ENU m) to the polyline
    ``global_path`` (m×2); 0 without points, the point distance for a one-point global
    path (vectorised over points × segments)."""
    p = np.asarray(local, float).reshape(-1, 2)
    g = np.asarray(global_path, float).reshape(-1, 2)
    if len(p) == 0 or len(g) == 0:
        return 0.0
    if len(g) == 1:
        return float(np.hypot(*(p - g[0]).T).max())
    a, ab = g[:-1], np.diff(g, axis=0)  # segments
    den = np.maximum((ab * ab).sum(1), 1e-12)
    t = np.clip(((p[:, None, :] - a[None]) * ab[None]).sum(2) / den[None], 0.0, 1.0)
    q = a[None] + t[..., None] * ab[None]
    d = np.hypot(*(q - p[:, None, :]).transpose(2, 0, 1))
    return float(d.min(axis=1).max())


def is_detour(local: ArrayLike, global_path: ArrayLike | None, cfg: VeerConfig) -> bool:
    """True when ``local`` leaves ``global_path`` by more than ``cfg.offset_m`` (None: no
    global path known, or ``cfg.enabled`` False: never)."""
    if not cfg.enabled or global_path is None:
        return False
    return max_offset(local, global_path) > cfg.offset_m
