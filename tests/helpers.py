"""Test helpers shared by the suites (importable as ``helpers``: tests/ is on pythonpath)."""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

T = TypeVar("T")
ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_port(port: int, timeout: float = 10.0) -> None:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise TimeoutError(f"nothing listens on 127.0.0.1:{port} after {timeout} s")


def wait_for(pred: Callable[[], T], timeout: float = 5.0, step: float = 0.02) -> T:
    """Poll ``pred()`` until true or ``timeout``; returns the last value."""
    t_end = time.monotonic() + timeout
    while True:
        v = pred()
        if v or time.monotonic() > t_end:
            return v
        time.sleep(step)


def child_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("ASV_")}
    env["PYTHONUNBUFFERED"] = "1"
    env.update(extra)
    return env


def run_asv(*args: str, env: dict[str, str] | None = None, timeout: float = 60.0):  # noqa: ANN201
    """Run ``asv ARGS`` (this interpreter) to completion; the CompletedProcess, text mode."""
    import subprocess
    import sys

    return subprocess.run(
        [sys.executable, "-m", "common.cli", *args],
        env=env if env is not None else child_env(),
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )
