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
