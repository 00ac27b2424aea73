"""Water probability from Sentinel-2 L2A scenes (paper Sec. "Estimating Stochastic Graphs From
Satellite Imagery").

Source: Huang, Dugmag, Barfoot, Shkurti, "Stochastic Planning for ASV Navigation Using
Satellite Images" (ICRA 2023), Sec. "Estimating Stochastic Graphs From Satellite
Imagery"; NDWI after McFeeters, Int. J. Remote Sensing 17(7), 1996.

A scene is loaded either from a folder of loose band files (``*_B03_10m.*``, ``*_B08_10m.*``,
``*_SCL_20m.*``, searched recursively so a ``.SAFE`` product works as-is) or from one multi-band
GeoTIFF (band descriptions ``B03``, ``B08``, ``SCL``, or three bands in that order). DN are turned
into reflectance with ``(DN + BOA_ADD_OFFSET) / 10000``; SCL is resampled to the 10 m grid by
nearest neighbour and clouds, shadows, saturated/defective and no-data pixels are masked.

Each scene is classified with a two-component Gaussian mixture over NDWI (the component with the
higher mean is water), and a stack of scenes on one grid gives, per pixel, the fraction of valid
observations that were water. The output (DESIGN "Files") is a GeoTIFF: band 1 float32 water
probability in [0, 1], band 2 the number of valid observations, projected CRS, 10 m cells.
"""

from __future__ import annotations

import argparse
import datetime as dt
import re
import sys
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import rasterio
from affine import Affine
from rasterio.crs import CRS
from rasterio.errors import RasterioError
from rasterio.warp import Resampling, reproject
from scipy import ndimage
from tqdm import tqdm

from common.fileio import atomic_target
from mission.inputs import InputError, check_output_file

# SCL classes masked out: 0 no data, 1 saturated/defective, 3 cloud shadow, 8/9 cloud medium/high
# probability, 10 thin cirrus, 11 snow/ice.
MASKED_SCL = (0, 1, 3, 8, 9, 10, 11)
# Cloud and shadow masks grow by this many 10 m cells: the SCL misses the thin veil at a
# cloud's edge, whose pixels would otherwise count as land (a common buffering step).
CLOUD_SCL = (3, 8, 9, 10)
CLOUD_BUFFER_PX = 3
RASTER_SUFFIXES = (".tif", ".tiff", ".jp2")
# MTD_MSIL2A.xml band_id of each band (0 = B01 ... 7 = B08).
MTD_BAND_ID = {"B03": "2", "B08": "7"}
MAX_FIT_PIXELS = 200_000
MIN_VALID_PIXELS = 100
MIN_VALID_FRACTION = 0.01
RANDOM_STATE = 0


class SatelliteError(ValueError):
    """Input imagery that cannot be turned into a water probability map."""


@dataclass
class Scene:
    """One acquisition on its 10 m grid; ``green``/``nir`` are float32 reflectance."""

    date: str  # "YYYY-MM-DD", or "" when unknown
    green: np.ndarray
    nir: np.ndarray
    valid: np.ndarray  # bool, True = usable observation
    transform: Affine
    crs: CRS
    name: str = ""
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int]:
        return self.green.shape


# --------------------------------------------------------------------------------------------
# Loading


_DATE_RE = re.compile(r"(?<!\d)(\d{4})(\d{2})(\d{2})(?!\d)")


def _date_from_names(*names: str) -> str:
    for name in names:
        for y, m, d in _DATE_RE.findall(name):
            try:
                return dt.date(int(y), int(m), int(d)).isoformat()
            except ValueError:
                continue
    return ""


def _float_tag(tags: dict[str, str], key: str) -> float | None:
    for k, v in tags.items():
        if k.upper() == key:
            try:
                return float(v)
            except ValueError as e:
                raise SatelliteError(f"tag {key}={v!r} is not a number") from e
    return None


