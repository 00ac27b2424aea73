"""The executor's state file (DESIGN "Files": JSON written atomically on every change).

A restarted executor resumes from this file, so it must never be half-written and must
never be applied to a policy other than the one it was written for. The file is one JSON
object::

    {"version": 1, "policy_sha256": "<64 hex digits>", "state": {...}}

``state`` is the executor's own dictionary (JSON values only; NaN and infinities are
refused), stored as given. :func:`save` writes it with :func:`common.fileio.atomic_write_json`
(temporary file, fsync, rename, folder fsync): a reader sees the old file or the new one.
:func:`load` refuses, with a :class:`StateFileError` saying why, a missing or unreadable
file, one that is not valid JSON or not of this layout, an unknown ``version``, and a state
written for a policy whose SHA-256 differs from the one given (both hashes named).
:func:`policy_hash` is the SHA-256 of a policy file's bytes.
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path
from typing import Any

from common.fileio import atomic_write_json

STATE_VERSION = 1
"""The layout version written by :func:`save`; :func:`load` refuses any other."""

_HEX64 = re.compile(r"[0-9a-f]{64}")


class StateFileError(ValueError):
    """An executor state file that cannot be written or must not be resumed; the message
    names the file and the reason."""


def policy_hash(path: str | Path) -> str:
    """SHA-256 (64 lowercase hex digits) of the bytes of the policy file at ``path``.
    Raises :class:`StateFileError` when the file cannot be read."""
    p = Path(path)
    h = hashlib.sha256()
    try:
        with p.open("rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
    except OSError as exc:
        raise StateFileError(f"cannot read the policy file {p}: {exc}") from exc
    return h.hexdigest()


def _check_hash(h: object, what: str) -> str:
    if not isinstance(h, str) or not _HEX64.fullmatch(h):
        raise StateFileError(f"{what} must be a SHA-256 of 64 lowercase hex digits, got {h!r}")
    return h


def save(path: str | Path, state: dict[str, Any], policy_hash: str) -> Path:
    """Write ``state`` (a JSON-serialisable dict) for the policy with SHA-256
    ``policy_hash`` to ``path`` atomically; returns the path. Raises
    :class:`StateFileError` when the state is not a dict or not JSON (NaN, inf, other
    types); the file is then left as it was."""
    _check_hash(policy_hash, "policy_hash")
    if not isinstance(state, dict):
        raise StateFileError(f"the executor state must be a dict, got {type(state).__name__}")
    doc = {"version": STATE_VERSION, "policy_sha256": policy_hash, "state": state}
    try:
        json.dumps(doc, allow_nan=False)  # refuse before touching the file
    except (TypeError, ValueError) as exc:
        raise StateFileError(f"cannot write the executor state {path}: {exc}") from exc
    return atomic_write_json(path, doc)


def load(path: str | Path, policy_hash: str) -> dict[str, Any]:
    """The state saved at ``path``, provided it was written for the policy with SHA-256
    ``policy_hash``; raises :class:`StateFileError` with the reason otherwise (module doc)."""
    _check_hash(policy_hash, "policy_hash")
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise StateFileError(f"no executor state file at {p}") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise StateFileError(f"cannot read the executor state file {p}: {exc}") from exc
    try:
        doc = json.loads(text)
    except ValueError as exc:
        raise StateFileError(f"corrupt executor state file {p}: not JSON ({exc})") from exc
    if not isinstance(doc, dict):
        raise StateFileError(f"corrupt executor state file {p}: not a JSON object")
    version = doc.get("version")
    if version != STATE_VERSION or isinstance(version, bool):
        raise StateFileError(
            f"executor state file {p} has version {version!r}; this executor reads version "
            f"{STATE_VERSION} only"
        )
    missing = [k for k in ("policy_sha256", "state") if k not in doc]
    if missing:
        raise StateFileError(f"corrupt executor state file {p}: missing {missing}")
    stored = doc["policy_sha256"]
    if not isinstance(stored, str) or not _HEX64.fullmatch(stored):
        raise StateFileError(f"corrupt executor state file {p}: policy_sha256 {stored!r}")
    if stored != policy_hash:
        raise StateFileError(
            f"executor state file {p} was written for the policy with sha256 {stored}, but "
            f"the policy given has sha256 {policy_hash}; refusing to resume it"
        )
    state = doc["state"]
    if not isinstance(state, dict):
        raise StateFileError(f"corrupt executor state file {p}: state is not a JSON object")
    return state
