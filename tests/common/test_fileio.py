"""Atomic writes: the target is replaced whole or not at all."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from common.fileio import atomic_write_bytes, atomic_write_json, atomic_write_text


def test_writes_and_replaces(tmp_path: Path) -> None:
    p = tmp_path / "sub" / "state.json"
    atomic_write_json(p, {"a": 1})
    assert json.loads(p.read_text()) == {"a": 1}
    atomic_write_text(p, "second")
    assert p.read_text() == "second"
    assert [x.name for x in p.parent.iterdir()] == ["state.json"]  # no temp files left


def test_failure_keeps_the_old_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    p = tmp_path / "state.bin"
    atomic_write_bytes(p, b"old")

    def boom(fd: int) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(os, "fsync", boom)
    with pytest.raises(OSError, match="disk full"):
        atomic_write_bytes(p, b"new")
    assert p.read_bytes() == b"old"
    assert [x.name for x in tmp_path.iterdir()] == ["state.bin"]


def test_json_refuses_nan_and_changes_nothing(tmp_path: Path) -> None:
    p = tmp_path / "s.json"
    atomic_write_json(p, {"x": 1.0})
    with pytest.raises(ValueError):
        atomic_write_json(p, {"x": float("nan")})
    assert json.loads(p.read_text()) == {"x": 1.0}


@pytest.mark.parametrize("kind", ["symlink", "fifo", "folder", "device"])
def test_anything_but_a_regular_file_is_refused_and_left_alone(tmp_path: Path, kind: str) -> None:
    from common.fileio import NotRegularFileError, append_line

    target = tmp_path / "out.json"
    real = tmp_path / "real.txt"
    real.write_text("precious")
    if kind == "symlink":
        target.symlink_to(real)
    elif kind == "fifo":
        os.mkfifo(target)
    elif kind == "folder":
        target.mkdir()
    else:
        target = Path("/dev/null")  # as root, a rename would replace the device node
    before = os.lstat(target)
    with pytest.raises(NotRegularFileError, match="not a regular file"):
        atomic_write_json(target, {"a": 1})
    with pytest.raises(NotRegularFileError):
        append_line(target, "x")
    after = os.lstat(target)
    assert (after.st_mode, after.st_ino) == (before.st_mode, before.st_ino)
    assert real.read_text() == "precious"
    leftovers = [p.name for p in target.parent.iterdir() if p.name.startswith(".out.json.")]
    assert leftovers == []
