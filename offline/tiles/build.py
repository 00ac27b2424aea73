"""``asv tiles build``: web-mercator PNG tiles of a GeoTIFF, into an MBTiles file.

Each tile (256 x 256 px, enumerated with ``mercantile`` over the raster's lon/lat bounds)
is warped from the raster in any CRS to its EPSG:3857 bounds with
``rasterio.warp.reproject`` (nearest neighbour for a probability, bilinear for colour when
the tile's pixels are finer than the raster's, the average of the covered cells when
coarser), then coloured:

- a water probability (one band in [0, 1]: a band described ``water_probability``, or
  band 1 of a one- or two-band raster such as ``mission/examples/lake/prob.tif``) is a
  linear ramp from :data:`LAND` (light tan, p = 0) to :data:`WATER` (blue, p = 1);
- a colour image (three bands: ``B04, B03, B02`` by description, or bands 1-3, or
  ``--bands``) is scaled to 8 bit between each band's 2nd and 98th percentile of the whole
  raster (one stretch for every tile, so neighbouring tiles match);
- nodata, NaN and everything outside the raster are transparent (alpha 0).

Every tile the enumeration names is written (a tile wholly outside the raster as a small
transparent PNG, counted ``empty`` in the summary). The file is written beside the output
and renamed over it when complete (:func:`common.fileio.atomic_target`), so an
interrupted build leaves any earlier file as it was. Without ``--zoom`` the range is 12
(or less for a coarse raster) to the first zoom whose pixel is no larger than the
raster's (in web-mercator metres), capped at 18.

Source: OpenStreetMap wiki "Slippy map tilenames" (the XYZ scheme, 256 px tiles of
EPSG:3857; ground pixel = 2 pi R cos(lat) / (256 2^z)); MBTiles specification 1.3; the PNG
specification (W3C, 2003: IHDR, IDAT zlib stream, IEND, filter type 0).
"""

from __future__ import annotations

import math
import struct
import sys
import time
import warnings
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import mercantile
import numpy as np
import rasterio
import rasterio.errors
from affine import Affine
from rasterio.crs import CRS
from rasterio.enums import Resampling
from rasterio.warp import calculate_default_transform, reproject, transform_bounds
from tqdm import tqdm

from common.fileio import atomic_target
from common.mbtiles import MBTiles
from offline.tiles import TileError, parse_zooms

TILE_PX = 256  # tile side (pixels)
MERCATOR = CRS.from_epsg(3857)
MAX_LAT = 85.0511287798  # web-mercator latitude limit (degrees)
DEFAULT_MIN_ZOOM = 12
DEFAULT_MAX_ZOOM_CAP = 18
WATER = (38, 110, 190)  # RGB of water probability 1
LAND = (226, 218, 196)  # RGB of water probability 0 (light tan)
# The zooms `asv demo` builds for the example lake (mission/examples/lake/prob.tif, 3 x 3 km):
# 107 tiles, about 1.2 s on 2 cores; the dashboard over-zooms z16 (1.6 m pixels) beyond.
DEMO_ZOOMS = range(12, 17)
STRETCH_PERCENTILES = (2.0, 98.0)  # colour stretch limits (percent of valid pixels)
STRETCH_SAMPLE_PX = 1024  # longest side of the decimated read the stretch is taken from
PROBABILITY_TOLERANCE = 1e-3  # how far outside [0, 1] a probability band may stray
RGB_NAMES = (("B04", "B03", "B02"), ("B4", "B3", "B2"), ("RED", "GREEN", "BLUE"))
Kind = Literal["probability", "rgb"]


# -- pure: zooms, colours, PNG --------------------------------------------------------


def mercator_pixel_m(z: int) -> float:
    """The side of a tile pixel at zoom ``z`` in web-mercator metres (ground metres at the
    equator; times cos(latitude) elsewhere)."""
    return mercantile.CE / (TILE_PX * 2**z)


def default_zooms(
    pixel_m: float, lo: int = DEFAULT_MIN_ZOOM, cap: int = DEFAULT_MAX_ZOOM_CAP
) -> range:
    """The default zoom range for a raster of ``pixel_m`` web-mercator metres per pixel:
    from ``lo`` to the first zoom whose tile pixel is no larger than the raster's (capped
    at ``cap``); ``lo`` drops to that zoom for a coarse raster."""
    if not pixel_m > 0 or not math.isfinite(pixel_m):
        raise TileError(f"raster pixel size {pixel_m} m is not a positive number")
    hi = math.ceil(math.log2(mercantile.CE / (TILE_PX * pixel_m)) - 1e-9)
    hi = max(0, min(cap, hi))
    return range(min(lo, hi), hi + 1)


