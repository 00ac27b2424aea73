"""Atomic file writes (DESIGN "Files": temp file, fsync, rename).

A reader never sees a half-written file: the data goes to a temporary file in
the same folder, is flushed and fsync'ed, then renamed over the target (an
atomic replace on POSIX), and the folder is fsync'ed so the rename survives a
power cut. Logs are appended a whole line per ``write`` (:func:`append_line`), so a
crash loses at most the line being written. Only a regular file (or nothing) is ever
replaced or appended to: a symlink, FIFO, device node, socket or folder at the target is
refused with :class:`NotRegularFileError` (``-o /dev/null`` as root would otherwise
replace ``/dev/null``).
"""

from __future__ import annotations

import contextlib
import json
import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any


class NotRegularFileError(OSError):
    """The target exists and is not a regular file (a symlink, FIFO, device, ...)."""


_KINDS = (
    (stat.S_ISLNK, "a symbolic link"),
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISFIFO, "a FIFO"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def check_target(path: str | Path) -> None:
    """Refuse (:class:`NotRegularFileError`, naming what it is) a ``path`` that exists and
    is not a regular file; an absent path or a regular file passes."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    if stat.S_ISREG(st.st_mode):
        return
    what = next((name for test, name in _KINDS if test(st.st_mode)), "not a regular file")
    raise NotRegularFileError(f"refusing to write {path}: it is {what}, not a regular file")


@contextlib.contextmanager
def atomic_target(
    path: str | Path, suffix: str = ".tmp", mode: int | None = None
) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` for a writer (rasterio, matplotlib, ...) to
    fill; on success it is fsync'ed, given the umask's permissions (or ``mode``, e.g. 0o600
    for a secret: the temporary file is created 0600, so it is never readable by others)
    and renamed over ``path``; on any error it is removed and ``path`` is left as it was.
    A ``path`` that is not a regular file is refused (:func:`check_target`), before and
    again just before the rename."""
    p = Path(path)
    check_target(p)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{p.name}.", suffix=suffix, dir=p.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        with tmp.open("rb") as f:
            os.fsync(f.fileno())
        if mode is None:
            umask = os.umask(0)
            os.umask(umask)
            mode = 0o666 & ~umask
        os.chmod(tmp, mode)
        check_target(p)
        os.replace(tmp, p)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    fsync_dir(p.parent)


def fsync_dir(folder: Path) -> None:
    """fsync a folder (a new file's name in it is durable); silently skipped where a
    folder cannot be opened."""
    try:
        dfd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


def atomic_write_bytes(path: str | Path, data: bytes, mode: int | None = None) -> Path:
    """Write ``data`` to ``path`` atomically (permissions ``mode``, default the umask's);
    returns the path."""
    with atomic_target(path, mode=mode) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def atomic_write_text(path: str | Path, text: str, mode: int | None = None) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically (permissions as ``atomic_write_bytes``)."""
    return atomic_write_bytes(path, text.encode("utf-8"), mode=mode)


def atomic_write_json(path: str | Path, obj: Any, indent: int | None = 1) -> Path:
    """Write ``obj`` as JSON (NaN/inf refused: JSON has no such numbers) atomically."""
    return atomic_write_text(path, json.dumps(obj, indent=indent, allow_nan=False) + "\n")


def append_line(path: str | Path, line: str, fsync: bool = True) -> None:
    """Append ``line`` and a newline to ``path`` (created with its folder) in one
    ``write`` loop on an ``O_APPEND`` descriptor, then fsync unless ``fsync`` is false.
    Only a regular file is appended to (:func:`check_target`; the open does not follow a
    symlink either)."""
    p = Path(path)
    check_target(p)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(p, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK, 0o666)
    try:
        view = memoryview((line + "\n").encode("utf-8"))
        while view:
            view = view[os.write(fd, view) :]
        if fsync:
            os.fsync(fd)
    finally:
        os.close(fd)


def read_if_exists(path: str | Path) -> bytes | None:
    """The bytes of ``path``, None when it does not exist (other OSErrors propagate)."""
    try:
        return Path(path).read_bytes()
    except FileNotFoundError:
        return None


def state_dir(service: str) -> Path:
    """A service's default state folder: ``$XDG_STATE_HOME/asv-nav/<service>``
    (``~/.local/state/asv-nav/<service>`` without the variable)."""
    base = os.environ.get("XDG_STATE_HOME") or str(Path("~/.local/state").expanduser())
    return Path(base) / "asv-nav" / service
