"""MBTiles 1.3: a tile set in one SQLite file, read and written with the stdlib ``sqlite3``.

The file holds two tables::

    metadata(name TEXT, value TEXT)                        unique index on name
    tiles(zoom_level INTEGER, tile_column INTEGER,
          tile_row INTEGER, tile_data BLOB)                unique index on (z, column, row)

Rows are in TMS order (row 0 at the south: ``tile_row = 2**z - 1 - y``) but this API takes
the XYZ ("slippy map") address ``(z, x, y)`` web maps request (row 0 at the north), and
flips it. One extra table, ``asv_missing(zoom_level, tile_column, tile_row)`` (TMS order,
allowed by the specification's "additional tables"), records the tiles a tile server
answered 404 for, so that a resumed download does not ask for them again.

``MBTiles(path)`` opens a file read-only (an SQLite ``file:...?mode=ro`` URI; the file is
never created or changed) with one connection shared by threads under a lock, so a web
server may call :meth:`MBTiles.get` from its worker threads. ``MBTiles(path, mode="w")``
creates the file (or opens an existing one to add to it); :meth:`MBTiles.put` batches
rows into transactions of ``batch`` tiles, so an interrupted writer leaves a valid file
holding every committed batch (:meth:`MBTiles.close`, also on an exception inside a
``with`` block, commits the rest). A file that is not an MBTiles (absent for reading, not
SQLite, no ``tiles`` table, wrong columns) raises :class:`MBTilesError` with the reason.

Source: MBTiles specification 1.3 (Mapbox, github.com/mapbox/mbtiles-spec, 1.3/spec.md),
and the XYZ/TMS row flip of the OpenStreetMap wiki "Slippy map tilenames".
"""

from __future__ import annotations

import math
import sqlite3
import threading
from collections.abc import Iterable, Mapping
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

SCHEMA = (
    "CREATE TABLE IF NOT EXISTS metadata (name TEXT, value TEXT)",
    "CREATE UNIQUE INDEX IF NOT EXISTS metadata_name ON metadata (name)",
    "CREATE TABLE IF NOT EXISTS tiles (zoom_level INTEGER, tile_column INTEGER, "
    "tile_row INTEGER, tile_data BLOB)",
    "CREATE UNIQUE INDEX IF NOT EXISTS tile_index ON tiles (zoom_level, tile_column, tile_row)",
    "CREATE TABLE IF NOT EXISTS asv_missing (zoom_level INTEGER, tile_column INTEGER, "
    "tile_row INTEGER)",
    "CREATE UNIQUE INDEX IF NOT EXISTS asv_missing_index "
    "ON asv_missing (zoom_level, tile_column, tile_row)",
)
TILE_COLUMNS = {"zoom_level", "tile_column", "tile_row", "tile_data"}
MAX_ZOOM = 30  # deepest zoom accepted (2**30 tiles a side: sub-centimetre pixels)
BUSY_TIMEOUT_S = 10.0  # how long a reader waits for a writer's commit (seconds)
INT_KEYS = ("minzoom", "maxzoom")


class MBTilesError(Exception):
    """The file is not a usable MBTiles (the message says why), or the metadata is bad."""


def tms_row(z: int, y: int) -> int:
    """The TMS ``tile_row`` (row 0 at the south) of XYZ row ``y`` (row 0 at the north) at
    zoom ``z``; the flip is its own inverse."""
    return (1 << z) - 1 - y


def valid_address(z: int, x: int, y: int) -> bool:
    """Whether ``(z, x, y)`` names a tile: ``0 <= z <= MAX_ZOOM`` and ``0 <= x, y < 2**z``."""
    return 0 <= z <= MAX_ZOOM and 0 <= x < (1 << z) and 0 <= y < (1 << z)


def format_metadata(values: Mapping[str, Any]) -> dict[str, str]:
    """Metadata values as the specification's strings: ``bounds`` (w, s, e, n in degrees)
    → ``"w,s,e,n"``, ``center`` (lon, lat in degrees, zoom) → ``"lon,lat,zoom"``, numbers
    → ``str``; a value of None is left out."""
    out: dict[str, str] = {}
    for k, v in values.items():
        if v is None:
            continue
        if k in ("bounds", "center") and not isinstance(v, str):
            v = ",".join(_num(c) for c in v)
        out[k] = str(v)
    return out


def parse_metadata(rows: Mapping[str, str]) -> dict[str, Any]:
    """The metadata strings as Python values: ``bounds`` a tuple of 4 floats (west, south,
    east, north in degrees), ``center`` a tuple (lon deg, lat deg, zoom int), ``minzoom``
    and ``maxzoom`` ints, every other key its string (``json`` stays a string). Raises
    :class:`MBTilesError` naming a malformed key."""
    out: dict[str, Any] = dict(rows)
    try:
        if "bounds" in out:
            b = tuple(float(c) for c in out["bounds"].split(","))
            if len(b) != 4 or not all(math.isfinite(c) for c in b):
                raise ValueError("not 4 finite numbers")
            out["bounds"] = b
        if "center" in out:
            c = out["center"].split(",")
            if len(c) != 3:
                raise ValueError("not lon,lat,zoom")
            out["center"] = (float(c[0]), float(c[1]), int(float(c[2])))
        for k in INT_KEYS:
            if k in out:
                out[k] = int(float(out[k]))
    except ValueError as e:
        raise MBTilesError(f"malformed metadata: {e} in {rows}") from None
    return out