def _read_mtd(root: Path) -> tuple[dict[str, float], float | None]:
    """BOA_ADD_OFFSET per band_id and PROCESSING_BASELINE from a SAFE's MTD_MSIL2A.xml."""
    found = sorted(root.rglob("MTD_MSIL2A.xml"))
    if not found:
        return {}, None
    try:
        tree = ET.parse(found[0])
    except ET.ParseError as e:
        raise SatelliteError(f"{found[0]}: malformed XML: {e}") from e
    offsets: dict[str, float] = {}
    baseline = None
    for el in tree.iter():
        tag = el.tag.rsplit("}", 1)[-1]
        text = (el.text or "").strip()
        try:
            if tag == "BOA_ADD_OFFSET" and "band_id" in el.attrib:
                offsets[el.attrib["band_id"]] = float(text)
            elif tag == "PROCESSING_BASELINE" and baseline is None:
                baseline = float(text)
        except ValueError as e:
            raise SatelliteError(f"{found[0]}: {tag}={text!r} is not a number") from e
    return offsets, baseline


def _offset(
    band: str,
    band_tags: dict[str, str],
    ds_tags: dict[str, str],
    mtd_offsets: dict[str, float],
    mtd_baseline: float | None,
) -> float:
    for tags in (band_tags, ds_tags):
        v = _float_tag(tags, "BOA_ADD_OFFSET")
        if v is not None:
            return v
    if MTD_BAND_ID[band] in mtd_offsets:
        return mtd_offsets[MTD_BAND_ID[band]]
    baseline = _float_tag(band_tags, "PROCESSING_BASELINE")
    if baseline is None:
        baseline = _float_tag(ds_tags, "PROCESSING_BASELINE")
    if baseline is None:
        baseline = mtd_baseline
    return -1000.0 if baseline is not None and baseline >= 4.0 else 0.0


def _check_crs(crs: CRS | None, where: str) -> CRS:
    if crs is None:
        raise SatelliteError(f"{where}: no CRS (a projected CRS such as UTM is required)")
    if not crs.is_projected:
        raise SatelliteError(f"{where}: CRS {crs} is not projected (UTM required)")
    return crs


def _make_scene(
    g_dn: np.ndarray,
    n_dn: np.ndarray,
    scl: np.ndarray,
    g_off: float,
    n_off: float,
    transform: Affine,
    crs: CRS,
    date: str,
    name: str,
) -> Scene:
    cloudy = np.isin(scl, CLOUD_SCL)
    if CLOUD_BUFFER_PX and cloudy.any():
        cloudy = ndimage.binary_dilation(cloudy, np.ones((3, 3), bool), CLOUD_BUFFER_PX)
    valid = (g_dn != 0) & (n_dn != 0) & ~np.isin(scl, MASKED_SCL) & ~cloudy
    green = ((g_dn.astype(np.float32) + np.float32(g_off)) / np.float32(10000)).astype(np.float32)
    nir = ((n_dn.astype(np.float32) + np.float32(n_off)) / np.float32(10000)).astype(np.float32)
    valid &= np.isfinite(green) & np.isfinite(nir)
    meta = {"boa_add_offset": {"B03": g_off, "B08": n_off}}
    return Scene(date, green, nir, valid, transform, crs, name=name, meta=meta)


def _find_one(root: Path, pattern: str) -> Path:
    hits = sorted(
        p for p in root.rglob(pattern) if p.is_file() and p.suffix.lower() in RASTER_SUFFIXES
    )
    if not hits:
        raise SatelliteError(f"{root}: no file matching {pattern} ({'/'.join(RASTER_SUFFIXES)})")
    if len(hits) > 1:
        raise SatelliteError(
            f"{root}: {len(hits)} files match {pattern} ({hits[0].name}, {hits[1].name}, ...); "
            "give one scene per folder"
        )
    return hits[0]


