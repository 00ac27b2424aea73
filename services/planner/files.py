"""The two input files of ``asv planner plan``: GRID.npz and PATH.json.

GRID.npz is the occupancy-grid file of DESIGN "Files" (layout in :mod:`common.gridfile`:
``origin_x``, ``origin_y``, ``resolution`` in ENU metres, ``prob`` uint8 H×W); it loads as
a :class:`services.planner.collision.Grid`.

PATH.json is ``{"points": [[x, y], ...], "start": [x, y, yaw], "edge_id": -1}``: the
global path (ENU metres, at least 2 points, not all equal), the boat's start pose (ENU
metres, yaw radians, ENU convention) and the stochastic edge being attempted (optional,
default -1, an integer ≥ -1). Extra keys are ignored. It loads as a :class:`PathFile`.

Every problem raises :class:`PlanFileError` (a ``ValueError``) whose message starts with
the file's name and says what is wrong. :func:`parse_path` is the pure decoder.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from common.gridfile import GridFileError
from common.gridfile import load_grid_npz as _load_fields
from common.gridfile import save_grid_npz as _save_fields

if TYPE_CHECKING:
    from services.planner.collision import Grid


class PlanFileError(ValueError):
    """An input file of ``asv planner plan`` is unreadable or malformed."""


@dataclass(frozen=True)
class PathFile:
    """PATH.json, decoded: ``points`` n×2 float64 ENU m (n ≥ 2), ``start`` (x m, y m,
    yaw rad), ``edge_id`` (stochastic edge being attempted, or -1)."""

    points: np.ndarray
    start: tuple[float, float, float]
    edge_id: int = -1


def load_grid_npz(path: str | Path) -> Grid:
    """Read GRID.npz at ``path`` into a ``Grid`` (origin and resolution in metres, prob
    uint8 H×W); :class:`PlanFileError` when it is unreadable or malformed."""
    from services.planner.collision import Grid

    try:
        f = _load_fields(path)
    except GridFileError as e:
        raise PlanFileError(str(e)) from e
    return Grid(origin_x=f.origin_x, origin_y=f.origin_y, resolution=f.resolution, prob=f.prob)


def save_grid_npz(path: str | Path, grid: Grid) -> Path:
    """Write ``grid`` to ``path`` in the GRID.npz layout, atomically; returns the path.
    :class:`PlanFileError` for an invalid grid, ``OSError`` when writing fails."""
    try:
        return _save_fields(path, grid)
    except GridFileError as e:
        raise PlanFileError(str(e)) from e


def _is_number(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _finite_numbers(v: object, n: int, what: str, where: str) -> list[float]:
    """``v`` as a list of ``n`` finite floats, else :class:`PlanFileError`."""
    if not isinstance(v, list) or len(v) != n:
        raise PlanFileError(f"{where}: {what} must be a list of {n} numbers, got {v!r}")
    if not all(_is_number(x) for x in v):
        raise PlanFileError(f"{where}: {what} must hold numbers only, got {v!r}")
    out = [float(x) for x in v]
    if not all(math.isfinite(x) for x in out):
        raise PlanFileError(f"{where}: {what} is not finite: {v!r}")
    return out


def parse_path(obj: object, where: str = "path") -> PathFile:
    """Decode a PATH.json object (already parsed JSON) into a :class:`PathFile`; raise
    :class:`PlanFileError` starting with ``where`` on any problem."""
    if not isinstance(obj, dict):
        raise PlanFileError(f"{where}: must be a JSON object, got {type(obj).__name__}")
    for key in ("points", "start"):
        if key not in obj:
            raise PlanFileError(f"{where}: missing key {key!r}")
    raw = obj["points"]
    if not isinstance(raw, list):
        raise PlanFileError(f"{where}: points must be a list of [x, y], got {raw!r}")
    if len(raw) < 2:
        raise PlanFileError(f"{where}: points needs at least 2 points, got {len(raw)}")
    pts = [_finite_numbers(p, 2, f"points[{i}]", where) for i, p in enumerate(raw)]
    points = np.array(pts, dtype=np.float64).reshape(-1, 2)
    if not np.any(points != points[0]):
        raise PlanFileError(f"{where}: zero-length path (all {len(points)} points are equal)")
    x, y, yaw = _finite_numbers(obj["start"], 3, "start [x, y, yaw]", where)
    edge_id = obj.get("edge_id", -1)
    if not isinstance(edge_id, int) or isinstance(edge_id, bool):
        raise PlanFileError(f"{where}: edge_id must be an integer, got {edge_id!r}")
    if edge_id < -1:
        raise PlanFileError(f"{where}: edge_id must be >= -1, got {edge_id}")
    return PathFile(points=points, start=(x, y, yaw), edge_id=edge_id)


def load_path_json(path: str | Path) -> PathFile:
    """Read PATH.json at ``path`` into a :class:`PathFile`; :class:`PlanFileError` when
    it is unreadable, not JSON or malformed."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise PlanFileError(f"{path}: not JSON (not UTF-8 text: {e.reason})") from e
    except OSError as e:
        raise PlanFileError(f"{path}: cannot read ({e.strerror or e})") from e
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as e:
        raise PlanFileError(f"{path}: not JSON ({e.msg} at line {e.lineno} col {e.colno})") from e
    return parse_path(obj, where=str(path))
