"""A base-map picture of an ENU box: the MBTiles tiles under it mosaicked into one image.

:func:`tile_mosaic` takes an MBTiles file (web-mercator XYZ tiles, :mod:`common.mbtiles`),
the mission's geodetic origin and a box in ENU metres about it; it picks the deepest zoom
the file holds tiles of in the box whose mosaic stays within ``max_px`` pixels a side,
decodes those tiles (PNG, JPEG, WebP with OpenCV) into one RGBA ``uint8`` array (tiles the
file lacks, or cannot decode, left transparent) and returns it with its extent in ENU
metres ``(left, right, bottom, top)``, as ``matplotlib``'s ``imshow(extent=...)`` takes
it. A file that cannot be read, or holds no tile in the box, raises :class:`TileMapError`
with the reason.

The extent is the mosaic's corner latitudes/longitudes converted with
``pymap3d.geodetic2enu`` (:func:`common.geo.geodetic_to_enu`): at lake scale (a few km)
parallels and meridians are straight and axis-aligned in ENU to well under a metre, and
web mercator is linear in latitude across the mosaic to a few centimetres.

Source: the OpenStreetMap wiki "Slippy map tilenames" (the XYZ tile of a lon/lat and the
lon/lat of a tile's corner).
"""

from __future__ import annotations

import math
import sqlite3
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from common.geo import Origin, enu_to_geodetic, geodetic_to_enu
from common.mbtiles import MAX_ZOOM, MBTiles, MBTilesError

TILE_PX = 256  # the nominal tile edge (px) the pixel budget counts with
MAX_PX = 2048  # default budget: the mosaic's longest side (px)
MERCATOR_LAT = 85.0511287798  # web mercator's latitude limit (deg)


class TileMapError(Exception):
    """The tiles cannot give a base map of the box; the message says why."""


@dataclass(frozen=True)
class TileMap:
    """A mosaic of base-map tiles.

    ``image``: ``(h, w, 4)`` uint8 RGBA, row 0 at the north, alpha 0 where a tile is
    missing. ``extent``: ``(left, right, bottom, top)`` ENU metres of its outer edges.
    ``zoom``: the tiles' zoom; ``tiles``: how many were drawn; ``attribution``: the file's
    ``attribution`` metadata (None without one)."""

    image: np.ndarray
    extent: tuple[float, float, float, float]
    zoom: int
    tiles: int
    attribution: str | None


def tile_of(lat: float, lon: float, z: int) -> tuple[int, int]:
    """The XYZ ``(x, y)`` of the zoom-``z`` tile holding ``lat, lon`` (degrees), clamped
    to the map (latitudes beyond web mercator's ±85.05° to its edge rows)."""
    n = 1 << z
    lat = max(-MERCATOR_LAT, min(MERCATOR_LAT, lat))
    x = math.floor((lon + 180.0) / 360.0 * n)
    y = math.floor((1.0 - math.asinh(math.tan(math.radians(lat))) / math.pi) / 2.0 * n)
    return min(max(x, 0), n - 1), min(max(y, 0), n - 1)


def tile_corner(x: float, y: float, z: int) -> tuple[float, float]:
    """``(lat, lon)`` degrees of the north-west corner of XYZ tile ``(z, x, y)``
    (``x + 1``, ``y + 1`` give the east and south edges)."""
    n = 1 << z
    lat = math.degrees(math.atan(math.sinh(math.pi * (1.0 - 2.0 * y / n))))
    return lat, x / n * 360.0 - 180.0


def decode_tile(data: bytes) -> np.ndarray | None:
    """An encoded tile (PNG, JPEG, WebP, ...) as ``(h, w, 4)`` uint8 RGBA; None when
    OpenCV cannot decode it."""
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None or img.dtype != np.uint8:
        return None
    if img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2RGBA)
    code = {3: cv2.COLOR_BGR2RGBA, 4: cv2.COLOR_BGRA2RGBA}.get(img.shape[2])
    return None if code is None else cv2.cvtColor(img, code)


def open_tiles(path: str | Path) -> MBTiles:
    """``MBTiles(path)`` read-only, checked readable (its tiles table queried);
    TileMapError with the reason otherwise."""
    try:
        mb = MBTiles(path)
    except MBTilesError as e:
        raise TileMapError(str(e)) from None
    try:
        mb.count()
    except sqlite3.DatabaseError as e:
        mb.close()
        raise TileMapError(f"{path}: unreadable MBTiles: {e}") from None
    return mb