def _load_folder(root: Path) -> Scene:
    p_g = _find_one(root, "*_B03_10m.*")
    p_n = _find_one(root, "*_B08_10m.*")
    p_s = _find_one(root, "*_SCL_20m.*")
    mtd_offsets, mtd_baseline = _read_mtd(root)
    with rasterio.open(p_g) as g, rasterio.open(p_n) as n:
        crs = _check_crs(g.crs, str(p_g))
        if n.crs != g.crs or n.shape != g.shape or not n.transform.almost_equals(g.transform):
            raise SatelliteError(f"{p_n}: B08 is not on the B03 grid ({p_g.name})")
        g_dn = g.read(1)
        n_dn = n.read(1)
        g_off = _offset("B03", g.tags(1), g.tags(), mtd_offsets, mtd_baseline)
        n_off = _offset("B08", n.tags(1), n.tags(), mtd_offsets, mtd_baseline)
        transform, shape = g.transform, g.shape
    with rasterio.open(p_s) as s:
        s_crs = _check_crs(s.crs, str(p_s))
        scl = np.zeros(shape, dtype=np.uint8)
        reproject(
            source=s.read(1),
            destination=scl,
            src_transform=s.transform,
            src_crs=s_crs,
            dst_transform=transform,
            dst_crs=crs,
            src_nodata=0,
            dst_nodata=0,
            resampling=Resampling.nearest,
        )
    date = _date_from_names(p_g.name, root.name, *(q.name for q in p_g.parents))
    return _make_scene(g_dn, n_dn, scl, g_off, n_off, transform, crs, date, str(root))


def _load_multiband(path: Path) -> Scene:
    with rasterio.open(path) as ds:
        crs = _check_crs(ds.crs, str(path))
        names = [(d or "").strip().upper() for d in ds.descriptions]
        if all(b in names for b in ("B03", "B08", "SCL")):
            idx = {b: names.index(b) + 1 for b in ("B03", "B08", "SCL")}
        elif ds.count == 3:
            idx = {"B03": 1, "B08": 2, "SCL": 3}
        else:
            raise SatelliteError(
                f"{path}: need bands described B03, B08, SCL (or exactly 3 bands in that order); "
                f"found {ds.count} band(s) {names}"
            )
        g_dn = ds.read(idx["B03"])
        n_dn = ds.read(idx["B08"])
        scl = ds.read(idx["SCL"])
        tags = ds.tags()
        g_off = _offset("B03", ds.tags(idx["B03"]), tags, {}, None)
        n_off = _offset("B08", ds.tags(idx["B08"]), tags, {}, None)
        transform = ds.transform
    date = _date_from_names(path.name)
    return _make_scene(g_dn, n_dn, scl, g_off, n_off, transform, crs, date, str(path))


def load_scene(path: str | Path) -> Scene:
    """Load a scene from a band folder (or SAFE product) or from a multi-band GeoTIFF."""
    p = Path(path)
    if not p.exists():
        raise SatelliteError(f"{p}: no such file or folder")
    try:
        return _load_folder(p) if p.is_dir() else _load_multiband(p)
    except RasterioError as e:
        raise SatelliteError(f"{p}: cannot read raster: {e}") from e


# --------------------------------------------------------------------------------------------
# Classification


