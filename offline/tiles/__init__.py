"""Offline web-map tiles for the dashboard (issue 20): ``asv tiles build`` renders an
MBTiles file of web-mercator PNG tiles from a GeoTIFF (:mod:`offline.tiles.build`),
``asv tiles fetch`` pre-downloads one from an XYZ tile server (:mod:`offline.tiles.fetch`);
the web UI serves either with :class:`common.mbtiles.MBTiles`. This module holds what both
share: the zoom-range parser and the error type."""

from __future__ import annotations

import re

MAX_ZOOM = 22  # deepest zoom the tools accept (about 4 cm pixels at the equator)


class TileError(Exception):
    """Bad input to a tile tool (the message is the one-line reason the CLI prints)."""


def parse_zooms(spec: str | int | range | tuple[int, int]) -> range:
    """A zoom range from ``"12-18"`` (inclusive), ``"15"``, an int, a ``range`` or a
    ``(lo, hi)`` pair (inclusive); :class:`TileError` unless ``0 <= lo <= hi <= 22``."""
    if isinstance(spec, range):
        lo, hi = spec.start, spec.stop - 1
    elif isinstance(spec, tuple):
        lo, hi = spec
    elif isinstance(spec, int):
        lo = hi = spec
    else:
        m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", str(spec))
        if m is None:
            raise TileError(f"bad zoom range {spec!r}: expected e.g. '12-18' or '15'")
        lo = int(m.group(1))
        hi = int(m.group(2)) if m.group(2) is not None else lo
    if not 0 <= lo <= hi <= MAX_ZOOM:
        raise TileError(f"bad zoom range {spec!r}: need 0 <= min <= max <= {MAX_ZOOM}")
    return range(lo, hi + 1)
