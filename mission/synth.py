"""``asv mission synth``: a procedural lake as a multi-date Sentinel-2-like L2A stack.

Source: the Sentinel-2 Level-2A product definition (ESA Sentinel-2 Products
Specification Document: bands, SCL classes, the processing baseline 04.00 offset of
-1000); the procedural lake is this project's test input for Huang, Dugmag, Barfoot,
Shkurti, "Stochastic Planning for ASV Navigation Using Satellite Images" (ICRA 2023)'s
pipeline.

    asv mission synth --seed S -o DIR [--size PX] [--dates N]

The lake lives on a UTM grid (EPSG:32632, 10 m pixels, origin near E 500000,
N 5200000). Its shape comes from a height field: two noise-warped basins
(smoothed seeded noise, thresholded), shallow bays on the main basin's shore, an
island, and a narrow strait (2-4 px wide) joining the basins whose floor sits
exactly at the mean water level. Each date has its own water level (two thirds of
the dates above the strait floor, the rest below), so the strait is open on some
dates and closed on others (stochastic water, p ~ 0.67), and the bays grow and
shrink. Twelve dates by default: one misclassified date in open water then still
leaves p = 11/12 > 0.9 (deterministic water).

Written to ``DIR``:

- ``S2_<YYYYMMDD>/T32TMT_<YYYYMMDD>_B03_10m.tif`` and ``..._B08_10m.tif``:
  uint16 DN = reflectance * 10000 + 1000 (processing baseline >= 04.00; tags
  ``BOA_ADD_OFFSET=-1000`` and ``PROCESSING_BASELINE=05.10``).
- ``S2_<YYYYMMDD>/T32TMT_<YYYYMMDD>_SCL_20m.tif``: uint8 scene classification at
  20 m (own transform): 3 cloud shadow, 4 vegetation, 5 bare soil, 6 water,
  8/9 cloud medium/high probability, 10 thin cirrus.
- ``truth_prob.tif``: float32, band 1 = fraction of dates a pixel is water
  (before clouds), band 2 = number of dates (the water-probability format).
- ``targets.geojson``: ``n_targets`` (5) WGS84 points T1, T2, .. in always-water >= 5 px from
  the shore; ``start.json``: {"lat", "lon"} of an always-water pixel near the shore.

Reflectance model: water green 0.04-0.08 / NIR 0.01-0.03 (turbid water higher),
land green 0.06-0.12 / NIR 0.25-0.40, linear mixing at the shore, a per-date
gain in [0.8, 1.25], a thin smooth haze the SCL does not flag, bright clouds
(with semi-transparent edges) and dark shadows covering 5-25 % of each date.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rasterio
from rasterio.transform import Affine, from_origin, xy
from rasterio.warp import transform as warp_transform
from scipy import ndimage
from tqdm import tqdm

from mission.inputs import InputError, check_output_dir

CRS = "EPSG:32632"
TILE = "T32TMT"
BOA_ADD_OFFSET = -1000
PROCESSING_BASELINE = "05.10"
ORIGIN_E = 500000.0
ORIGIN_N = 5200000.0

# ESA L2A scene classification classes.
SCL_NODATA = 0
SCL_SHADOW = 3
SCL_VEGETATION = 4
SCL_BARE = 5
SCL_WATER = 6
SCL_CLOUD_MED = 8
SCL_CLOUD_HIGH = 9
SCL_CIRRUS = 10
SCL_SNOW = 11
SCL_CLOUD_CLASSES = (SCL_CLOUD_MED, SCL_CLOUD_HIGH, SCL_CIRRUS)

VEIL_PX = 3.0
"""e-folding width (cells) of the semi-transparent veil around each cloud."""

OPEN_FRACTION = 2.0 / 3.0
"""Fraction of the dates whose water level opens the strait (truth p ~ 0.67: stochastic water)."""


@dataclass
class SynthLake:
    out_dir: Path
    scene_dirs: list[Path]
    dates: list[str]
    truth: np.ndarray  # float32 (H, W): fraction of dates water
    transform: Affine
    crs: str
    strait_pixels: np.ndarray  # int (N, 2): (row, col) of the strait channel
    island_mask: np.ndarray  # bool (H, W): always-land island inside the lake
    targets: list[tuple[str, float, float]]  # (name, lat, lon)
    start: tuple[float, float]  # (lat, lon)
    water_by_date: np.ndarray = field(repr=False, default=None)  # bool (D, H, W)
    levels: list[float] = field(default_factory=list)
    cloud_fraction: list[float] = field(default_factory=list)  # SCL 8/9/10 share


def _noise(rng: np.random.Generator, shape: tuple[int, int], sigma: float) -> np.ndarray:
    """Seeded smooth noise, zero mean, unit standard deviation."""
    n = ndimage.gaussian_filter(rng.standard_normal(shape), sigma, mode="wrap")
    return (n - n.mean()) / (n.std() + 1e-12)


def _unit(n: np.ndarray) -> np.ndarray:
    lo, hi = float(n.min()), float(n.max())
    return (n - lo) / (hi - lo + 1e-12)


def _block_mean(a: np.ndarray) -> np.ndarray:
    h, w = a.shape
    return a.reshape(h // 2, 2, w // 2, 2).mean(axis=(1, 3))


def _height_field(rng: np.random.Generator, n: int):
    """Height above the mean water level (water where height < level)."""
    rows, cols = np.mgrid[0:n, 0:n].astype(float)
    big = np.clip(_noise(rng, (n, n), n / 15.0), -2.0, 2.0)
    fine = np.clip(_noise(rng, (n, n), n / 60.0), -2.5, 2.5)

    rc = n * (0.5 + rng.uniform(-0.04, 0.04))
    ca, ra = n * 0.30, n * rng.uniform(0.19, 0.21)  # main basin
    cb, rb = n * 0.76, n * rng.uniform(0.12, 0.14)  # second basin
    rb_row = rc + n * rng.uniform(-0.03, 0.03)

    da = np.hypot(rows - rc, cols - ca)
    db = np.hypot(rows - rb_row, cols - cb)
    h = np.minimum(da / ra - 1.0, db / rb - 1.0) + 0.10 * big + 0.03 * fine

    # Shallow bays: gentle bowls centred on the main basin's shore, away from the strait.
    for ang in rng.uniform(0.35, 1.65, size=2) * np.pi + rng.uniform(-0.1, 0.1):
        br, bc = rc + ra * np.sin(ang), ca + ra * np.cos(ang)
        rbay = ra * rng.uniform(0.25, 0.35)
        dbay = np.hypot(rows - br, cols - bc) / rbay
        h = np.minimum(h, -0.06 + 0.14 * dbay**2 + 0.01 * fine)

    # Land wall between the basins so only the strait joins them.
    gap_l, gap_r = ca + ra, cb - rb
    cg, wg = 0.5 * (gap_l + gap_r), max(0.3 * (gap_r - gap_l), 2.0)
    h = np.maximum(h, 0.9 * np.exp(-(((cols - cg) / wg) ** 2)) - 0.3)

    # Strait: a straight channel from basin centre to basin centre, floor at level 0.
    width = int(rng.integers(2, 5))
    r0 = int(round(rc)) - width // 2
    ch = np.zeros((n, n), bool)
    ch[r0 : r0 + width, int(ca) : int(cb) + 1] = True
    before = h.copy()
    h = np.where(ch, np.minimum(h, 0.0), h)

    # Island inside the main basin, north-west of its centre (clear of the strait).
    ir, ic = rc - 0.38 * ra, ca - 0.12 * ra
    rad = 0.25 * ra
    dil = np.hypot(rows - ir, cols - ic) / rad
    island_h = 0.6 * (1.0 - dil**2) + 0.02 * fine
    h = np.maximum(h, island_h)
    return h.astype(np.float64), ch, before, island_h


def _dates(rng: np.random.Generator, n_dates: int) -> list[str]:
    day = dt.date(2023, 5, 1) + dt.timedelta(days=int(rng.integers(0, 10)))
    out = []
    for _ in range(n_dates):
        out.append(day.strftime("%Y%m%d"))
        day += dt.timedelta(days=int(rng.integers(10, 25)))
    return out


def _levels(rng: np.random.Generator, n_dates: int) -> np.ndarray:
    """Per-date water level: above the strait floor (open) on about two thirds of the dates."""
    n_open = min(n_dates - 1, max(1, round(OPEN_FRACTION * n_dates)))
    signs = np.array([1.0 if i < n_open else -1.0 for i in range(n_dates)])
    return rng.permutation(signs) * rng.uniform(0.02, 0.07, size=n_dates)


def _write(path: Path, arr: np.ndarray, transform: Affine, tags: dict | None = None) -> None:
    arr = arr if arr.ndim == 3 else arr[None]
    profile = {
        "driver": "GTiff",
        "width": arr.shape[2],
        "height": arr.shape[1],
        "count": arr.shape[0],
        "dtype": arr.dtype.name,
        "crs": CRS,
        "transform": transform,
        "compress": "deflate",
    }
    with rasterio.open(path, "w", **profile) as ds:
        ds.write(arr)
        if tags:
            ds.update_tags(**tags)


def _to_dn(refl: np.ndarray) -> np.ndarray:
    return np.clip(np.round(refl * 10000.0 - BOA_ADD_OFFSET), 1, 65535).astype(np.uint16)


def _pix_to_lonlat(transform: Affine, rc: np.ndarray) -> tuple[list[float], list[float]]:
    xs, ys = xy(transform, rc[:, 0].tolist(), rc[:, 1].tolist(), offset="center")
    lon, lat = warp_transform(CRS, "EPSG:4326", xs, ys)
    return list(lon), list(lat)


def _pick_targets(truth: np.ndarray, k: int = 5) -> np.ndarray:
    """Farthest-point sampling over always-water pixels >= 6 px from the shore."""
    dist = ndimage.distance_transform_edt(truth > 0.9)
    cand = np.argwhere(dist >= 6.0)
    if len(cand) < k:
        raise RuntimeError("lake too small for targets")
    chosen = [cand[int(np.argmax(dist[cand[:, 0], cand[:, 1]]))]]
    dmin = np.full(len(cand), np.inf)
    while len(chosen) < k:
        dmin = np.minimum(dmin, np.hypot(*(cand - chosen[-1]).T))
        chosen.append(cand[int(np.argmax(dmin))])
    return np.array(chosen)


def _pick_start(truth: np.ndarray) -> np.ndarray:
    """Southernmost always-water pixel 2-3 px from the shore (a launch point)."""
    dist = ndimage.distance_transform_edt(truth > 0.9)
    cand = np.argwhere((dist >= 2.0) & (dist <= 3.0) & (truth >= 1.0))
    if len(cand) == 0:
        cand = np.argwhere(truth > 0.9)
    return cand[int(np.lexsort((cand[:, 1], -cand[:, 0]))[0])]


SYNTH_FLAGS = {"out_dir": "-o", "seed": "--seed", "size_px": "--size", "n_dates": "--dates"}
"""The ``asv mission synth`` option of each :func:`synth_lake` argument (in its messages)."""


def _refusal(name: str, value: object, what: str) -> InputError:
    """InputError ``"<option> <value>: <what>"`` for :func:`synth_lake` argument ``name``."""
    return InputError(f"{SYNTH_FLAGS.get(name, name)} {value!r}: {what}")


def _is_int(value: object) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


def _is_number(value: object) -> bool:
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool)


def check_synth_args(
    out_dir: str | Path,
    seed: int,
    size_px: int,
    n_dates: int,
    res_m: float = 10.0,
    n_targets: int = 5,
) -> Path:
    """The output folder as a Path once every :func:`synth_lake` argument is valid; else
    InputError (a ValueError) naming the first bad one by its command-line option.

    ``seed`` an integer >= 0 (numpy's seeds), ``size_px`` even and >= 120, ``n_dates`` >= 2
    (the strait needs an open and a closed date), ``n_targets`` >= 1, ``res_m`` finite > 0,
    and ``out_dir`` a folder that exists or can be created.
    """
    if not (_is_int(seed) and seed >= 0):
        raise _refusal("seed", seed, "must be an integer >= 0")
    if not (_is_int(size_px) and size_px >= 120 and size_px % 2 == 0):
        raise _refusal("size_px", size_px, "must be an even number of pixels >= 120")
    if not (_is_int(n_dates) and n_dates >= 2):
        raise _refusal(
            "n_dates", n_dates, "must be >= 2 (the strait needs an open and a closed date)"
        )
    if not (_is_int(n_targets) and n_targets >= 1):
        raise _refusal("n_targets", n_targets, "must be >= 1")
    if not (_is_number(res_m) and 0 < res_m < math.inf):
        raise _refusal("res_m", res_m, "must be a finite number of metres > 0")
    return check_output_dir(out_dir, SYNTH_FLAGS["out_dir"])


def synth_lake(
    out_dir: str | Path,
    seed: int = 0,
    size_px: int = 300,
    n_dates: int = 12,
    res_m: float = 10.0,
    n_targets: int = 5,
) -> SynthLake:
    """Write a procedural lake's S2-like L2A stack and truth to ``out_dir``.

    Every argument is checked (:func:`check_synth_args`) before the folder is created.
    """
    out = check_synth_args(out_dir, seed, size_px, n_dates, res_m, n_targets)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    n = size_px
    transform = from_origin(ORIGIN_E, ORIGIN_N + n * res_m, res_m, res_m)
    transform20 = from_origin(ORIGIN_E, ORIGIN_N + n * res_m, 2 * res_m, 2 * res_m)

    h, channel, before, island_h = _height_field(rng, n)
    dates = _dates(rng, n_dates)
    levels = _levels(rng, n_dates)
    grad = np.hypot(*np.gradient(h)) + 1e-6

    # Static surface properties.
    turbid = _unit(_noise(rng, (n, n), n / 12.0))
    water_g = 0.04 + 0.04 * turbid
    water_n = 0.01 + 0.02 * turbid**1.5
    bare = _noise(rng, (n, n), n / 20.0) > 0.9
    veg = _unit(_noise(rng, (n, n), n / 25.0))
    land_g = np.where(bare, 0.10 + 0.02 * veg, 0.06 + 0.03 * veg)
    land_n = np.where(bare, 0.25 + 0.03 * veg, 0.30 + 0.10 * veg)

    water = np.zeros((n_dates, n, n), bool)
    cloud_fracs: list[float] = []
    scene_dirs: list[Path] = []
    for t in tqdm(range(n_dates), desc="synth lake", unit="date", file=sys.stderr):
        date, lev = dates[t], float(levels[t])
        water[t] = h < lev
        frac = np.clip((lev - h) / grad + 0.5, 0.0, 1.0)
        # The strait is a dredged channel with steep banks: its pixels are pure.
        frac = np.where(channel, (h < lev).astype(float), frac)
        gain = rng.uniform(0.8, 1.25)
        g = gain * (frac * water_g + (1 - frac) * land_g)
        nir = gain * (frac * water_n + (1 - frac) * land_n)

        haze = rng.uniform(0.005, 0.03) * _unit(_noise(rng, (n, n), n / 6.0))
        g, nir = g + haze, nir + 0.5 * haze

        # Clouds: smooth blobs, threshold at the quantile giving the drawn fraction.
        cf = _noise(rng, (n, n), n / rng.uniform(9.0, 14.0))
        thr = float(np.quantile(cf, 1.0 - rng.uniform(0.06, 0.12)))
        # Opacity 0.3 at the cloud edge rising to 1 inside; outside, a thin veil that fades
        # over VEIL_PX cells whatever the lake's size (the SCL does not flag it).
        inside = cf > thr
        veil = 0.3 * np.exp(-ndimage.distance_transform_edt(~inside) / VEIL_PX)
        alpha = np.where(inside, np.clip(cf - thr + 0.3, 0.0, 1.0), veil)
        cloud_b = rng.uniform(0.35, 0.6)
        g = (1 - alpha) * g + alpha * cloud_b
        nir = (1 - alpha) * nir + alpha * (cloud_b + 0.03)

        # Shadows: the cloud field shifted away from the sun, minus the cloud itself.
        s = int(n * rng.uniform(0.03, 0.06))
        shifted = np.full((n, n), -10.0)
        shifted[s:, : n - s] = cf[: n - s, s:]
        shade = np.clip((shifted - thr + 0.2) / 0.6, 0.0, 1.0) * (1 - alpha)
        dark = 1.0 - 0.65 * shade
        g, nir = g * dark, nir * dark

        # SCL at 20 m (it misses the haze and the thin cloud veils).
        cf20, sh20 = _block_mean(cf), _block_mean(shifted)
        frac20, bare20 = _block_mean(frac), _block_mean(bare.astype(float))
        scl = np.where(bare20 >= 0.5, SCL_BARE, SCL_VEGETATION).astype(np.uint8)
        scl[frac20 >= 0.5] = SCL_WATER
        is_cloud = cf20 > thr
        scl[(sh20 > thr) & ~is_cloud] = SCL_SHADOW
        if is_cloud.any():
            q1, q2 = np.quantile(cf20[is_cloud], [0.2, 0.6])
            scl[is_cloud] = SCL_CLOUD_MED
            scl[is_cloud & (cf20 <= q1)] = SCL_CIRRUS
            scl[is_cloud & (cf20 > q2)] = SCL_CLOUD_HIGH
        cloud_fracs.append(float(np.isin(scl, SCL_CLOUD_CLASSES).mean()))

        sd = out / f"S2_{date}"
        sd.mkdir(exist_ok=True)
        tags = {"BOA_ADD_OFFSET": str(BOA_ADD_OFFSET), "PROCESSING_BASELINE": PROCESSING_BASELINE}
        stem = f"{TILE}_{date}"
        _write(sd / f"{stem}_B03_10m.tif", _to_dn(g), transform, tags)
        _write(sd / f"{stem}_B08_10m.tif", _to_dn(nir), transform, tags)
        _write(sd / f"{stem}_SCL_20m.tif", scl, transform20, {"PROCESSING_BASELINE": "05.10"})
        scene_dirs.append(sd)

    truth = water.mean(axis=0).astype(np.float32)
    count = np.full((n, n), float(n_dates), np.float32)
    _write(out / "truth_prob.tif", np.stack([truth, count]), transform)

    strait = channel & (before > levels.max() + 0.01)
    strait_pixels = np.argwhere(strait)
    island_mask = ndimage.binary_fill_holes(island_h > levels.max()) & (truth == 0)

    tpix = _pick_targets(truth, n_targets)
    lon, lat = _pix_to_lonlat(transform, tpix)
    targets = [(f"T{i + 1}", float(lat[i]), float(lon[i])) for i in range(len(tpix))]
    features = [
        {
            "type": "Feature",
            "geometry": {"type": "Point", "coordinates": [lo, la]},
            "properties": {"name": name},
        }
        for name, la, lo in targets
    ]
    (out / "targets.geojson").write_text(
        json.dumps({"type": "FeatureCollection", "features": features}, indent=2) + "\n"
    )
    slon, slat = _pix_to_lonlat(transform, _pick_start(truth)[None])
    start = (float(slat[0]), float(slon[0]))
    (out / "start.json").write_text(json.dumps({"lat": start[0], "lon": start[1]}) + "\n")

    return SynthLake(
        out_dir=out,
        scene_dirs=scene_dirs,
        dates=dates,
        truth=truth,
        transform=transform,
        crs=CRS,
        strait_pixels=strait_pixels,
        island_mask=island_mask,
        targets=targets,
        start=start,
        water_by_date=water,
        levels=[float(v) for v in levels],
        cloud_fraction=cloud_fracs,
    )


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="asv mission synth", description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("-o", "--out", required=True, help="output directory")
    p.add_argument("--size", type=int, default=300, help="grid size in 10 m pixels (even)")
    p.add_argument("--dates", type=int, default=12, help="number of dates")
    a = p.parse_args(argv)
    try:
        check_synth_args(a.out, a.seed, a.size, a.dates)
    except InputError as exc:
        print(f"asv mission synth: refused: {exc}", file=sys.stderr)
        return 2
    lake = synth_lake(a.out, seed=a.seed, size_px=a.size, n_dates=a.dates)
    print(
        f"synth: {len(lake.dates)} dates {lake.dates[0]}..{lake.dates[-1]}, "
        f"{a.size}x{a.size} px, water {float((lake.truth > 0.5).mean()):.1%}, "
        f"strait {len(lake.strait_pixels)} px, {len(lake.targets)} targets -> {lake.out_dir}",
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