def water_mask(scene: Scene) -> tuple[np.ndarray, dict[str, Any]]:
    """Water pixels of one scene by a 2-component GMM on NDWI; invalid pixels are False."""
    from sklearn.mixture import GaussianMixture

    g = scene.green.astype(np.float64)
    n = scene.nir.astype(np.float64)
    denom = g + n
    ok = scene.valid & np.isfinite(denom) & (np.abs(denom) > 1e-9)
    n_ok = int(ok.sum())
    need = max(MIN_VALID_PIXELS, int(np.ceil(MIN_VALID_FRACTION * ok.size)))
    if n_ok < need:
        raise SatelliteError(
            f"scene {scene.name or scene.date}: only {n_ok} valid pixel(s) of {ok.size} "
            f"(need >= {need}); too cloudy or empty"
        )
    ndwi = ((g[ok] - n[ok]) / denom[ok]).reshape(-1, 1)
    if float(ndwi.max() - ndwi.min()) < 1e-6:
        raise SatelliteError(
            f"scene {scene.name or scene.date}: NDWI is constant ({float(ndwi[0, 0]):.4f}); "
            "cannot separate water from land"
        )
    rng = np.random.default_rng(RANDOM_STATE)
    fit = ndwi if len(ndwi) <= MAX_FIT_PIXELS else ndwi[rng.choice(len(ndwi), MAX_FIT_PIXELS)]
    gmm = GaussianMixture(n_components=2, random_state=RANDOM_STATE).fit(fit)
    means = gmm.means_.ravel()
    w = int(np.argmax(means))
    post = gmm.predict_proba(ndwi)[:, w]
    mask = np.zeros(ok.shape, dtype=bool)
    mask[ok] = post > 0.5
    info = {
        "n_valid": n_ok,
        "n_water": int(mask.sum()),
        "water_fraction": float(mask.sum() / n_ok),
        "means": [float(means[w]), float(means[1 - w])],  # [water, land]
        "weights": [float(gmm.weights_[w]), float(gmm.weights_[1 - w])],
        "stds": [float(np.sqrt(gmm.covariances_.ravel()[i])) for i in (w, 1 - w)],
    }
    return mask, info


# --------------------------------------------------------------------------------------------
# Stack


def _parse_date(s: str | dt.date | None, what: str) -> dt.date | None:
    if s is None or isinstance(s, dt.date):
        return s
    try:
        return dt.date.fromisoformat(s)
    except ValueError as e:
        raise SatelliteError(f"{what} date {s!r} is not YYYY-MM-DD") from e


def water_probability(
    scenes: Iterable[Scene | str | Path],
    date_from: str | dt.date | None = None,
    date_to: str | dt.date | None = None,
) -> tuple[np.ndarray, np.ndarray, Affine, CRS]:
    """Per-pixel fraction of valid observations that are water, over scenes on one grid.

    Items may be :class:`Scene` objects or paths (loaded one at a time). Scenes outside
    ``[date_from, date_to]`` are skipped; a scene that cannot be classified (too cloudy) is
    skipped with a warning on stderr. Returns (prob float32, n_valid uint16, transform, crs).
    """
    d0 = _parse_date(date_from, "--from")
    d1 = _parse_date(date_to, "--to")
    if d0 and d1 and d0 > d1:
        raise SatelliteError(f"empty date range: {d0} is after {d1}")
    items = list(scenes)
    if not items:
        raise SatelliteError("no scenes given")
    ref: Scene | None = None
    water = n_valid = None
    used = 0
    skipped: list[str] = []
    for item in tqdm(items, desc="scenes", unit="scene", file=sys.stderr):
        sc = item if isinstance(item, Scene) else load_scene(item)
        label = sc.name or sc.date or "<scene>"
        if d0 or d1:
            if not sc.date:
                raise SatelliteError(f"{label}: no date in the file name; cannot apply the range")
            d = dt.date.fromisoformat(sc.date)
            if (d0 and d < d0) or (d1 and d > d1):
                continue
        if ref is None:
            ref = sc
            water = np.zeros(sc.shape, dtype=np.int64)
            n_valid = np.zeros(sc.shape, dtype=np.int64)
        elif (
            sc.crs != ref.crs
            or sc.shape != ref.shape
            or not sc.transform.almost_equals(ref.transform)
        ):
            raise SatelliteError(
                f"grids cannot be aligned: {label} (crs {sc.crs}, shape {sc.shape}, "
                f"transform {tuple(sc.transform)[:6]}) differs from {ref.name or ref.date} "
                f"(crs {ref.crs}, shape {ref.shape}, transform {tuple(ref.transform)[:6]})"
            )
        try:
            mask, _ = water_mask(sc)
        except SatelliteError as e:
            skipped.append(str(e))
            print(f"warning: skipped: {e}", file=sys.stderr)
            continue
        valid = sc.valid & np.isfinite(sc.green) & np.isfinite(sc.nir)
        water += mask
        n_valid += valid
        used += 1
    if ref is None:
        raise SatelliteError(f"no scene in the date range {d0 or '...'} to {d1 or '...'}")
    assert water is not None and n_valid is not None
    if used == 0 or not n_valid.any():
        detail = "; ".join(skipped) if skipped else "no valid pixel in any scene"
        raise SatelliteError(f"no valid observation in the stack (all cloud?): {detail}")
    with np.errstate(invalid="ignore", divide="ignore"):
        prob = np.where(n_valid > 0, water / np.maximum(n_valid, 1), 0.0).astype(np.float32)
    counts = np.minimum(n_valid, np.iinfo(np.uint16).max).astype(np.uint16)
    return prob, counts, ref.transform, ref.crs


