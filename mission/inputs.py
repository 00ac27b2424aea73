"""Shared checks of the mission planner's inputs: bad input is refused with one line naming
it, before anything is written (issue 22).

* :func:`read_json` / :func:`parse_json`: the JSON loader of the mission files (graphs,
  benchmark lines, policies, target GeoJSON). JSON has no NaN or Infinity, and nesting
  deeper than :data:`MAX_JSON_DEPTH` levels is refused: a mission file is a handful of
  levels deep, and a file nested 100 000 deep would otherwise end in a RecursionError in
  the parser (or, a little less deep, later in a deep copy or the schema check).
* :func:`check_output_file` / :func:`check_output_dir`: an ``-o`` target the command could
  not write (a folder where a file goes, a file where a folder goes, a parent that is not
  a folder or not writable) is refused before the work starts.
* :func:`check_seconds` and :func:`check_count`: numeric options (a time limit must be a
  number of seconds > 0, ``inf`` meaning none; a count an integer in range).

Each raises :class:`InputError` (a ``ValueError``) with a one-line message; callers wrap
it in their own error type or print it after the command's name.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, NoReturn

from common.fileio import NotRegularFileError, check_target

MAX_JSON_DEPTH = 64
"""Deepest nesting of arrays and objects accepted in a mission JSON file (the top level is
depth 1; a policy or a graph is at most 6 deep)."""


class InputError(ValueError):
    """An input the mission commands refuse; the message (one line) names it."""


# --------------------------------------------------------------------------- JSON


def _reject_constant(name: str) -> NoReturn:
    """``json.loads`` hook: Python would accept NaN / Infinity, JSON has no such numbers."""
    raise InputError(f"{name} is not valid JSON")


def _too_deep() -> InputError:
    return InputError(f"JSON nested deeper than {MAX_JSON_DEPTH} levels")


def json_depth_exceeds(value: Any, limit: int) -> bool:
    """True when ``value`` (parsed JSON) nests arrays/objects more than ``limit`` deep.

    Iterative, so it cannot itself run out of stack.
    """
    stack: list[tuple[Any, int]] = [(value, 1)]
    while stack:
        v, depth = stack.pop()
        children = v.values() if isinstance(v, dict) else v if isinstance(v, list) else None
        if children is None:
            continue
        if depth > limit:
            return True
        stack.extend((c, depth + 1) for c in children if isinstance(c, dict | list))
    return False


def parse_json(text: str) -> Any:
    """JSON text to a Python value.

    Raises:
        InputError: a syntax error (with its position), NaN / Infinity, an integer too long
            to convert, or nesting deeper than :data:`MAX_JSON_DEPTH`.
    """
    try:
        value = json.loads(text, parse_constant=_reject_constant)
    except InputError:
        raise
    except json.JSONDecodeError as exc:
        raise InputError(
            f"not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})"
        ) from exc
    except RecursionError:
        raise _too_deep() from None
    except ValueError as exc:  # e.g. an integer literal beyond sys.get_int_max_str_digits()
        raise InputError(f"not valid JSON ({exc})") from exc
    if json_depth_exceeds(value, MAX_JSON_DEPTH):
        raise _too_deep()
    return value


def read_text(path: str | Path) -> str:
    """The UTF-8 text of ``path``; InputError for a missing, unreadable or non-UTF-8 file
    (a folder included)."""
    p = Path(path)
    try:
        return p.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot read ({exc.strerror or exc})") from exc
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text ({exc.reason} at byte {exc.start})") from exc


def read_json(path: str | Path) -> Any:
    """:func:`parse_json` of :func:`read_text`; the message does not repeat the path."""
    return parse_json(read_text(path))


# --------------------------------------------------------------------------- outputs


def _check_writable_parent(p: Path, flag: str) -> None:
    """The nearest existing ancestor of ``p`` must be a folder we may create entries in
    (the writers create any missing folders below it)."""
    parent = p.absolute().parent
    while not os.path.lexists(parent) and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise InputError(f"{flag} {p}: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(f"{flag} {p}: cannot create anything in {parent} (permission denied)")


def check_output_file(path: str | Path, flag: str = "-o") -> Path:
    """``path`` as a Path if a file can be written there: absent or a regular file, under a
    writable folder. InputError naming ``flag`` otherwise (a folder, a symlink, ...)."""
    p = Path(path)
    _check_writable_parent(p, flag)
    try:
        check_target(p)
    except NotRegularFileError as exc:
        raise InputError(f"{flag}: {exc}") from exc
    except OSError as exc:  # e.g. a parent that is a file
        raise InputError(f"{flag} {p}: {exc.strerror or exc}") from exc
    return p


def check_output_dir(path: str | Path, flag: str = "-o") -> Path:
    """``path`` as a Path if it is a writable folder or can be created as one. InputError
    naming ``flag`` otherwise (an existing file, a parent that is a file, ...)."""
    p = Path(path)
    if os.path.lexists(p):
        if not p.is_dir():
            raise InputError(f"{flag} {p}: exists and is not a folder")
        if not os.access(p, os.W_OK | os.X_OK):
            raise InputError(f"{flag} {p}: cannot write in this folder (permission denied)")
        return p
    _check_writable_parent(p, flag)
    return p


# --------------------------------------------------------------------------- numbers


def check_seconds(value: float | None, flag: str) -> float | None:
    """A time limit option: a number of seconds > 0, returned as a float, or ``None`` for
    no limit (``None`` or ``inf`` given). NaN, zero and negative values are refused."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputError(f"{flag} {value!r}: not a number of seconds")
    if not value > 0:  # NaN included
        raise InputError(f"{flag} {value:g}: must be a number of seconds > 0")
    return None if math.isinf(value) else float(value)


def check_count(value: int | None, flag: str, minimum: int = 0) -> int | None:
    """An integer option: ``None`` (unset) or an int >= ``minimum``."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int):
        raise InputError(f"{flag} {value!r}: not an integer")
    if value < minimum:
        raise InputError(f"{flag} {value}: must be >= {minimum}")
    return value


__all__ = [
    "MAX_JSON_DEPTH",
    "InputError",
    "check_count",
    "check_output_dir",
    "check_output_file",
    "check_seconds",
    "json_depth_exceeds",
    "parse_json",
    "read_json",
    "read_text",
]
