"""Debian's chromium for the dashboard's browser tests and benchmark (Playwright drives it
through ``executable_path``; never a browser build Playwright downloads).

The flags: ``--no-sandbox`` (CI runs as root), no GPU, and no background networking,
component updates, sync or QUIC: a closed network refuses Chromium's own connections, and
nothing may leave the loopback (DESIGN "Bus": loopback only in tests and benches).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

CHROMIUM = Path("/usr/bin/chromium")
"""Where Debian's ``chromium`` package puts the browser (``make browser`` installs it)."""
CHROMIUM_ARGS = (
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)


def launch(playwright: Any) -> Any:
    """A headless Debian chromium from a started ``sync_playwright()``."""
    return playwright.chromium.launch(
        executable_path=str(CHROMIUM), headless=True, args=list(CHROMIUM_ARGS)
    )
