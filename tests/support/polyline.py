"""Polyline geometry for closed-loop tests (computed here, independent of the code under
test)."""

from __future__ import annotations

import numpy as np


def dist_and_progress(path: np.ndarray, p: np.ndarray) -> tuple[float, float]:
    """Distance (m) from the point ``p`` to the polyline ``path`` (n×2) and the arc length
    (m) of its closest point."""
    a, b = path[:-1], path[1:]
    ab = b - a
    L = np.hypot(ab[:, 0], ab[:, 1])
    t = np.clip(((p - a) * ab).sum(1) / np.maximum(L * L, 1e-12), 0, 1)
    q = a + t[:, None] * ab
    d = np.hypot(*(q - p).T)
    i = int(np.argmin(d))
    return float(d[i]), float(np.concatenate([[0.0], np.cumsum(L)])[i] + t[i] * L[i])
