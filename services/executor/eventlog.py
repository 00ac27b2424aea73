"""The executor's events log (``<state-dir>/events.jsonl``) and the names of its logs.

One JSON object per line, ``{stamp, kind, text, data}`` (clock s, event kind, human text,
JSON-able data with non-finite numbers as null), appended with one ``write`` and an fsync
so that a crash loses at most the line being written. The node appends every event it
publishes; :mod:`.report` reads the log back.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from common.fileio import append_line

EVENTS_FILE = "events.jsonl"
TRACK_FILE = "track.csv"


def plain(x: Any, json_safe: bool = False) -> Any:
    """``x`` with numpy scalars and arrays made plain Python (msgpack-able); with
    ``json_safe`` also non-finite floats as None (JSON has no NaN)."""
    if isinstance(x, Mapping):
        return {str(k): plain(v, json_safe) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [plain(v, json_safe) for v in x]
    if isinstance(x, np.ndarray):
        return plain(x.tolist(), json_safe)
    if isinstance(x, np.generic):
        x = x.item()
    if json_safe and isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def event_record(
    stamp: float, kind: str, text: str, data: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """One events-log record ``{stamp, kind, text, data}`` (ValueError for a bad field)."""
    if isinstance(stamp, bool) or not isinstance(stamp, int | float) or not math.isfinite(stamp):
        raise ValueError(f"event stamp {stamp!r} is not a finite number of seconds")
    if not isinstance(kind, str) or not kind:
        raise ValueError(f"event kind {kind!r} is not a non-empty string")
    if not isinstance(text, str):
        raise ValueError(f"event text {text!r} is not a string")
    return {
        "stamp": float(stamp),
        "kind": kind,
        "text": text,
        "data": plain(dict(data or {}), json_safe=True),
    }


def append_event(
    path: str | Path, stamp: float, kind: str, text: str, data: Mapping[str, Any] | None = None
) -> None:
    """Append one record to the events log at ``path`` (one ``write``, then fsync)."""
    line = json.dumps(event_record(stamp, kind, text, data), separators=(",", ":"))
    append_line(path, line)