def _num(v: Any) -> str:
    """A metadata number: ints as ints, floats with up to 7 decimals (1 cm in degrees)."""
    if isinstance(v, int):
        return str(v)
    return f"{float(v):.7f}".rstrip("0").rstrip(".")


class MBTiles:
    """One MBTiles file (see the module docstring).

    ``mode="r"``: read-only, the file must exist and be an MBTiles; safe to share among
    threads. ``mode="w"``: read-write; the file is created with the schema when absent,
    an existing MBTiles is opened to add to (its tiles are kept); puts are committed every
    ``batch`` tiles and on :meth:`commit` / :meth:`close`.
    """

    def __init__(self, path: str | Path, mode: Literal["r", "w"] = "r", batch: int = 256):
        if mode not in ("r", "w"):
            raise ValueError(f"mode must be 'r' or 'w', not {mode!r}")
        self.path = Path(path)
        self.mode = mode
        self.batch = max(1, int(batch))
        self._lock = threading.RLock()
        self._pending = 0
        self._has_missing_table = False
        if mode == "r" and not self.path.is_file():
            raise MBTilesError(f"{self.path}: no such file")
        try:
            if mode == "r":
                uri = self.path.resolve().as_uri() + "?mode=ro"
                self._db = sqlite3.connect(
                    uri, uri=True, check_same_thread=False, timeout=BUSY_TIMEOUT_S
                )
            else:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self._db = sqlite3.connect(
                    self.path, check_same_thread=False, timeout=BUSY_TIMEOUT_S
                )
        except sqlite3.Error as e:
            raise MBTilesError(f"{self.path}: cannot open: {e}") from None
        try:
            self._check_and_prepare()
        except BaseException:
            self._db.close()
            raise

    def _check_and_prepare(self) -> None:
        """Refuse a file that is not an MBTiles; in write mode add the missing schema."""
        try:
            objects = dict(
                self._db.execute(
                    "SELECT name, type FROM sqlite_master WHERE type IN ('table', 'view')"
                )
            )
        except sqlite3.DatabaseError as e:
            raise MBTilesError(f"{self.path}: not an SQLite database ({e})") from None
        if "tiles" not in objects:
            if self.mode == "r" or objects.keys() - {"metadata", "asv_missing"}:
                what = ", ".join(sorted(objects)) or "no tables"
                raise MBTilesError(f"{self.path}: not an MBTiles: no 'tiles' table ({what})")
        else:
            cols = {r[1] for r in self._db.execute("PRAGMA table_info(tiles)")}
            if not TILE_COLUMNS <= cols:
                raise MBTilesError(
                    f"{self.path}: not an MBTiles: 'tiles' lacks {sorted(TILE_COLUMNS - cols)}"
                )
            if self.mode == "w" and objects["tiles"] == "view":
                raise MBTilesError(f"{self.path}: 'tiles' is a view; this writer cannot add to it")
        if self.mode == "w":
            with self._db:
                for stmt in SCHEMA:
                    self._db.execute(stmt)
            self._has_missing_table = True
        else:
            self._has_missing_table = "asv_missing" in objects

    # -- reading ----------------------------------------------------------------------

    def get(self, z: int, x: int, y: int) -> bytes | None:
        """The stored bytes of XYZ tile ``(z, x, y)`` (PNG, JPEG, ... as ``format`` says),
        or None when the file has no such tile (or the address is out of range)."""
        if not valid_address(z, x, y):
            return None
        with self._lock:
            row = self._db.execute(
                "SELECT tile_data FROM tiles WHERE zoom_level=? AND tile_column=? AND tile_row=?",
                (z, x, tms_row(z, y)),
            ).fetchone()
        return None if row is None else bytes(row[0])

    def has(self, z: int, x: int, y: int) -> bool:
        """Whether XYZ tile ``(z, x, y)`` is stored."""
        if not valid_address(z, x, y):
            return False
        with self._lock:
            row = self._db.execute(
                "SELECT 1 FROM tiles WHERE zoom_level=? AND tile_column=? AND tile_row=?",
                (z, x, tms_row(z, y)),
            ).fetchone()
        return row is not None

    def keys(self, z: int | None = None) -> set[tuple[int, int, int]]:
        """The XYZ addresses ``(z, x, y)`` of every stored tile (of zoom ``z`` only when
        given): one query, for a resuming writer to skip what it has."""
        return self._addresses("tiles", z)

    def missing(self, z: int | None = None) -> set[tuple[int, int, int]]:
        """The XYZ addresses recorded by :meth:`mark_missing` (a server's 404s)."""
        if not self._has_missing_table:
            return set()
        return self._addresses("asv_missing", z)

    def _addresses(self, table: str, z: int | None) -> set[tuple[int, int, int]]:
        sql = f"SELECT zoom_level, tile_column, tile_row FROM {table}"
        with self._lock:
            if z is None:
                rows = self._db.execute(sql).fetchall()
            else:
                rows = self._db.execute(sql + " WHERE zoom_level=?", (z,)).fetchall()
        return {(zz, xx, tms_row(zz, rr)) for zz, xx, rr in rows}

    def count(self, z: int | None = None) -> int:
        """How many tiles are stored (at zoom ``z`` only when given)."""
        with self._lock:
            if z is None:
                return int(self._db.execute("SELECT COUNT(*) FROM tiles").fetchone()[0])
            return int(
                self._db.execute("SELECT COUNT(*) FROM tiles WHERE zoom_level=?", (z,)).fetchone()[
                    0
                ]
            )

    def metadata(self) -> dict[str, Any]:
        """The metadata table as a dict (see :func:`parse_metadata`): ``bounds`` (w, s, e,
        n degrees), ``center`` (lon, lat degrees, zoom), ``minzoom``/``maxzoom`` ints,
        ``format``, ``name``, ... as strings; {} when the file has no metadata table."""
        with self._lock:
            try:
                rows = self._db.execute("SELECT name, value FROM metadata").fetchall()
            except sqlite3.OperationalError:
                return {}
        return parse_metadata({str(k): str(v) for k, v in rows if k is not None})

    # -- writing ----------------------------------------------------------------------

    def _writable(self) -> None:
        if self.mode != "w":
            raise MBTilesError(f"{self.path}: opened read-only")

    def put(self, z: int, x: int, y: int, data: bytes) -> None:
        """Store ``data`` (the encoded image) as XYZ tile ``(z, x, y)``, replacing any tile
        there (and clearing a 404 mark); committed with the batch. ValueError for an
        address out of range."""
        self._writable()
        if not valid_address(z, x, y):
            raise ValueError(f"no tile ({z}, {x}, {y}): need 0 <= x, y < 2**z, z <= {MAX_ZOOM}")
        row = (z, x, tms_row(z, y))
        with self._lock:
            self._db.execute(
                "INSERT OR REPLACE INTO tiles (zoom_level, tile_column, tile_row, tile_data) "
                "VALUES (?, ?, ?, ?)",
                (*row, sqlite3.Binary(bytes(data))),
            )
            self._db.execute(
                "DELETE FROM asv_missing WHERE zoom_level=? AND tile_column=? AND tile_row=?", row
            )
            self._bump()

    def mark_missing(self, z: int, x: int, y: int) -> None:
        """Record that the server has no XYZ tile ``(z, x, y)`` (it answered 404)."""
        self._writable()
        if not valid_address(z, x, y):
            raise ValueError(f"no tile ({z}, {x}, {y})")
        with self._lock:
            self._db.execute(
                "INSERT OR IGNORE INTO asv_missing (zoom_level, tile_column, tile_row) "
                "VALUES (?, ?, ?)",
                (z, x, tms_row(z, y)),
            )
            self._bump()

    def set_metadata(self, values: Mapping[str, Any] | None = None, **kw: Any) -> None:
        """Set metadata keys (others are kept): ``bounds=(w, s, e, n)`` in degrees,
        ``center=(lon, lat, zoom)``, ``minzoom``/``maxzoom`` ints, ``name``, ``format``
        (``png``, ``jpg``, ``webp``, ...), ``type`` (``baselayer``/``overlay``),
        ``attribution``, ``description``, ...; committed at once."""
        self._writable()
        rows = format_metadata({**(values or {}), **kw})
        with self._lock:
            self._db.executemany(
                "INSERT OR REPLACE INTO metadata (name, value) VALUES (?, ?)", rows.items()
            )
            self._pending += 1
            self.commit()

    def put_many(self, tiles: Iterable[tuple[int, int, int, bytes]]) -> int:
        """:meth:`put` of each ``(z, x, y, data)``; returns how many."""
        n = 0
        for z, x, y, data in tiles:
            self.put(z, x, y, data)
            n += 1
        return n

    def _bump(self) -> None:
        self._pending += 1
        if self._pending >= self.batch:
            self.commit()

    def commit(self) -> None:
        """Commit the pending puts (a no-op when there are none or read-only)."""
        with self._lock:
            if self.mode == "w" and self._pending:
                self._db.commit()
                self._pending = 0

    def close(self) -> None:
        """Commit what is pending (write mode) and close the file; idempotent."""
        with self._lock:
            db = getattr(self, "_db", None)
            if db is None:
                return
            try:
                self.commit()
            finally:
                db.close()
                self._db = None  # type: ignore[assignment]

    def __enter__(self) -> MBTiles:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"MBTiles({str(self.path)!r}, mode={self.mode!r})"
