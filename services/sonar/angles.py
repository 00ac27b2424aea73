"""Ping360 head angles and the scanned sector (pure; the paper's "Obstacle Detection with Sonar").

Conventions (DESIGN "Frames, units, time"): the Ping360 is mounted at the bow; its head
angle is in **gradians** (400 per turn), 0 = bow, increasing **clockwise** seen from above
(the device's convention). Everything on the bus is in the **boat frame**: radians,
counter-clockwise positive, 0 = bow, wrapped to (-pi, pi]. So

    boat_rad = -grad * 2 pi / 400        (wrapped)
    grad     = (-boat_rad * 400 / 2 pi) mod 400

e.g. 100 grad (starboard beam) = -pi/2 rad, 300 grad (port beam) = +pi/2 rad.

The sector is scanned by stepping the head back and forth ("bouncing") over a symmetric
grid of head angles around the sector's centre; the grid step is a whole number of
gradians (the Ping360's motor step is 1 gradian = 0.9 deg; the paper's 1.8 deg = 2 grad).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

GRAD_PER_TURN = 400
DEG_PER_GRAD = 360.0 / GRAD_PER_TURN  # 0.9
RAD_PER_GRAD = 2.0 * math.pi / GRAD_PER_TURN


def grad_to_boat_rad(grad: ArrayLike) -> NDArray[np.float64] | float:
    """Ping360 head angle (gradians, clockwise from the bow) → boat-frame radians (CCW,
    0 = bow), wrapped to (-pi, pi]. Scalars give a float, arrays an array."""
    a = -np.asarray(grad, float) * RAD_PER_GRAD
    w = math.pi - np.mod(math.pi - a, 2.0 * math.pi)
    w = np.where(w <= -math.pi, w + 2.0 * math.pi, w)
    return float(w) if np.ndim(w) == 0 else w


def boat_rad_to_grad(rad: ArrayLike) -> NDArray[np.float64] | float:
    """Boat-frame radians (CCW, 0 = bow) → Ping360 head angle in gradians, in [0, 400)."""
    g = np.mod(-np.asarray(rad, float) / RAD_PER_GRAD, GRAD_PER_TURN)
    g = np.where(g >= GRAD_PER_TURN, g - GRAD_PER_TURN, g)  # np.mod may round up to 400
    return float(g) if np.ndim(g) == 0 else g


def step_grad(step_deg: float) -> int:
    """The head step in whole gradians for ``step_deg`` degrees; ValueError unless
    ``step_deg`` is a positive multiple of 0.9 deg (one motor step)."""
    k = step_deg / DEG_PER_GRAD
    if not (math.isfinite(k) and k >= 1 - 1e-9 and abs(k - round(k)) < 1e-6):
        raise ValueError(f"step_deg must be a positive multiple of 0.9 deg, got {step_deg}")
    return int(round(k))


def sector_angles(sector_deg: float, step_deg: float, centre_deg: float = 0.0) -> list[int]:
    """Head angles (gradians in [0, 400), clockwise from the bow) of one sweep, port to
    starboard: a symmetric grid of ``step_deg`` steps around ``centre_deg`` (boat-frame
    degrees, CCW positive: 0 = dead ahead) spanning at most ``sector_deg`` degrees.

    The default 120 deg at 1.8 deg gives 67 angles, -66..+66 gradians (+-59.4 deg; with
    the 2 deg beam the sector is covered to +-60.4 deg).
    """
    if not (0 < sector_deg <= 360):
        raise ValueError(f"sector_deg must be in (0, 360], got {sector_deg}")
    k = step_grad(step_deg)
    half = int(math.floor(sector_deg / 2.0 / DEG_PER_GRAD / k + 1e-9)) * k
    centre = -centre_deg / DEG_PER_GRAD  # clockwise gradians
    rel = range(-half, half + 1, k)
    out = [int(round(centre + g)) % GRAD_PER_TURN for g in rel]
    if len(set(out)) != len(out):  # a full turn: the two ends coincide
        out = out[:-1]
    return out


class Sweep:
    """Back-and-forth iteration over a sector's head angles: a, b, ..., z, y, ..., a, b, ...

    The end angles are pinged once per reversal (not twice in a row). ``restart()`` goes
    back to the first angle (after the device was lost).
    """

    def __init__(self, angles: list[int]) -> None:
        if not angles:
            raise ValueError("a sweep needs at least one angle")
        self.angles = list(angles)
        self._i = 0
        self._dir = 1

    def restart(self) -> None:
        self._i, self._dir = 0, 1

    def next(self) -> int:
        """The next head angle (gradians)."""
        a = self.angles[self._i]
        if len(self.angles) > 1:
            j = self._i + self._dir
            if not 0 <= j < len(self.angles):
                self._dir = -self._dir
                j = self._i + self._dir
            self._i = j
        return a