# --------------------------------------------------------------------------------------------
# Output


def write_probability(
    path: str | Path,
    prob: np.ndarray,
    n_valid: np.ndarray,
    transform: Affine,
    crs: CRS | None,
) -> Path:
    """Write the 2-band probability GeoTIFF atomically (temp file in the folder, os.replace)."""
    p = Path(path)
    _check_crs(crs, f"{p}: refusing to write")
    prob = np.asarray(prob)
    n_valid = np.asarray(n_valid)
    if prob.ndim != 2 or prob.shape != n_valid.shape:
        raise SatelliteError(f"prob {prob.shape} and n_valid {n_valid.shape} must be equal 2-D")
    if not np.all(np.isfinite(prob)) or prob.min() < 0 or prob.max() > 1:
        raise SatelliteError("probability must be finite and within [0, 1]")
    profile = {
        "driver": "GTiff",
        "width": prob.shape[1],
        "height": prob.shape[0],
        "count": 2,
        "dtype": "float32",
        "crs": crs,
        "transform": transform,
        "compress": "deflate",
    }
    with atomic_target(p, suffix=".tmp.tif") as tmp, rasterio.open(tmp, "w", **profile) as ds:
        ds.write(prob.astype(np.float32), 1)
        ds.write(n_valid.astype(np.float32), 2)
        ds.set_band_description(1, "water_probability")
        ds.set_band_description(2, "n_valid")
    return p


# --------------------------------------------------------------------------------------------
# CLI


def main(argv: Sequence[str] | None = None) -> int:
    """``asv mission water SCENES... [--from D --to D] -o prob.tif``; returns the exit code."""
    ap = argparse.ArgumentParser(
        prog="asv mission water",
        description="Water probability GeoTIFF from Sentinel-2 L2A scenes (one grid).",
    )
    ap.add_argument("scenes", nargs="+", help="band folders / SAFE products / multi-band GeoTIFFs")
    ap.add_argument("--from", dest="date_from", metavar="YYYY-MM-DD", help="first date kept")
    ap.add_argument("--to", dest="date_to", metavar="YYYY-MM-DD", help="last date kept")
    ap.add_argument("-o", "--output", required=True, help="output probability GeoTIFF")
    args = ap.parse_args(argv)
    try:
        check_output_file(args.output)
        prob, n_valid, transform, crs = water_probability(args.scenes, args.date_from, args.date_to)
        out = write_probability(args.output, prob, n_valid, transform, crs)
    except (SatelliteError, RasterioError, OSError, InputError) as e:
        print(f"asv mission water: error: {e}", file=sys.stderr)
        return 2
    seen = n_valid > 0
    print(
        f"wrote {out}: {prob.shape[1]}x{prob.shape[0]} cells, "
        f"{int(seen.sum())} observed, mean water probability "
        f"{float(prob[seen].mean()) if seen.any() else 0.0:.3f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
