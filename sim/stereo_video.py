"""Rendered stereo recordings: the simulator's camera written as a side-by-side video or
image sequence, the camera service's file sources (``asv run camera --source``).

    asv sim stereo -o shore.mkv [--scenario F] [--n N] [--pose X,Y,YAW_DEG] [--fps 5]
    asv sim stereo -o frames/  ...

Each frame is the left image | the right image side by side (BGR, 2 W x H), as a ZED
without its SDK gives them over UVC. A video goes through OpenCV's FFmpeg writer:
``.mkv`` / ``.avi`` in FFV1 (lossless: the stereo matching sees what the renderer made),
``.mp4`` in MPEG-4 part 2 (lossy; warned). A folder gets ``sbs_NNNN.png``. Beside it a
JSON document (``<video>.json``, or ``frames.json`` in the folder) records the scenario,
the intrinsics and every frame's pose (ENU m, yaw rad), so that a test can re-render the
exact depth of any frame. Poses: ``n`` times the one ``pose`` (a still boat), else ``n``
near-shore poses drawn with ``seed`` (:func:`sim.camera.poses_near_shore`).
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from common.fileio import atomic_target, atomic_write_bytes, atomic_write_json
from sim.camera import StereoCamera

log = logging.getLogger("asv.sim.stereo")
VIDEO_CODECS = {".mkv": "FFV1", ".avi": "FFV1", ".mp4": "mp4v"}
"""Container suffix → FourCC (FFV1 lossless; mp4v lossy)."""


def side_by_side(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """One 2W x H BGR image: ``left`` then ``right``."""
    return np.ascontiguousarray(np.concatenate([left, right], axis=1))


def sidecar(out: Path) -> Path:
    """Where the poses of recording ``out`` are written."""
    return out / "frames.json" if out.suffix.lower() not in VIDEO_CODECS else Path(f"{out}.json")


def write_stereo(
    cam: StereoCamera,
    poses: Sequence[tuple[float, float, float]],
    out: Path,
    fps: float = 5.0,
    scenario: str = "",
    progress: bool = True,
) -> dict:
    """Render ``poses`` with ``cam`` into the recording ``out`` (a video by suffix, else a
    folder); returns the JSON document written beside it. ValueError for no poses or a
    video the writer cannot open."""
    if not poses:
        raise ValueError("no poses to render")
    c = cam.cfg
    doc = {
        "scenario": scenario or "example",
        "layout": "side-by-side",
        "camera": {**c.intrinsics(), "height_m": c.height_m},
        "fps": fps,
        "frames": [],
    }
    video = out.suffix.lower() in VIDEO_CODECS
    it = tqdm(poses, desc="stereo", unit="frame", file=sys.stderr, disable=not progress)
    if video:
        four = VIDEO_CODECS[out.suffix.lower()]
        if four != "FFV1":
            log.warning("%s: %s is lossy; stereo matching prefers .mkv (FFV1)", out, four)
        out.parent.mkdir(parents=True, exist_ok=True)
        with atomic_target(out, suffix=out.suffix) as tmp:
            w = cv2.VideoWriter(
                str(tmp), cv2.VideoWriter_fourcc(*four), float(fps), (2 * c.width, c.height)
            )
            if not w.isOpened():
                raise ValueError(f"{out}: OpenCV cannot write {four} video here")
            try:
                for i, (x, y, yaw) in enumerate(it):
                    f = cam.render(x, y, yaw)
                    w.write(side_by_side(f.left, f.right))
                    doc["frames"].append({"i": i, "x": x, "y": y, "yaw": yaw})
            finally:
                w.release()
    else:
        out.mkdir(parents=True, exist_ok=True)
        for i, (x, y, yaw) in enumerate(it):
            f = cam.render(x, y, yaw)
            ok, buf = cv2.imencode(".png", side_by_side(f.left, f.right))
            if not ok:
                raise RuntimeError("PNG encoding failed")
            atomic_write_bytes(out / f"sbs_{i:04d}.png", buf.tobytes())
            doc["frames"].append({"i": i, "x": x, "y": y, "yaw": yaw})
    atomic_write_json(sidecar(out), doc)
    return doc