def tiles_for(bounds: Sequence[float], zooms: range) -> list[mercantile.Tile]:
    """Every XYZ tile of ``zooms`` that meets ``bounds`` (west, south, east, north in
    degrees), zoom by zoom (mercantile's order)."""
    w, s, e, n = bounds
    return list(mercantile.tiles(w, s, e, n, list(zooms)))


def center_zoom(bounds: Sequence[float], zooms: range, view_px: int = 1024) -> int:
    """The zoom (within ``zooms``) at which ``bounds`` (w, s, e, n degrees) just fit a view
    of ``view_px`` pixels a side: the metadata ``center``'s zoom."""
    w, s, e, n = bounds
    x0, y0 = mercantile.xy(w, s)
    x1, y1 = mercantile.xy(e, n)
    extent = max(abs(x1 - x0), abs(y1 - y0), 1e-6)
    z = math.floor(math.log2(mercantile.CE * view_px / (TILE_PX * extent)))
    return max(zooms.start, min(zooms.stop - 1, z))


def probability_lut(levels: int = 256) -> np.ndarray:
    """The colour table of :func:`render_probability`: RGBA (levels + 1, 4) uint8, row i
    the colour of probability i / (levels - 1) and the last row transparent (NaN)."""
    q = np.linspace(0.0, 1.0, levels, dtype=np.float64)[:, None]
    land = np.asarray(LAND, np.float64)
    water = np.asarray(WATER, np.float64)
    lut = np.zeros((levels + 1, 4), np.uint8)
    lut[:levels, :3] = np.rint(land + q * (water - land)).astype(np.uint8)
    lut[:levels, 3] = 255
    return lut


_LUT = probability_lut()


def render_probability(p: np.ndarray) -> np.ndarray:
    """RGBA (H, W, 4) uint8 of a water probability ``p`` (H, W) float: the ramp from
    :data:`LAND` (0) to :data:`WATER` (1) in 256 steps, values clipped to [0, 1]; NaN
    transparent."""
    p = np.asarray(p, dtype=np.float32)
    levels = _LUT.shape[0] - 1
    with np.errstate(invalid="ignore"):
        idx = np.rint(np.clip(p, 0.0, 1.0) * (levels - 1))
    idx = np.where(np.isfinite(idx), idx, levels).astype(np.intp)
    return _LUT[idx]


def stretch_limits(
    sample: np.ndarray, percentiles: tuple[float, float] = STRETCH_PERCENTILES
) -> tuple[np.ndarray, np.ndarray]:
    """Per band of ``sample`` (B, ...) float with NaN for nodata: the low and high
    percentiles (B,) of its valid values (a band with none gets 0 and 1; a flat band
    gets hi = lo + 1)."""
    b = sample.reshape(sample.shape[0], -1)
    lo = np.zeros(b.shape[0])
    hi = np.ones(b.shape[0])
    for i, band in enumerate(b):
        v = band[np.isfinite(band)]
        if v.size:
            lo[i], hi[i] = np.percentile(v, percentiles)
            if not hi[i] > lo[i]:
                hi[i] = lo[i] + 1.0
    return lo, hi


def render_rgb(bands: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """RGBA (H, W, 4) uint8 of colour ``bands`` (3, H, W) float: each band scaled linearly
    from ``lo`` (0) to ``hi`` (255) and clipped; a pixel with any NaN is transparent."""
    a = np.asarray(bands, dtype=np.float32)
    ok = np.isfinite(a).all(axis=0)
    lo3 = np.asarray(lo, np.float32)[:, None, None]
    hi3 = np.asarray(hi, np.float32)[:, None, None]
    scaled = np.clip((np.nan_to_num(a) - lo3) / (hi3 - lo3), 0.0, 1.0) * 255.0
    rgba = np.zeros((a.shape[1], a.shape[2], 4), np.uint8)
    rgba[..., :3] = np.rint(np.moveaxis(scaled, 0, -1)).astype(np.uint8)
    rgba[..., 3] = np.where(ok, 255, 0)
    rgba[~ok, :3] = 0
    return rgba


def encode_png(rgba: np.ndarray, level: int = 6) -> bytes:
    """An 8-bit RGBA PNG (bytes) of ``rgba`` (H, W, 4) uint8, filter type 0, zlib
    ``level``."""
    a = np.ascontiguousarray(rgba, dtype=np.uint8)
    h, w = a.shape[:2]
    raw = np.zeros((h, 1 + 4 * w), np.uint8)  # one filter byte (0) per scanline
    raw[:, 1:] = a.reshape(h, 4 * w)

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (
            struct.pack(">I", len(data))
            + kind
            + data
            + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
        )

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 6, 0, 0, 0)  # 8 bit, RGBA, deflate, no interlace
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(raw.tobytes(), level))
        + chunk(b"IEND", b"")
    )


