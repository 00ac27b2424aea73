"""common/tilemap.py: the base-map mosaic of an ENU box, from a tiny MBTiles of solid-colour
tiles written here. Where each tile lies is computed independently with ``mercantile``
(tile bounds) and ``pymap3d`` (geodetic <-> ENU), not with the module under test."""

from __future__ import annotations

from pathlib import Path

import cv2
import mercantile
import numpy as np
import pymap3d
import pytest

from common.mbtiles import MBTiles
from common.tilemap import TileMapError, tile_mosaic

Z = 16
LAT, LON = 46.965, 9.02
CENTRE = mercantile.tile(LON, LAT, Z)
_b = mercantile.bounds(CENTRE)
ORIGIN = ((_b.south + _b.north) / 2, (_b.west + _b.east) / 2, 0.0)  # the centre tile's middle
BOX = (-300.0, -300.0, 300.0, 300.0)  # ENU m: the centre tile (~420 m) and its 8 neighbours
MISSING = (1, 1)  # (dx, dy) of the neighbour left out (south-east: y grows southwards)
ATTRIBUTION = "© test tiles"
T18 = mercantile.tile(LON, LAT, 18)  # a zoom-18 tile inside the box


def colour(dx: int, dy: int) -> tuple[int, int, int]:
    """The RGB of the tile (dx, dy) away from the centre one: all nine differ."""
    return (40 + 80 * (dx + 1), 40 + 80 * (dy + 1), 120 + 20 * (3 * dx + dy))


def solid(rgb: tuple[int, int, int], ext: str = ".png", px: int = 256) -> bytes:
    img = np.empty((px, px, 3), np.uint8)
    img[:] = rgb[::-1]  # OpenCV writes BGR
    ok, buf = cv2.imencode(ext, img)
    assert ok
    return buf.tobytes()


def enu(lat: float, lon: float) -> tuple[float, float]:
    e, n, _ = pymap3d.geodetic2enu(lat, lon, 0.0, *ORIGIN)
    return float(e), float(n)


def pixel(tm, e: float, n: float) -> np.ndarray:
    """The mosaic's pixel at ENU (e, n), placed by the returned extent."""
    left, right, bottom, top = tm.extent
    h, w = tm.image.shape[:2]
    col = int((e - left) / (right - left) * w)
    row = int((top - n) / (top - bottom) * h)
    return tm.image[row, col]


@pytest.fixture
def tiles(tmp_path: Path) -> Path:
    f = tmp_path / "t.mbtiles"
    with MBTiles(f, "w") as mb:
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                if (dx, dy) != MISSING:
                    ext = ".jpg" if (dx, dy) == (-1, 1) else ".png"
                    mb.put(Z, CENTRE.x + dx, CENTRE.y + dy, solid(colour(dx, dy), ext))
        # a coarser tile (must lose to zoom 16) and a finer one inside the box (wins only
        # when its mosaic of the box fits the pixel budget)
        t14 = mercantile.tile(LON, LAT, 14)
        mb.put(14, t14.x, t14.y, solid((255, 255, 255)))
        mb.put(18, T18.x, T18.y, solid((1, 2, 3)))
        mb.set_metadata(format="png", attribution=ATTRIBUTION)
    return f


def test_the_mosaic_puts_each_tile_where_it_lies(tiles: Path) -> None:
    tm = tile_mosaic(tiles, ORIGIN, BOX, max_px=1024)  # zoom 18 would need ~1800 px
    assert tm.zoom == Z and tm.tiles == 8 and tm.attribution == ATTRIBUTION
    assert tm.image.dtype == np.uint8 and tm.image.shape == (3 * 256, 3 * 256, 4)
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            b = mercantile.bounds(CENTRE.x + dx, CENTRE.y + dy, Z)
            for fx, fy in ((0.25, 0.25), (0.5, 0.5), (0.75, 0.8)):
                e, n = enu(b.north + fy * (b.south - b.north), b.west + fx * (b.east - b.west))
                p = pixel(tm, e, n)
                if (dx, dy) == MISSING:
                    assert p[3] == 0, (dx, dy)  # transparent
                else:
                    assert p[3] == 255
                    tol = 3 if (dx, dy) == (-1, 1) else 0  # the JPEG one
                    assert np.abs(p[:3].astype(int) - colour(dx, dy)).max() <= tol, (dx, dy, p)


def test_the_extent_is_the_tiles_outer_edges(tiles: Path) -> None:
    tm = tile_mosaic(tiles, ORIGIN, BOX, max_px=1024)
    nw = mercantile.bounds(CENTRE.x - 1, CENTRE.y - 1, Z)
    se = mercantile.bounds(CENTRE.x + 1, CENTRE.y + 1, Z)
    left, top = enu(nw.north, nw.west)
    right, bottom = enu(se.south, se.east)
    assert tm.extent == pytest.approx((left, right, bottom, top), abs=1.0)
    # the box lies inside, a tile's width (~420 m) from each side at most
    assert left < BOX[0] and right > BOX[2] and bottom < BOX[1] and top > BOX[3]


def test_the_deepest_zoom_within_the_budget_wins(tiles: Path) -> None:
    tm = tile_mosaic(tiles, ORIGIN, BOX)  # 2048 px: zoom 18's 7 x 7 tiles fit
    assert tm.zoom == 18 and tm.tiles == 1
    assert max(tm.image.shape[:2]) <= 2048
    b = mercantile.bounds(T18)
    assert tuple(pixel(tm, *enu((b.south + b.north) / 2, (b.west + b.east) / 2))) == (1, 2, 3, 255)
    e, n = enu(b.north + 0.0005, b.west)  # ~55 m north of it: no zoom-18 tile there
    assert pixel(tm, e, n)[3] == 0
    with MBTiles(tiles) as mb:  # an open file works too, and is left open
        assert tile_mosaic(mb, ORIGIN, BOX, max_px=1024).zoom == Z
        assert mb.count() == 10


def test_no_tile_in_the_box_is_a_reason(tiles: Path) -> None:
    far = (50_000.0, 50_000.0, 50_500.0, 50_500.0)
    with pytest.raises(TileMapError, match="no tile"):
        tile_mosaic(tiles, ORIGIN, far)


def test_undecodable_tiles_are_a_reason(tmp_path: Path) -> None:
    f = tmp_path / "bad-tiles.mbtiles"
    with MBTiles(f, "w") as mb:
        mb.put(Z, CENTRE.x, CENTRE.y, b"not an image")
    with pytest.raises(TileMapError, match="decodes"):
        tile_mosaic(f, ORIGIN, BOX)


def test_an_unreadable_file_is_a_reason(tmp_path: Path) -> None:
    with pytest.raises(TileMapError, match="no such file"):
        tile_mosaic(tmp_path / "absent.mbtiles", ORIGIN, BOX)
    junk = tmp_path / "junk.mbtiles"
    junk.write_bytes(b"SQLite format 3\0" + bytes(range(256)) * 8)
    with pytest.raises(TileMapError, match="junk.mbtiles"):
        tile_mosaic(junk, ORIGIN, BOX)
