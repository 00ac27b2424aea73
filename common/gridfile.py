"""The occupancy-grid file (DESIGN "Files": ``*.npz`` from ``asv map snapshot --npz``, read
by ``asv planner plan``), shared here because no service imports another.

Layout: an ``.npz`` archive with ``origin_x``, ``origin_y`` (scalars, ENU metres of the
outer corner of cell [0, 0]), ``resolution`` (scalar, metres per cell, > 0) and ``prob``
(uint8 H×W, row = +y north, col = +x east; 0 free, 255 occupied, 128 unknown), exactly as
in ``map/occupancy``. Extra keys are ignored on reading.

:func:`check_grid` is the pure validation; :func:`grid_npz_bytes` / :func:`parse_grid_npz`
encode and decode in memory; :func:`save_grid_npz` / :func:`load_grid_npz` add the
(atomic) file I/O.
"""

from __future__ import annotations

import io
import math
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from common.fileio import atomic_write_bytes

GRID_KEYS = ("origin_x", "origin_y", "resolution", "prob")
SCALAR_KEYS = ("origin_x", "origin_y", "resolution")


class GridFileError(ValueError):
    """A grid file (or a grid to be written) is malformed; the message names the file."""


class GridLike(Protocol):
    """Anything with the grid fields (``OccupancyGrid``, the planner's ``Grid``, ...)."""

    origin_x: float
    origin_y: float
    resolution: float
    prob: np.ndarray


@dataclass(frozen=True)
class GridFields:
    """A validated grid: origin (ENU m of cell [0, 0]'s outer corner), resolution (m per
    cell), prob (uint8 H×W, row = +y north, col = +x east)."""

    origin_x: float
    origin_y: float
    resolution: float
    prob: np.ndarray


def check_grid(
    origin_x: object, origin_y: object, resolution: object, prob: object, where: str = "grid"
) -> GridFields:
    """Validate the four grid fields and return them normalised (Python floats, a
    C-contiguous uint8 array); raise :class:`GridFileError` starting with ``where``."""
    values: dict[str, float] = {}
    for key, v in zip(SCALAR_KEYS, (origin_x, origin_y, resolution), strict=True):
        a = np.asarray(v)
        if a.ndim != 0:
            raise GridFileError(f"{where}: {key} must be a scalar, got shape {a.shape}")
        if a.dtype.kind not in "iuf":
            raise GridFileError(f"{where}: {key} must be a real number, got dtype {a.dtype}")
        f = float(a)
        if not math.isfinite(f):
            raise GridFileError(f"{where}: {key} is not finite ({f})")
        values[key] = f
    if values["resolution"] <= 0:
        raise GridFileError(f"{where}: resolution must be > 0 m, got {values['resolution']:g}")
    p = np.asarray(prob)
    if p.dtype != np.uint8:
        raise GridFileError(f"{where}: prob must have dtype uint8, got {p.dtype}")
    if p.ndim != 2 or p.shape[0] < 1 or p.shape[1] < 1:
        raise GridFileError(f"{where}: prob must be a non-empty H×W array, got shape {p.shape}")
    return GridFields(
        origin_x=values["origin_x"],
        origin_y=values["origin_y"],
        resolution=values["resolution"],
        prob=np.ascontiguousarray(p),
    )


def grid_npz_bytes(grid: GridLike, where: str = "grid") -> bytes:
    """The ``.npz`` archive (compressed) of ``grid`` as bytes; validates it first."""
    g = check_grid(grid.origin_x, grid.origin_y, grid.resolution, grid.prob, where)
    buf = io.BytesIO()
    np.savez_compressed(
        buf,
        origin_x=np.float64(g.origin_x),
        origin_y=np.float64(g.origin_y),
        resolution=np.float64(g.resolution),
        prob=g.prob,
    )
    return buf.getvalue()


def parse_grid_npz(data: bytes, where: str = "grid file") -> GridFields:
    """Decode ``.npz`` bytes into validated :class:`GridFields` (no pickles are loaded);
    raise :class:`GridFileError` starting with ``where`` on any problem."""
    if not data.startswith(b"PK"):
        if not data:
            why = "the file is empty"
        elif data.startswith(b"\x93NUMPY"):
            why = "it is a single .npy array"
        else:
            why = "not a zip archive"
        raise GridFileError(f"{where}: not an .npz file ({why})")
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            missing = [k for k in GRID_KEYS if k not in z.files]
            if missing:
                raise GridFileError(
                    f"{where}: missing key(s) {', '.join(missing)} (has {', '.join(z.files)})"
                )
            arrays = {k: z[k] for k in GRID_KEYS}
    except GridFileError:
        raise
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError) as e:
        raise GridFileError(f"{where}: not a readable .npz file ({e})") from e
    return check_grid(*(arrays[k] for k in GRID_KEYS), where=where)


def save_grid_npz(path: str | Path, grid: GridLike) -> Path:
    """Write ``grid`` to ``path`` in the layout above, atomically; returns the path.
    Raises :class:`GridFileError` for an invalid grid, ``OSError`` when writing fails."""
    return atomic_write_bytes(path, grid_npz_bytes(grid, where=str(path)))


def load_grid_npz(path: str | Path) -> GridFields:
    """Read and validate the grid file at ``path``; :class:`GridFileError` (naming the
    file and the problem) when it cannot be read or is malformed."""
    try:
        data = Path(path).read_bytes()
    except OSError as e:
        raise GridFileError(f"{path}: cannot read ({e.strerror or e})") from e
    return parse_grid_npz(data, where=str(path))