def tile_mosaic(
    tiles: str | Path | MBTiles,
    origin: Origin | Sequence[float],
    box: Sequence[float],
    max_px: int = MAX_PX,
) -> TileMap:
    """The base map of ENU box ``box = (x0, y0, x1, y1)`` (metres about ``origin``,
    ``(lat0 deg, lon0 deg[, alt0 m])`` or an :class:`~common.geo.Origin`) from the
    MBTiles ``tiles`` (a path, opened and closed here, or an open file): the tiles of the
    deepest zoom that has any in the box and whose mosaic is at most ``max_px`` pixels
    (counted at 256 px a tile) on its long side, as a :class:`TileMap`. TileMapError when
    the file cannot be read or holds no tile in the box."""
    o = origin if isinstance(origin, Origin) else Origin(*(float(v) for v in origin))
    x0, y0, x1, y1 = (float(v) for v in box)
    lat, lon, _ = enu_to_geodetic([x0, x1, x0, x1], [y0, y0, y1, y1], 0.0, o)
    south, north = float(lat.min()), float(lat.max())
    west, east = float(lon.min()), float(lon.max())
    mb = open_tiles(tiles) if not isinstance(tiles, MBTiles) else tiles
    try:
        try:
            return _mosaic(mb, o, (west, south, east, north), max_px)
        except sqlite3.DatabaseError as e:
            raise TileMapError(f"{mb.path}: unreadable MBTiles: {e}") from None
    finally:
        if mb is not tiles:
            mb.close()


def draw_base_map(
    ax: Any, tiles: str | Path | MBTiles, origin: Origin | Sequence[float], box: Sequence[float]
) -> None:
    """Draw :func:`tile_mosaic` of ``box`` (ENU m about ``origin``) on the matplotlib axes
    ``ax`` under everything (zorder 0), with its attribution in the lower right corner.
    TileMapError as :func:`tile_mosaic` (nothing drawn)."""
    tm = tile_mosaic(tiles, origin, box)
    ax.imshow(tm.image, extent=tm.extent, zorder=0, interpolation="bilinear")
    if tm.attribution:
        ax.text(
            0.995,
            0.005,
            tm.attribution,
            transform=ax.transAxes,
            ha="right",
            va="bottom",
            fontsize=6,
            zorder=12,
            bbox={"boxstyle": "square,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.7},
        )


def _mosaic(mb: MBTiles, o: Origin, wsen: tuple[float, ...], max_px: int) -> TileMap:
    west, south, east, north = wsen
    for z in range(MAX_ZOOM, -1, -1):
        xa, ya = tile_of(north, west, z)
        xb, yb = tile_of(south, east, z)
        if max(xb - xa + 1, yb - ya + 1) * TILE_PX > max_px:
            continue
        have = [(x, y) for y in range(ya, yb + 1) for x in range(xa, xb + 1) if mb.has(z, x, y)]
        if have:
            break
    else:
        raise TileMapError(
            f"{mb.path}: no tile within {max_px} px covers the box "
            f"(lon {west:.6f}..{east:.6f}, lat {south:.6f}..{north:.6f})"
        )
    decoded = {}
    for x, y in have:
        data = mb.get(z, x, y)
        img = None if data is None else decode_tile(data)
        if img is not None:
            decoded[x, y] = img
    if not decoded:
        raise TileMapError(f"{mb.path}: none of the {len(have)} zoom-{z} tiles decodes")
    px = next(iter(decoded.values())).shape[0]  # 256, or 512 for "retina" tiles
    image = np.zeros(((yb - ya + 1) * px, (xb - xa + 1) * px, 4), np.uint8)
    for (x, y), img in decoded.items():
        if img.shape[:2] != (px, px):
            img = cv2.resize(img, (px, px), interpolation=cv2.INTER_AREA)
        image[(y - ya) * px : (y - ya + 1) * px, (x - xa) * px : (x - xa + 1) * px] = img
    (lat_n, lon_w), (lat_s, lon_e) = tile_corner(xa, ya, z), tile_corner(xb + 1, yb + 1, z)
    lats, lons = [lat_n, lat_n, lat_s, lat_s], [lon_w, lon_e, lon_w, lon_e]
    e, n, _ = geodetic_to_enu(lats, lons, o.alt0, o)
    extent = (
        float(e[[0, 2]].mean()),
        float(e[[1, 3]].mean()),
        float(n[[2, 3]].mean()),
        float(n[[0, 1]].mean()),
    )
    try:
        attribution = mb.metadata().get("attribution")
    except MBTilesError:
        attribution = None
    return TileMap(image, extent, z, len(decoded), attribution)
