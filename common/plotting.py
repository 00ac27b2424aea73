"""Matplotlib for the project's pictures: headless (the Agg backend), saved atomically.

Every PNG the project writes (mission reports, campaign plots, track pictures) goes
through :func:`save_png`, so a picture on disk is whole or absent (DESIGN "files":
state written atomically) and the figure's memory is freed even when saving fails.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from common.fileio import atomic_target


def pyplot() -> Any:
    """``matplotlib.pyplot`` on the Agg backend (no display needed), imported when needed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_png(fig: Any, path: str | Path, dpi: int) -> Path:
    """Write ``fig`` to ``path`` as a PNG of ``dpi`` atomically and close it; the path."""
    plt = pyplot()
    try:
        with atomic_target(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=dpi, format="png")
    finally:
        plt.close(fig)
    return Path(path)