# -- the raster -------------------------------------------------------------------------


@dataclass(frozen=True)
class Source:
    """What the tiles of one raster need: the open dataset, the bands rendered (1-based),
    how (``kind``), its lon/lat ``bounds`` (w, s, e, n degrees), its pixel size in
    web-mercator metres and, for colour, the stretch limits (per band, raster units)."""

    ds: Any
    bands: tuple[int, ...]
    kind: Kind
    bounds: tuple[float, float, float, float]
    pixel_m: float
    lo: np.ndarray | None = None
    hi: np.ndarray | None = None


def choose_bands(descriptions: Sequence[str | None], count: int) -> tuple[tuple[int, ...], Kind]:
    """The bands to render and how, from the band ``descriptions`` and ``count``: a band
    described ``water_probability`` → probability; ``B04,B03,B02`` (or ``B4,B3,B2`` or
    ``red,green,blue``) → colour; otherwise 3+ bands → colour of 1, 2, 3; fewer →
    probability of band 1."""
    names = [(d or "").strip().upper() for d in descriptions]
    if "WATER_PROBABILITY" in names:
        return (names.index("WATER_PROBABILITY") + 1,), "probability"
    for rgb in RGB_NAMES:
        if all(c in names for c in rgb):
            return tuple(names.index(c) + 1 for c in rgb), "rgb"
    if count >= 3:
        return (1, 2, 3), "rgb"
    return (1,), "probability"


def open_source(path: str | Path, bands: Sequence[int] | None = None) -> Source:
    """Open ``path`` and work out what :func:`render_tile` needs (see :class:`Source`);
    :class:`TileError` for a missing or unreadable file, a raster without CRS, bad
    ``bands`` (one band = probability, three = colour) or a probability band outside
    [0, 1]. The caller closes ``Source.ds``."""
    p = Path(path)
    if not p.exists():
        raise TileError(f"{p}: no such raster")
    try:
        with warnings.catch_warnings():  # no geotransform: refused below, without the warning
            warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
            ds = rasterio.open(p)
    except (rasterio.errors.RasterioIOError, rasterio.errors.RasterioError) as e:
        raise TileError(f"{p}: not a readable raster ({e})") from None
    try:
        return _describe(ds, p, bands)
    except BaseException:
        ds.close()
        raise


def _describe(ds: Any, p: Path, bands: Sequence[int] | None) -> Source:
    if ds.crs is None:
        raise TileError(f"{p}: the raster has no CRS (georeference it, e.g. gdal_edit.py -a_srs)")
    if ds.transform.is_identity:
        raise TileError(f"{p}: the raster has no geotransform (georeference it first)")
    if bands is None:
        chosen, kind = choose_bands(ds.descriptions, ds.count)
    else:
        chosen = tuple(int(b) for b in bands)
        if len(chosen) not in (1, 3):
            raise TileError(f"--bands needs 1 band (probability) or 3 (colour), not {chosen}")
        kind = "probability" if len(chosen) == 1 else "rgb"
    bad = [b for b in chosen if not 1 <= b <= ds.count]
    if bad:
        raise TileError(f"{p}: no band {bad[0]} (the raster has {ds.count})")
    try:
        w, s, e, n = transform_bounds(ds.crs, "EPSG:4326", *ds.bounds, densify_pts=21)
        tr, _, _ = calculate_default_transform(ds.crs, MERCATOR, ds.width, ds.height, *ds.bounds)
    except Exception as err:  # a CRS PROJ cannot take to lon/lat
        raise TileError(f"{p}: cannot place the raster on the globe ({err})") from None
    bounds = (max(w, -180.0), max(s, -MAX_LAT), min(e, 180.0), min(n, MAX_LAT))
    if not (bounds[0] < bounds[2] and bounds[1] < bounds[3]):
        raise TileError(f"{p}: the raster's bounds {bounds} are empty in web mercator")
    pixel_m = float(min(abs(tr.a), abs(tr.e)))
    sample = _sample(ds, chosen)
    if kind == "probability":
        v = sample[np.isfinite(sample)]
        if v.size and (v.min() < -PROBABILITY_TOLERANCE or v.max() > 1 + PROBABILITY_TOLERANCE):
            raise TileError(
                f"{p}: band {chosen[0]} spans [{v.min():g}, {v.max():g}], not a probability "
                "in [0, 1] (pass --bands R,G,B for a colour image)"
            )
        return Source(ds, chosen, kind, bounds, pixel_m)
    lo, hi = stretch_limits(sample)
    return Source(ds, chosen, kind, bounds, pixel_m, lo, hi)


