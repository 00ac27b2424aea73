"""Stochastic mission graph from a water-probability raster (``asv mission build``).

Source: Huang, Dugmag, Barfoot, Shkurti, "Stochastic Planning for ASV Navigation Using
Satellite Images" (ICRA 2023), Sec. "Estimating Stochastic Graphs From Satellite
Imagery" (classes, pinch points, windy edges); grid paths by scikit-image's MCP
(Dijkstra).

    asv mission build prob.tif --targets T.geojson --start LAT,LON -o lake.graph.json
                      [--config build.toml] [--json]

The paper's Sec. "Estimating Stochastic Graphs From Satellite Imagery", as code:

1. **Classes** (:func:`classify`). Deterministic water ``p > p_deterministic`` (0.9),
   stochastic water ``p_water < p <= p_deterministic`` (0.5 .. 0.9). A morphological
   closing (disk of radius ``det_close_m``, 20 m) of deterministic water over stochastic
   cells mends thin lines of misclassified observations inside open water (the edge of a
   cloud the mask missed). A cell the closing adds is kept (:func:`_mended`) only
   (i) in open water: covered by a disk ``mend_min_width_m`` (100 m) across that lies
   wholly in the closed deterministic water, and (ii) where its connected region of added
   cells touches at most one deterministic body of ``min_body_m2`` or more: the closing
   never joins two bodies. So every stochastic connection between two bodies, however
   short, stays stochastic and becomes a pinch candidate (the paper's narrow shallow bar),
   and so does a short bar across a channel narrower than ``mend_min_width_m`` even where
   the bodies also meet by a deterministic way round (step 3 then keeps it if it is a
   shortcut). What still mends: holes and thin lines inside water at least
   ``mend_min_width_m`` wide that do not cut a body in two. A line that does cut open water
   into two bodies stays stochastic (a pinch, the safe side); the water pipeline's cloud
   buffer is what keeps such lines out of the raster. Straits longer than the disk are
   never closed. Deterministic bodies smaller than ``min_body_m2`` count as stochastic
   water (a lone reliable pixel in a marsh is not a place to plan through).
2. **Snapping** (:func:`snap_points`). The start and each target move to the nearest
   deterministic-water cell within ``max_snap_m`` (a warning says how far); farther is
   an error naming the point.
3. **Pinch points** (:func:`find_pinches`). Seeds every ``pinch_seed_spacing_m`` along
   the boundary of deterministic water that touches stochastic water. From each seed,
   Dijkstra through stochastic water (compiled, scipy csgraph, limited to
   ``pinch_max_length_m``) reaches other boundary cells; a pair is a *shortcut* when the
   route through deterministic water is ``pinch_min_ratio`` times longer and at least
   ``pinch_min_saving_m`` longer, or does not exist (two bodies otherwise disconnected).
   The boundary-only distance is an upper bound of the deterministic one, so most pairs
   are dismissed before the deterministic Dijkstra runs. DBSCAN (scikit-learn) over the
   candidates' endpoints (eps ``pinch_cluster_m``) keeps the shortest per cluster.
   ``p_block = 1 - min p`` along the path.
4. **Windy area**: deterministic water at least ``windy_distance_m`` (200 m) from the
   boundary of deterministic water (Euclidean distance transform).
5. **Paths** (:func:`_paths_from`). Between every pair of nodes (start, targets, pinch
   endpoints), grid shortest paths with scikit-image ``MCP_Geometric`` (one run per
   source, 8-connected) over deterministic water, cost 1 per metre beyond
   ``clearance_m`` from the boundary and ``shore_penalty`` inside it (so paths keep the
   clearance wherever the lake allows and only the access to a shore node enters it).
   A path that crosses the windy area becomes a **windy stochastic edge**
   (``p_block = windy_p_block``, default 0.1: the chance that waves make an exposed
   crossing unsafe on the day); the calm route around it (MCP with the windy area
   forbidden) stays a deterministic edge when it exists.
6. **Smoothing** (:func:`shortcut_smooth`): randomised shortcutting (seeded) with collision
   checks sampled every quarter cell: a deterministic path only cuts through cells that
   keep the clearance (or lie in the access zone at either end), a windy path likewise,
   a pinch path only through water no less likely than its own minimum.
7. **Pruning**: a stochastic edge that shortens no distance between start and targets
   (all stochastic edges open) is dropped, then pinch nodes left without a pinch, then
   deterministic edges dominated within ``dominance_tol`` by a route through other nodes.
   More than ``max_stochastic_edges`` stochastic edges keep the most useful ones (the
   exact AO* solver is exponential in their number), with a warning.

Every node and path is stored in ENU metres about the (snapped) start and as WGS84
lat/lon (``path_ll``); lengths are ENU polyline lengths in metres.

Errors are :class:`LakeGraphError` with the reason; nothing is written on an error.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np
from scipy import ndimage
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra, shortest_path

from common.config import ConfigError, load
from common.geo import Origin, geodetic_to_enu
from mission.graph import Edge, GraphError, MissionGraph, StochasticEdge
from mission.inputs import InputError, check_output_file, read_json
from mission.raster import ProbRaster, RasterError

EIGHT = np.ones((3, 3), bool)
_OFFSETS = ((0, 1), (1, -1), (1, 0), (1, 1))  # half of the 8-neighbourhood (undirected)


class LakeGraphError(ValueError):
    """A raster, target file or setting the graph builder refuses; the text says why."""


_DOMAINS: dict[tuple[str, str], Callable[[Any], bool]] = {
    ("p_deterministic", "a probability in [0, 1)"): lambda x: 0.0 <= x < 1.0,
    ("p_water", "a probability in [0, 1)"): lambda x: 0.0 <= x < 1.0,
    ("det_close_m", "a distance >= 0 m (0: no closing)"): lambda x: x >= 0.0,
    ("mend_min_width_m", "a width >= 0 m (0: mend anywhere)"): lambda x: x >= 0.0,
    ("min_body_m2", "an area >= 0 m2"): lambda x: x >= 0.0,
    ("max_snap_m", "a distance > 0 m"): lambda x: x > 0.0,
    ("clearance_m", "a distance >= 0 m"): lambda x: x >= 0.0,
    ("shore_penalty", "a factor >= 1"): lambda x: x >= 1.0,
    ("pinch_max_length_m", "a length > 0 m"): lambda x: x > 0.0,
    ("pinch_min_ratio", "a ratio >= 1"): lambda x: x >= 1.0,
    ("pinch_min_saving_m", "a length >= 0 m"): lambda x: x >= 0.0,
    ("pinch_seed_spacing_m", "a spacing > 0 m"): lambda x: x > 0.0,
    ("pinch_cluster_m", "a radius > 0 m"): lambda x: x > 0.0,
    ("windy_distance_m", "a distance > 0 m"): lambda x: x > 0.0,
    ("windy_p_block", "a probability in [0, 1]"): lambda x: 0.0 <= x <= 1.0,
    ("windy_min_saving", "a fraction in [0, 1)"): lambda x: 0.0 <= x < 1.0,
    ("max_stochastic_edges", "an integer >= 0"): lambda x: x >= 0,
    ("dominance_tol", "a fraction >= 0"): lambda x: x >= 0.0,
    ("smooth_iterations", "an integer >= 0"): lambda x: x >= 0,
    ("seed", "an integer >= 0"): lambda x: x >= 0,
}
"""The domain of each :class:`LakeGraphConfig` field: (name, what it must be) -> test."""


@dataclass
class LakeGraphConfig:
    """Parameters of :func:`build_graph` (paper's values as defaults; TOML-overridable).

    Distances in metres, areas in square metres, probabilities in [0, 1]. ``det_close_m``
    is the radius of the closing that mends deterministic water (0: no closing),
    ``mend_min_width_m`` the narrowest water (diameter of a disk) in which it may mend (0:
    anywhere); see step 1 of the module docstring. A value outside its domain
    (:data:`_DOMAINS`: finite; negative never; zero only where it switches a rule off) is
    refused at construction with a ValueError naming the field.
    """

    p_deterministic: float = 0.9
    p_water: float = 0.5
    det_close_m: float = 20.0
    mend_min_width_m: float = 100.0
    min_body_m2: float = 5000.0
    max_snap_m: float = 50.0
    clearance_m: float = 20.0
    shore_penalty: float = 10.0
    pinch_max_length_m: float = 2000.0
    pinch_min_ratio: float = 2.0
    pinch_min_saving_m: float = 100.0
    pinch_seed_spacing_m: float = 20.0
    pinch_cluster_m: float = 100.0
    windy_distance_m: float = 200.0
    windy_p_block: float = 0.1
    windy_min_saving: float = 0.05
    max_stochastic_edges: int = 10
    dominance_tol: float = 0.01
    smooth_iterations: int = 200
    seed: int = 0

    def __post_init__(self) -> None:
        """Refuse (ValueError naming the field) a value outside its domain (:data:`_DOMAINS`):
        every number finite, lengths > 0 where zero means nothing (seed spacing, cluster
        radius, windy distance, ...) and >= 0 where zero switches a rule off."""
        for (name, what), ok in _DOMAINS.items():
            value = getattr(self, name)
            is_int = isinstance(value, int | np.integer) and not isinstance(value, bool)
            real = is_int or isinstance(value, float | np.floating)
            if real and not math.isfinite(value):
                raise ValueError(f"{name} {value!r} is not finite: it must be {what}")
            if not ((is_int if what.startswith("an integer") else real) and ok(value)):
                raise ValueError(f"{name} {value!r} must be {what}")
        if not self.p_water < self.p_deterministic:
            raise ValueError(
                f"p_water {self.p_water!r} must be below p_deterministic {self.p_deterministic!r}"
            )


# --------------------------------------------------------------------------------------------
# Inputs


@dataclass(frozen=True)
class Point:
    """A named WGS84 point (degrees)."""

    name: str
    lat: float
    lon: float


def parse_latlon(text: str, what: str = "--start") -> tuple[float, float]:
    """``"LAT,LON"`` in degrees; refuses anything else naming ``what``."""
    try:
        lat_s, lon_s = text.split(",")
        lat, lon = float(lat_s), float(lon_s)
    except ValueError as e:
        raise LakeGraphError(f"{what} {text!r} is not LAT,LON in degrees") from e
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise LakeGraphError(f"{what} {text!r} is outside [-90, 90] x [-180, 180]")
    return lat, lon


def read_targets(path: str | Path) -> list[Point]:
    """Targets from a GeoJSON FeatureCollection of Points (``properties.name`` optional)."""
    p = Path(path)
    try:
        doc = read_json(p)
    except InputError as e:
        raise LakeGraphError(f"{p}: cannot read as GeoJSON ({e})") from e
    feats = doc.get("features") if isinstance(doc, dict) else None
    if not isinstance(feats, list):
        raise LakeGraphError(f"{p}: not a GeoJSON FeatureCollection")
    out: list[Point] = []
    for i, f in enumerate(feats):
        geom = f.get("geometry") if isinstance(f, dict) else None
        if not isinstance(geom, dict) or geom.get("type") != "Point":
            raise LakeGraphError(f"{p}: features[{i}] is not a Point")
        c = geom.get("coordinates")
        ok = isinstance(c, list) and len(c) >= 2
        ok = ok and all(isinstance(v, int | float) and not isinstance(v, bool) for v in c[:2])
        if not ok or not (-180 <= c[0] <= 180 and -90 <= c[1] <= 90):
            raise LakeGraphError(f"{p}: features[{i}] coordinates {c!r} are not [lon, lat]")
        props = f.get("properties") or {}
        name = props.get("name") if isinstance(props, dict) else None
        out.append(Point(str(name) if name else f"T{i + 1}", float(c[1]), float(c[0])))
    if not out:
        raise LakeGraphError(f"{p}: no target points")
    names = [t.name for t in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise LakeGraphError(f"{p}: duplicate target name(s) {dup}")
    return out


# --------------------------------------------------------------------------------------------
# Classes, snapping


@dataclass
class Classes:
    """Cell classes of the raster (bool (H, W) each) and distances (metres)."""

    det: np.ndarray
    sto: np.ndarray
    water: np.ndarray
    shore_m: np.ndarray  # distance of each deterministic cell to the nearest other cell
    windy: np.ndarray


def _disk(rad: int) -> np.ndarray:
    """Bool (2 rad + 1, 2 rad + 1) disk of radius ``rad`` cells."""
    return np.hypot(*np.mgrid[-rad : rad + 1, -rad : rad + 1]) <= rad + 1e-9


def _open_part(mask: np.ndarray, radius: float) -> np.ndarray:
    """Cells of ``mask`` covered by some disk of ``radius`` cells lying wholly in ``mask``.

    The morphological opening of ``mask`` by that disk, through two Euclidean distance
    transforms (linear time whatever the radius); outside the raster is not ``mask``.
    """
    centres = ndimage.distance_transform_edt(np.pad(mask, 1)) > radius + 1e-9
    if not centres.any():
        return np.zeros_like(mask)
    covered = ndimage.distance_transform_edt(~centres) <= radius + 1e-9
    return covered[1:-1, 1:-1] & mask


def _mended(det: np.ndarray, water: np.ndarray, res: float, cfg: LakeGraphConfig) -> np.ndarray:
    """Stochastic cells the closing of step 1 turns into deterministic water (bool (H, W)).

    Candidates are the cells the closing of ``det`` by a disk of radius ``det_close_m``
    adds inside ``water``. A candidate is kept only
    (i) in open water: covered by a disk ``mend_min_width_m`` across lying wholly in the
    closed deterministic water (not in a narrower channel), and
    (ii) if its connected region of kept candidates (8-connected, together with the
    deterministic bodies under ``min_body_m2``) touches at most one deterministic body of
    at least ``min_body_m2`` (it never joins two bodies).
    """
    rad = int(round(cfg.det_close_m / res))
    if rad <= 0:
        return np.zeros_like(det)
    closed = ndimage.binary_closing(det, structure=_disk(rad), border_value=0) & water
    added = closed & ~det
    if not added.any():
        return added
    if cfg.mend_min_width_m > 0:
        added &= _open_part(closed, 0.5 * cfg.mend_min_width_m / res)
    bodies, _ = ndimage.label(det, structure=EIGHT)
    big = np.bincount(bodies.ravel()) * res**2 >= cfg.min_body_m2
    big[0] = False
    body = np.where(big[bodies], bodies, 0)
    region, n = ndimage.label(added | (det & ~big[bodies]), structure=EIGHT)
    if n == 0:
        return added
    h, w = det.shape
    padded = np.pad(body, 1)
    pairs = []
    for dr, dc in ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)):
        nb = padded[1 + dr : 1 + dr + h, 1 + dc : 1 + dc + w]
        sel = (region > 0) & (nb > 0)
        pairs.append(np.stack([region[sel], nb[sel]], axis=1))
    touch = np.unique(np.concatenate(pairs), axis=0)
    joins = np.bincount(touch[:, 0], minlength=n + 1) >= 2
    return added & ~joins[region]


def classify(r: ProbRaster, cfg: LakeGraphConfig) -> Classes:
    """Deterministic / stochastic water, shore distance and windy area (steps 1 and 4)."""
    water = r.prob > cfg.p_water
    det = r.prob > cfg.p_deterministic
    det |= _mended(det, water, r.res_m, cfg)
    labels, n = ndimage.label(det, structure=EIGHT)
    if n:
        sizes = np.bincount(labels.ravel())
        small = sizes * r.res_m**2 < cfg.min_body_m2
        small[0] = False
        det &= ~small[labels]
    if not det.any():
        raise LakeGraphError(
            f"{r.path or 'raster'}: no deterministic water (p > {cfg.p_deterministic}) "
            f"of at least {cfg.min_body_m2:g} m2"
        )
    sto = water & ~det
    shore_m = ndimage.distance_transform_edt(det) * r.res_m
    windy = det & (shore_m >= cfg.windy_distance_m)
    return Classes(det, sto, water, shore_m, windy)


@dataclass
class Snap:
    """Where a point landed: its cell and how far it moved (metres)."""

    name: str
    cell: tuple[int, int]
    moved_m: float


def snap_points(
    r: ProbRaster, cls: Classes, points: Sequence[Point], max_snap_m: float
) -> list[Snap]:
    """Each point → the deterministic cell under it, else the nearest within ``max_snap_m``."""
    rc = r.latlon_to_rc([p.lat for p in points], [p.lon for p in points])
    h, w = cls.det.shape
    _, (ir, ic) = ndimage.distance_transform_edt(~cls.det, return_indices=True)
    out = []
    for p, (fr, fc) in zip(points, rc, strict=True):
        r0, c0 = int(round(fr)), int(round(fc))
        if not (0 <= r0 < h and 0 <= c0 < w):
            raise LakeGraphError(f"{p.name} ({p.lat:.6f}, {p.lon:.6f}) is outside the raster")
        cell = (int(ir[r0, c0]), int(ic[r0, c0]))
        moved = float(math.hypot(cell[0] - fr, cell[1] - fc) * r.res_m)
        if not cls.det[r0, c0] and moved > max_snap_m:
            raise LakeGraphError(
                f"{p.name} ({p.lat:.6f}, {p.lon:.6f}) is {moved:.0f} m from deterministic "
                f"water (max_snap_m {max_snap_m:g})"
            )
        out.append(Snap(p.name, cell if not cls.det[r0, c0] else (r0, c0), moved))
    return out


# --------------------------------------------------------------------------------------------
# Grid graphs (compiled shortest paths)


@dataclass
class GridGraph:
    """An 8-connected graph over some cells of a grid, for scipy's compiled Dijkstra.

    Attributes:
        csr: (N, N) sparse adjacency, weights in metres.
        cells: (N,) flat grid index of each graph node.
        pos: (H * W,) graph node of each flat grid index (-1: not in the graph).
    """

    csr: csr_matrix
    cells: np.ndarray
    pos: np.ndarray


def grid_graph(mask: np.ndarray, res: float, keep: np.ndarray | None = None) -> GridGraph:
    """8-connected graph over the cells of ``mask``, edge weights in metres.

    With ``keep`` (bool (H, W)), only edges with at least one end in ``keep`` stay.
    """
    h, w = mask.shape
    cells = np.flatnonzero(mask)
    pos = np.full(h * w, -1, dtype=np.int64)
    pos[cells] = np.arange(len(cells))
    idx = pos.reshape(h, w)
    kp = keep if keep is not None else np.ones_like(mask)
    rows, cols, vals = [], [], []
    for dr, dc in _OFFSETS:
        c0, c1 = max(0, -dc), w - max(0, dc)
        a, b = (slice(0, h - dr), slice(c0, c1)), (slice(dr, h), slice(c0 + dc, c1 + dc))
        ok = mask[a] & mask[b] & (kp[a] | kp[b])
        u, v = idx[a][ok], idx[b][ok]
        wgt = np.full(len(u), res * (math.sqrt(2.0) if dr and dc else 1.0))
        rows += [u, v]
        cols += [v, u]
        vals += [wgt, wgt]
    n = len(cells)
    csr = csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), (n, n))
    return GridGraph(csr, cells, pos)


def _trace(pred: np.ndarray, target: int) -> list[int]:
    """Node path from the Dijkstra source to ``target`` (scipy predecessors, -9999 at the root)."""
    out = [target]
    while pred[out[-1]] >= 0:
        out.append(int(pred[out[-1]]))
    return out[::-1]


# --------------------------------------------------------------------------------------------
# Pinch points


@dataclass
class Pinch:
    """A pinch point: a path through stochastic water between two deterministic cells.

    Attributes:
        cells: (N, 2) int (row, col) from one boundary cell to the other.
        length_m: grid length, metres.
        p_block: 1 - minimum water probability along the path.
    """

    cells: np.ndarray
    length_m: float
    p_block: float


def _seeds(mask: np.ndarray, spacing_px: int) -> np.ndarray:
    """Flat indices of one cell of ``mask`` per ``spacing_px`` square block."""
    rr, cc = np.nonzero(mask)
    if spacing_px <= 1:
        return rr * mask.shape[1] + cc
    key = (rr // spacing_px) * (mask.shape[1] // spacing_px + 1) + cc // spacing_px
    _, first = np.unique(key, return_index=True)
    return rr[first] * mask.shape[1] + cc[first]


def find_pinches(
    r: ProbRaster, cls: Classes, cfg: LakeGraphConfig, chunk: int = 32
) -> tuple[list[Pinch], dict[str, int]]:
    """Pinch points (step 3); returns them and counters (seeds, candidates, pinches)."""
    from sklearn.cluster import DBSCAN

    w = cls.det.shape[1]
    res = r.res_m
    boundary = cls.det & ndimage.binary_dilation(cls.sto, structure=EIGHT)
    stats = {"seeds": 0, "candidates": 0, "pinches": 0}
    if not boundary.any():
        return [], stats
    # Through stochastic water: sto cells and sto-boundary steps (no boundary-boundary step).
    g_sto = grid_graph(cls.sto | boundary, res, keep=cls.sto)
    g_bnd = grid_graph(boundary, res)
    g_det: GridGraph | None = None
    seeds = _seeds(boundary, max(1, int(round(cfg.pinch_seed_spacing_m / res))))
    stats["seeds"] = len(seeds)
    b_cells = np.flatnonzero(boundary)
    b_in_sto, b_in_bnd = g_sto.pos[b_cells], g_bnd.pos[b_cells]
    labels = ndimage.label(cls.det, structure=EIGHT)[0].ravel()
    lim = cfg.pinch_max_length_m
    cand: list[tuple[int, int, float, list[int]]] = []
    for k in range(0, len(seeds), chunk):
        src = seeds[k : k + chunk]
        ds, pred = dijkstra(g_sto.csr, indices=g_sto.pos[src], limit=lim, return_predecessors=True)
        db = dijkstra(g_bnd.csr, indices=g_bnd.pos[src], limit=cfg.pinch_min_ratio * lim + 2 * res)
        for i, a in enumerate(src):
            d_s = ds[i, b_in_sto]
            ok = np.isfinite(d_s) & (d_s >= 2 * res)
            if not ok.any():
                continue
            sel = np.flatnonzero(ok)
            d_s = d_s[sel]
            need = np.maximum(cfg.pinch_min_ratio * d_s, d_s + cfg.pinch_min_saving_m)
            # The boundary-only route is at least as long as the deterministic one.
            maybe = ~(db[i, b_in_bnd[sel]] <= need)
            if not maybe.any():
                continue
            sel, d_s, need = sel[maybe], d_s[maybe], need[maybe]
            bb = b_cells[sel]
            same = labels[bb] == labels[a]
            d_det = np.full(len(bb), np.inf)
            if same.any():
                if g_det is None:
                    g_det = grid_graph(cls.det, res)
                dd = dijkstra(g_det.csr, indices=int(g_det.pos[a]), limit=float(need.max()) + res)
                d_det[same] = dd[g_det.pos[bb[same]]]
            short = d_det > need
            if not short.any():
                continue
            j = int(np.argmin(np.where(short, d_s, np.inf)))
            nodes = _trace(pred[i], int(b_in_sto[sel[j]]))
            cand.append((int(a), int(bb[j]), float(d_s[j]), [int(g_sto.cells[q]) for q in nodes]))
    stats["candidates"] = len(cand)
    if not cand:
        return [], stats
    a = np.array([(c[0] // w, c[0] % w) for c in cand], float) * res
    b = np.array([(c[1] // w, c[1] % w) for c in cand], float) * res

    def far(p: np.ndarray, q: np.ndarray) -> np.ndarray:
        return np.hypot(*(p[:, None, :] - q[None, :, :]).transpose(2, 0, 1))

    # Two candidates are close when both ends are, in either orientation.
    dist = np.minimum(np.maximum(far(a, a), far(b, b)), np.maximum(far(a, b), far(b, a)))
    eps = max(cfg.pinch_cluster_m, res)
    groups = DBSCAN(eps=eps, min_samples=1, metric="precomputed").fit_predict(dist)
    out: list[Pinch] = []
    for g in np.unique(groups):
        members = [c for c, gg in zip(cand, groups, strict=True) if gg == g]
        _, _, d_s, path = min(members, key=lambda c: c[2])
        cells = np.array([(q // w, q % w) for q in path], int)
        pmin = float(r.prob[cells[:, 0], cells[:, 1]].min())
        out.append(Pinch(cells, d_s, 1.0 - pmin))
    stats["pinches"] = len(out)
    return out, stats


# --------------------------------------------------------------------------------------------
# Deterministic paths


def _cost_surface(cls: Classes, cfg: LakeGraphConfig, calm: bool) -> np.ndarray:
    cost = np.where(cls.shore_m >= cfg.clearance_m, 1.0, cfg.shore_penalty)
    cost = np.where(cls.det, cost, np.inf)
    if calm:
        cost = np.where(cls.windy, np.inf, cost)
    return cost


def _paths_from(
    cost: np.ndarray, src: tuple[int, int], ends: Sequence[tuple[int, int]]
) -> list[np.ndarray | None]:
    """MCP_Geometric grid shortest paths from ``src`` to each of ``ends`` (None: unreachable)."""
    from skimage.graph import MCP_Geometric

    if not np.isfinite(cost[src]):
        return [None] * len(ends)
    mcp = MCP_Geometric(cost, fully_connected=True)
    cum, _ = mcp.find_costs([src], [e for e in ends if np.isfinite(cost[e])], find_all_ends=True)
    out: list[np.ndarray | None] = []
    for e in ends:
        if not np.isfinite(cost[e]) or not np.isfinite(cum[e]):
            out.append(None)
        else:
            path = np.asarray(mcp.traceback(e), int)
            out.append(path if len(path) > 1 else np.repeat(path, 2, axis=0))  # same cell
    return out


def _segment_samples(p: np.ndarray, q: np.ndarray, step: float = 0.25) -> np.ndarray:
    """Cells (int (M, 2)) under samples every ``step`` cells from ``p`` to ``q``."""
    n = max(2, int(math.ceil(float(np.hypot(*(q - p))) / step)) + 1)
    t = np.linspace(0.0, 1.0, n)[:, None]
    return np.rint(p[None] * (1 - t) + q[None] * t).astype(int)


def shortcut_smooth(
    cells: np.ndarray,
    allowed: Callable[[np.ndarray, np.ndarray], np.ndarray],
    rng: np.random.Generator,
    iterations: int,
) -> np.ndarray:
    """Randomised shortcutting of a grid path (float (N, 2) vertices, cell units).

    Each iteration picks two vertices at random and replaces the stretch between them by
    the straight segment if every quarter-cell sample passes ``allowed(cells, dist)``, where
    ``dist`` is each sample's distance in cells to the nearer end of the whole path.
    The ends never move.
    """
    pts = np.asarray(cells, float)
    if len(pts) < 3:
        return pts
    seglen = np.hypot(*np.diff(pts, axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(seglen)])
    for _ in range(iterations):
        n = len(pts)
        if n < 3:
            break
        i, j = sorted(rng.choice(n, 2, replace=False).tolist())
        if j - i < 2:
            continue
        s = _segment_samples(pts[i], pts[j])
        t = np.linspace(arc[i], arc[j], len(s))
        if np.all(allowed(s, np.minimum(t, arc[-1] - t))):
            pts = np.concatenate([pts[: i + 1], pts[j:]])
            arc = np.concatenate([arc[: i + 1], arc[j:]])
    return pts


# --------------------------------------------------------------------------------------------
# Build


@dataclass
class BuildReport:
    """What :func:`build_graph` did: stage seconds, counters and warnings."""

    stages: dict[str, float] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {"stages": self.stages, "counts": self.counts, "warnings": self.warnings}


@dataclass
class _Link:
    u: int
    v: int
    cells: np.ndarray  # float (N, 2) smoothed vertices, cell units
    kind: str  # "det" | "windy" | "pinch"
    p_block: float = 0.0
    length: float = 0.0


def _timer(report: BuildReport, name: str) -> Callable[[], None]:
    t0 = time.perf_counter()

    def done() -> None:
        report.stages[name] = round(time.perf_counter() - t0, 3)

    return done


def _optimistic_distances(n: int, links: Sequence[_Link], skip: int | None = None) -> np.ndarray:
    """All-pairs shortest distances (metres) over ``links`` (all open) without index ``skip``."""
    m = np.full((n, n), np.inf)
    for k, e in enumerate(links):
        if k != skip and e.length < m[e.u, e.v]:
            m[e.u, e.v] = m[e.v, e.u] = e.length
    return shortest_path(np.where(np.isfinite(m), m, 0.0), method="D", directed=False)


def _prune_stochastic(
    n_mission: int, n: int, links: list[_Link], cfg: LakeGraphConfig, report: BuildReport
) -> list[_Link]:
    """Drop stochastic links one at a time, least useful first, while one shortens no
    start/target distance (all open) or there are more than ``max_stochastic_edges``.

    A link's usefulness is the sum over start/target pairs of how much longer the optimistic
    distance gets without it (a pair it alone connects counts 1e9 m).
    """
    tol = 1.0
    n_before = sum(e.kind != "det" for e in links)

    def gain(k: int) -> float:
        full = _optimistic_distances(n, links)[:n_mission, :n_mission]
        without = _optimistic_distances(n, links, skip=k)[:n_mission, :n_mission]
        lost = np.isfinite(full) & ~np.isfinite(without)
        both = np.isfinite(full) & np.isfinite(without)
        diff = np.where(lost, 1e9, np.where(both, without - np.where(both, full, 0.0), 0.0))
        return float(np.triu(np.where(both | lost, diff, 0.0), 1).sum())

    capped = 0
    while True:
        sto = [k for k, e in enumerate(links) if e.kind != "det"]
        if not sto:
            break
        gains = {k: gain(k) * (1.0 - 0.5 * links[k].p_block) for k in sto}
        worst = min(sto, key=lambda k: gains[k])
        if gains[worst] > tol and len(sto) <= cfg.max_stochastic_edges:
            break
        capped += gains[worst] > tol
        links = links[:worst] + links[worst + 1 :]
    if capped:
        report.warnings.append(
            f"dropped {capped} useful stochastic edge(s) of {n_before} to keep at most "
            f"{cfg.max_stochastic_edges} (max_stochastic_edges); the exact solver is "
            "exponential in their number"
        )
    return links


def _prune_dominated(n: int, links: list[_Link], tol: float) -> list[_Link]:
    """Drop deterministic links matched within ``tol`` (relative) by a route via other nodes."""
    g = nx.MultiGraph()
    g.add_nodes_from(range(n))
    det = [k for k, e in enumerate(links) if e.kind == "det"]
    for k in det:
        g.add_edge(links[k].u, links[k].v, key=k, w=links[k].length)
    drop = set()
    for k in sorted(det, key=lambda k: -links[k].length):
        e = links[k]
        g.remove_edge(e.u, e.v, key=k)
        try:
            alt = nx.dijkstra_path_length(g, e.u, e.v, weight="w")
        except nx.NetworkXNoPath:
            alt = math.inf
        if alt <= e.length * (1.0 + tol):
            drop.add(k)
        else:
            g.add_edge(e.u, e.v, key=k, w=e.length)
    return [e for k, e in enumerate(links) if k not in drop]


def build_graph(
    raster: ProbRaster,
    targets: Sequence[Point],
    start: tuple[float, float],
    cfg: LakeGraphConfig | None = None,
    name: str = "lake",
) -> tuple[MissionGraph, BuildReport]:
    """The mission graph of a lake (node 0 the start, 1..T the targets, then pinch ends)."""
    cfg = cfg or LakeGraphConfig()
    report = BuildReport()
    rng = np.random.default_rng(cfg.seed)
    res = raster.res_m

    done = _timer(report, "classify")
    cls = classify(raster, cfg)
    done()

    done = _timer(report, "snap")
    points = [Point("start", *start), *targets]
    snaps = snap_points(raster, cls, points, cfg.max_snap_m)
    for s in snaps:
        if s.moved_m > res:
            report.warnings.append(f"{s.name} snapped {s.moved_m:.0f} m to deterministic water")
    done()

    done = _timer(report, "pinch")
    pinches, pstats = find_pinches(raster, cls, cfg)
    report.counts.update({f"pinch_{k}": v for k, v in pstats.items()})
    done()

    # Nodes: start, targets, pinch ends (shared cells merged).
    cells: list[tuple[int, int]] = [s.cell for s in snaps]
    kinds = ["start"] + ["target"] * len(targets)
    names = [p.name for p in points]
    n_mission = len(cells)
    pinch_links: list[_Link] = []
    for k, pc in enumerate(pinches):
        ends = []
        for side, cell in zip("ab", (tuple(pc.cells[0]), tuple(pc.cells[-1])), strict=True):
            if cell in cells:
                ends.append(cells.index(cell))
            else:
                cells.append((int(cell[0]), int(cell[1])))
                kinds.append("pinch")
                names.append(f"P{k + 1}{side}")
                ends.append(len(cells) - 1)
        pinch_links.append(_Link(ends[0], ends[1], pc.cells.astype(float), "pinch", pc.p_block))
    n = len(cells)

    done = _timer(report, "paths")
    cost_all = _cost_surface(cls, cfg, calm=False)
    cost_calm = _cost_surface(cls, cfg, calm=True)
    links: list[_Link] = []
    for i in range(n - 1):
        ends = cells[i + 1 :]
        direct = _paths_from(cost_all, cells[i], ends)
        windy = [p is not None and bool(cls.windy[p[:, 0], p[:, 1]].any()) for p in direct]
        calm = _paths_from(cost_calm, cells[i], ends) if any(windy) else direct
        for j, (pd, pc, w) in enumerate(zip(direct, calm, windy, strict=True)):
            if pd is None:
                continue
            if w:
                links.append(_Link(i, i + 1 + j, pd.astype(float), "windy", cfg.windy_p_block))
            if pc is not None:
                links.append(_Link(i, i + 1 + j, pc.astype(float), "det"))
    done()

    done = _timer(report, "smooth")
    access = cfg.clearance_m / res + 1.5

    def det_ok(windy_ok: bool) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        def ok(s: np.ndarray, dist: np.ndarray) -> np.ndarray:
            inside = (
                (s >= 0).all(axis=1) & (s[:, 0] < cls.det.shape[0]) & (s[:, 1] < cls.det.shape[1])
            )
            s = np.clip(s, 0, np.array(cls.det.shape) - 1)
            good = cls.det[s[:, 0], s[:, 1]] & (
                (cls.shore_m[s[:, 0], s[:, 1]] >= cfg.clearance_m) | (dist <= access)
            )
            if not windy_ok:
                good &= ~cls.windy[s[:, 0], s[:, 1]]
            return inside & good

        return ok

    def water_ok(pmin: float) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        def ok(s: np.ndarray, dist: np.ndarray) -> np.ndarray:
            s = np.clip(s, 0, np.array(cls.det.shape) - 1)
            p = raster.prob[s[:, 0], s[:, 1]]
            return (p > cfg.p_water) & (p >= pmin)

        return ok

    for e in pinch_links:
        e.cells = shortcut_smooth(e.cells, water_ok(1.0 - e.p_block), rng, cfg.smooth_iterations)
    for e in links:
        e.cells = shortcut_smooth(e.cells, det_ok(e.kind == "windy"), rng, cfg.smooth_iterations)
    done()

    done = _timer(report, "geometry")
    lat_n, lon_n = raster.rc_to_latlon(np.array(cells, float))
    origin = Origin(float(lat_n[0]), float(lon_n[0]))
    xe, yn, _ = geodetic_to_enu(lat_n, lon_n, np.zeros(n), origin)
    all_links = pinch_links + links
    geo: list[tuple[np.ndarray, np.ndarray]] = []
    for e in all_links:
        la, lo = raster.rc_to_latlon(e.cells)
        x, y, _ = geodetic_to_enu(la, lo, np.zeros(len(la)), origin)
        enu = np.stack([x, y], axis=1)
        e.length = float(np.hypot(*np.diff(enu, axis=0).T).sum())
        geo.append((enu, np.stack([la, lo], axis=1)))
    done()

    done = _timer(report, "prune")
    ids = {id(e): k for k, e in enumerate(all_links)}
    # Windy edges not clearly shorter than the calm route are not worth the risk.
    calm_len = {(e.u, e.v): e.length for e in all_links if e.kind == "det"}
    kept = [
        e
        for e in all_links
        if e.kind != "windy"
        or e.length < (1 - cfg.windy_min_saving) * calm_len.get((e.u, e.v), math.inf)
    ]
    kept = _prune_stochastic(n_mission, n, kept, cfg, report)
    used = set(range(n_mission)) | {x for e in kept if e.kind == "pinch" for x in (e.u, e.v)}
    kept = [e for e in kept if e.u in used and e.v in used]
    kept = _prune_dominated(n, kept, cfg.dominance_tol)
    renum = {old: new for new, old in enumerate(sorted(used))}
    done()

    edges, sto_edges = [], []
    for e in kept:
        enu, ll = geo[ids[id(e)]]
        path = tuple(map(tuple, np.round(enu, 2).tolist()))
        path_ll = tuple(map(tuple, np.round(ll, 7).tolist()))
        u, v = renum[e.u], renum[e.v]
        length = round(e.length, 2)
        if e.kind == "det":
            edges.append(Edge(u, v, length, path=path, path_ll=path_ll))
        else:
            sto_edges.append(
                StochasticEdge(
                    u, v, length, round(e.p_block, 4), kind=e.kind, path=path, path_ll=path_ll
                )
            )
    order = sorted(used)
    graph = MissionGraph(
        n_nodes=len(order),
        start=0,
        targets=tuple(range(1, n_mission)),
        edges=tuple(edges),
        stochastic_edges=tuple(sto_edges),
        name=name,
        xy=np.stack([xe[order], yn[order]], axis=1).round(2),
        origin={"lat0": origin.lat0, "lon0": origin.lon0},
        crs=str(raster.crs),
        nodes=[
            {"kind": kinds[i], "name": names[i], "lat": float(lat_n[i]), "lon": float(lon_n[i])}
            for i in order
        ],
        raster=raster.path,
    )
    try:
        graph.validate()
    except GraphError as e:  # a bug, not an input problem
        raise RuntimeError(f"built an invalid graph: {e}") from e
    report.counts.update(
        {
            "nodes": graph.n_nodes,
            "edges": len(edges),
            "pinch_edges": sum(e.kind == "pinch" for e in sto_edges),
            "windy_edges": sum(e.kind == "windy" for e in sto_edges),
        }
    )
    reach = graph.reachability()
    if reach.never:
        report.warnings.append("unreachable target(s): " + ", ".join(names[t] for t in reach.never))
    return graph, report


# --------------------------------------------------------------------------------------------
# CLI


def main(argv: Sequence[str] | None = None) -> int:
    """``asv mission build``; returns the exit code (2 on refused input, nothing written)."""
    ap = argparse.ArgumentParser(
        prog="asv mission build",
        description="Stochastic mission graph from a water-probability GeoTIFF.",
    )
    ap.add_argument("raster", help="probability GeoTIFF (asv mission water)")
    ap.add_argument("--targets", required=True, help="GeoJSON FeatureCollection of Points")
    ap.add_argument("--start", required=True, help="LAT,LON of the start (degrees)")
    ap.add_argument("-o", "--output", required=True, help="output *.graph.json")
    ap.add_argument("--config", help="TOML overriding LakeGraphConfig fields")
    ap.add_argument("--name", help="graph name (default: the output's stem)")
    ap.add_argument("--json", action="store_true", help="print the build report as JSON")
    args = ap.parse_args(argv)
    out = Path(args.output)
    try:
        check_output_file(out)
        cfg = load(LakeGraphConfig, args.config)
        start = parse_latlon(args.start)
        targets = read_targets(args.targets)
        raster = ProbRaster.read(args.raster)
        name = args.name or out.name.removesuffix(".json").removesuffix(".graph")
        graph, report = build_graph(raster, targets, start, cfg, name=name)
        graph.save(out)
    except (LakeGraphError, RasterError, ConfigError, GraphError, InputError, OSError) as e:
        print(f"asv mission build: error: {e}", file=sys.stderr)
        return 2
    for w in report.warnings:
        print(f"warning: {w}", file=sys.stderr)
    if args.json:
        print(json.dumps(report.to_dict()))
    c = report.counts
    print(
        f"wrote {out}: {c['nodes']} nodes, {c['edges']} edges, {c['pinch_edges']} pinch + "
        f"{c['windy_edges']} windy stochastic edges in {sum(report.stages.values()):.1f} s",
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
