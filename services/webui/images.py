"""Pictures the dashboard serves: the occupancy grid as a map overlay and the camera frame
with the waterline on it (issue 20). Pure: messages in, encoded bytes out (OpenCV).

Grid (``map/occupancy``, DESIGN: row = +y north, col = +x east; 0 free .. 255 occupied,
128 unknown) → an RGBA PNG, north up (image row 0 = the grid's north edge, so the rows are
flipped): free cells transparent, unknown grey at :data:`UNKNOWN_ALPHA`, occupied black with
an alpha that grows with the occupancy above unknown (a cell at 255 is opaque).

Camera (``camera/left`` JPEG) + ``perception/waterline`` → a JPEG with, per column, the
waterline row of a HIT column drawn in red and a FREE column (water up to the horizon)
marked green along the top edge; INVALID columns are left as they are. A waterline of
another width than the frame (a resolution change) is scaled to the frame's columns.
"""

from __future__ import annotations

import cv2
import numpy as np

from common.messages import CameraImage, OccupancyGrid, Waterline

UNKNOWN_ALPHA = 90
"""Alpha (0-255) of an unknown cell: the base map shows through."""
HIT_BGR = (0, 0, 255)
FREE_BGR = (0, 200, 0)


class ImageError(ValueError):
    """A message cannot be drawn (a camera payload that is not a JPEG)."""


def grid_rgba(grid: OccupancyGrid) -> np.ndarray:
    """The grid as an H×W×4 uint8 BGRA image (OpenCV order), north up."""
    prob = np.asarray(grid.prob, dtype=np.uint8)[::-1]  # row 0 = north
    out = np.zeros(prob.shape + (4,), dtype=np.uint8)
    unknown = prob == OccupancyGrid.UNKNOWN
    occ = prob > OccupancyGrid.UNKNOWN
    out[unknown] = (128, 128, 128, UNKNOWN_ALPHA)
    # occupied: black, alpha from UNKNOWN_ALPHA (just above unknown) to 255 (certain)
    frac = (prob[occ].astype(np.float32) - OccupancyGrid.UNKNOWN) / (255 - OccupancyGrid.UNKNOWN)
    out[occ, 3] = np.clip(UNKNOWN_ALPHA + frac * (255 - UNKNOWN_ALPHA), 0, 255).astype(np.uint8)
    return out


def grid_png(grid: OccupancyGrid) -> bytes:
    """:func:`grid_rgba` encoded as PNG."""
    ok, buf = cv2.imencode(".png", grid_rgba(grid))
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 BGRA image
        raise ImageError("PNG encoding failed")
    return buf.tobytes()


def camera_with_waterline(
    frame: CameraImage, waterline: Waterline | None, quality: int = 80
) -> bytes:
    """The frame as JPEG with the waterline drawn (see the module docstring)."""
    img = cv2.imdecode(np.frombuffer(frame.jpeg, dtype=np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise ImageError(f"camera frame of {len(frame.jpeg)} bytes is not a JPEG")
    if waterline is not None and len(waterline.state):
        h, w = img.shape[:2]
        n = len(waterline.state)
        cols = np.arange(w)
        src = np.minimum((cols * n) // w, n - 1)  # frame column → waterline column
        state = np.asarray(waterline.state)[src]
        rows = np.asarray(waterline.rows, dtype=np.int64)[src] * h // max(frame.height, 1)
        hit = (state == Waterline.HIT) & (rows >= 0) & (rows < h)
        thick = max(1, h // 160)
        for d in range(-thick, thick + 1):
            r = np.clip(rows[hit] + d, 0, h - 1)
            img[r, cols[hit]] = HIT_BGR
        img[: max(2, h // 60), cols[state == Waterline.FREE]] = FREE_BGR
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover
        raise ImageError("JPEG encoding failed")
    return buf.tobytes()