def _sample(ds: Any, bands: tuple[int, ...]) -> np.ndarray:
    """A decimated read (longest side at most :data:`STRETCH_SAMPLE_PX`) of ``bands`` as
    float32 with NaN for nodata."""
    f = max(1.0, max(ds.width, ds.height) / STRETCH_SAMPLE_PX)
    shape = (len(bands), max(1, round(ds.height / f)), max(1, round(ds.width / f)))
    m = ds.read(list(bands), out_shape=shape, masked=True, resampling=Resampling.nearest)
    return np.ma.filled(m.astype(np.float32), np.nan)


def render_tile(src: Source, tile: mercantile.Tile) -> np.ndarray:
    """The RGBA (256, 256, 4) uint8 pixels of ``tile`` warped from ``src`` (transparent
    outside the raster and over nodata)."""
    b = mercantile.xy_bounds(tile)
    px = (b.right - b.left) / TILE_PX  # tile pixel (web-mercator metres)
    dst_transform = Affine(px, 0.0, b.left, 0.0, -px, b.top)
    dst = np.full((len(src.bands), TILE_PX, TILE_PX), np.nan, np.float32)
    if mercator_pixel_m(tile.z) > src.pixel_m:
        resampling = Resampling.average
    else:
        resampling = Resampling.nearest if src.kind == "probability" else Resampling.bilinear
    reproject(
        source=rasterio.band(src.ds, list(src.bands)),
        destination=dst,
        src_nodata=src.ds.nodata,
        dst_transform=dst_transform,
        dst_crs=MERCATOR,
        dst_nodata=np.nan,
        resampling=resampling,
    )
    if src.kind == "probability":
        return render_probability(dst[0])
    assert src.lo is not None and src.hi is not None
    return render_rgb(dst, src.lo, src.hi)


# -- the build ----------------------------------------------------------------------------


def build_tiles(
    raster: str | Path,
    out: str | Path,
    zooms: str | int | range | tuple[int, int] | None = None,
    *,
    bands: Sequence[int] | None = None,
    name: str | None = None,
    attribution: str | None = None,
    description: str | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Render ``raster`` (a GeoTIFF in any CRS) into the MBTiles file ``out`` (replaced
    atomically when complete) at ``zooms`` (see :func:`offline.tiles.parse_zooms`; None =
    :func:`default_zooms`). Returns the summary: ``path``, ``kind``, ``zooms`` [min, max],
    ``bounds`` (w, s, e, n degrees), ``tiles`` written, ``empty`` (wholly transparent)
    tiles, ``bytes`` of tile data, ``seconds`` (wall). Raises :class:`TileError` for bad
    input."""
    t0 = time.monotonic()
    raster = Path(raster)
    out = Path(out)
    src = open_source(raster, bands)
    try:
        zr = default_zooms(src.pixel_m) if zooms is None else parse_zooms(zooms)
        todo = tiles_for(src.bounds, zr)
        meta = _metadata(src, raster, zr, name, attribution, description)
        n_empty = n_bytes = 0
        with atomic_target(out, suffix=".part") as tmp, rasterio.Env():
            with MBTiles(tmp, mode="w") as mb:
                mb.set_metadata(meta)
                for t in tqdm(
                    todo, desc="tiles", unit="tile", file=sys.stderr, disable=not progress
                ):
                    rgba = render_tile(src, t)
                    n_empty += int(not rgba[..., 3].any())
                    data = encode_png(rgba)
                    n_bytes += len(data)
                    mb.put(t.z, t.x, t.y, data)
    finally:
        src.ds.close()
    return {
        "path": str(out),
        "kind": src.kind,
        "zooms": [zr.start, zr.stop - 1],
        "bounds": list(src.bounds),
        "tiles": len(todo),
        "empty": n_empty,
        "bytes": n_bytes,
        "seconds": round(time.monotonic() - t0, 3),
    }


def _metadata(
    src: Source,
    raster: Path,
    zr: range,
    name: str | None,
    attribution: str | None,
    description: str | None,
) -> dict[str, Any]:
    w, s, e, n = src.bounds
    if description is None:
        if src.kind == "probability":
            description = (
                f"water probability of {raster.name} (band {src.bands[0]}): "
                "blue = water, tan = land, transparent = no data"
            )
        else:
            pct = "-".join(f"{q:g}" for q in STRETCH_PERCENTILES)
            description = (
                f"colour of {raster.name} (bands {','.join(map(str, src.bands))}), {pct} % stretch"
            )
    return {
        "name": name or raster.stem,
        "format": "png",
        "bounds": src.bounds,
        "center": ((w + e) / 2, (s + n) / 2, center_zoom(src.bounds, zr)),
        "minzoom": zr.start,
        "maxzoom": zr.stop - 1,
        "type": "baselayer",
        "version": "1",
        "attribution": attribution or f"rendered by asv-nav from {raster.name}",
        "description": description,
    }
