"""Geodesy and angle conventions (DESIGN "Frames, units, time").

- Geo: WGS84 degrees; local: ENU metres about the mission origin, via pymap3d.
- Yaw: radians, ENU, 0 = east, counter-clockwise positive, wrapped to (-pi, pi].
- Compass/MAVLink heading: degrees clockwise from north in [0, 360).
- NED yaw: radians clockwise from north (aerospace convention).
- Boat body frame FLU: x forward, y left, z up.

All functions accept scalars or numpy arrays (vectorised).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymap3d
from numpy.typing import ArrayLike, NDArray

TAU = 2.0 * math.pi


@dataclass(frozen=True)
class Origin:
    """The mission's ENU origin: WGS84 latitude/longitude (deg), ellipsoidal altitude (m)."""

    lat0: float
    lon0: float
    alt0: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lat0) and -90.0 <= self.lat0 <= 90.0):
            raise ValueError(f"Origin.lat0 must be in [-90, 90] degrees, got {self.lat0}")
        if not (math.isfinite(self.lon0) and -180.0 <= self.lon0 <= 180.0):
            raise ValueError(f"Origin.lon0 must be in [-180, 180] degrees, got {self.lon0}")
        if not math.isfinite(self.alt0):
            raise ValueError(f"Origin.alt0 must be finite, got {self.alt0}")


def geodetic_to_enu(
    lat: ArrayLike, lon: ArrayLike, alt: ArrayLike, origin: Origin
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """WGS84 (deg, deg, m) → ENU (east, north, up) metres about ``origin``."""
    e, n, u = pymap3d.geodetic2enu(
        np.asarray(lat, float),
        np.asarray(lon, float),
        np.asarray(alt, float),
        origin.lat0,
        origin.lon0,
        origin.alt0,
    )
    return np.asarray(e), np.asarray(n), np.asarray(u)


def enu_to_geodetic(
    east: ArrayLike, north: ArrayLike, up: ArrayLike, origin: Origin
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """ENU metres about ``origin`` → WGS84 (lat deg, lon deg, alt m)."""
    lat, lon, alt = pymap3d.enu2geodetic(
        np.asarray(east, float),
        np.asarray(north, float),
        np.asarray(up, float),
        origin.lat0,
        origin.lon0,
        origin.alt0,
    )
    return np.asarray(lat), np.asarray(lon), np.asarray(alt)


def wrap_angle(a: ArrayLike) -> NDArray[np.float64] | float:
    """Wrap radians to (-pi, pi]."""
    w = math.pi - np.mod(math.pi - np.asarray(a, float), TAU)
    w = np.where(w <= -math.pi, w + TAU, w)  # np.mod may round up to exactly TAU
    return float(w) if np.ndim(w) == 0 else w


def angle_diff(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64] | float:
    """Signed smallest difference ``a - b`` in (-pi, pi]."""
    return wrap_angle(np.asarray(a, float) - np.asarray(b, float))


def enu_yaw_to_compass_deg(yaw: ArrayLike) -> NDArray[np.float64] | float:
    """ENU yaw (rad, CCW from east) → compass heading (deg, CW from north) in [0, 360)."""
    h = np.mod(90.0 - np.degrees(np.asarray(yaw, float)), 360.0)
    h = np.where(h >= 360.0, h - 360.0, h)  # np.mod of a tiny negative rounds to 360
    return float(h) if np.ndim(h) == 0 else h


def compass_deg_to_enu_yaw(heading_deg: ArrayLike) -> NDArray[np.float64] | float:
    """Compass heading (deg, CW from north) → ENU yaw (rad) in (-pi, pi]."""
    return wrap_angle(np.radians(90.0 - np.asarray(heading_deg, float)))


def ned_yaw_to_enu_yaw(yaw_ned: ArrayLike) -> NDArray[np.float64] | float:
    """NED yaw (rad, CW from north) → ENU yaw (rad, CCW from east)."""
    return wrap_angle(math.pi / 2.0 - np.asarray(yaw_ned, float))


def enu_yaw_to_ned_yaw(yaw: ArrayLike) -> NDArray[np.float64] | float:
    """ENU yaw (rad) → NED yaw (rad, CW from north), wrapped to (-pi, pi]."""
    return wrap_angle(math.pi / 2.0 - np.asarray(yaw, float))


def body_to_enu(points_flu: ArrayLike, x: float, y: float, yaw: float) -> NDArray[np.float64]:
    """Boat-frame points (n×2 FLU m) → ENU (n×2 m) for a boat at (x, y) with ENU ``yaw``."""
    p = np.atleast_2d(np.asarray(points_flu, float))[:, :2]
    c, s = math.cos(yaw), math.sin(yaw)
    return np.column_stack((x + c * p[:, 0] - s * p[:, 1], y + s * p[:, 0] + c * p[:, 1]))


def enu_to_body(points_enu: ArrayLike, x: float, y: float, yaw: float) -> NDArray[np.float64]:
    """ENU points (n×2 m) → boat frame FLU (n×2 m) for a boat at (x, y) with ENU ``yaw``."""
    p = np.atleast_2d(np.asarray(points_enu, float))[:, :2]
    dx, dy = p[:, 0] - x, p[:, 1] - y
    c, s = math.cos(yaw), math.sin(yaw)
    return np.column_stack((c * dx + s * dy, -s * dx + c * dy))
