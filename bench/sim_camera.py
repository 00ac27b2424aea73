"""Simulated stereo camera benchmark (no arguments; JSON on stdout, logs on stderr).

Renders stereo frames of the bundled example scenario (``sim/camera.py``) from 60 poses
(three quarters near the shore, a quarter along the mission graph's edges) and times,
per frame, what the simulator does at each camera tick: both views, the left depth and
the water mask, and JPEG encoding of both images. Keys: ``frame_ms_p50`` (target
<= 15 ms: 20 frames a second at 4x real time), ``frame_ms_p90``, ``frame_ms_max``,
``render_ms_p50`` (without JPEG), ``jpeg_ms_p50`` (both images), ``n_frames``,
``setup_s`` (world + textures, once), and ``left_only_ms_p50``: the left view, its depth
and mask and its JPEG, what a tick costs while nothing subscribes to ``camera/right``
(``sim/node.py``: a mission stack).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sim.camera import StereoCamera, poses_along_edges, poses_near_shore  # noqa: E402
from sim.scenario import load_scenario  # noqa: E402
from sim.world import build_world  # noqa: E402

N = 60


def main() -> int:
    t0 = time.perf_counter()
    world = build_world(load_scenario())
    cam = StereoCamera(world)
    setup = time.perf_counter() - t0
    poses = poses_near_shore(world, 3 * N // 4, 1) + poses_along_edges(world, N // 4, 1)
    cam.render(*poses[0])  # warm-up (allocations, OpenCV thread pool)
    total, render, jpeg, left_only = [], [], [], []
    for p in poses:
        a = time.perf_counter()
        f = cam.render(*p)
        b = time.perf_counter()
        cam.encode(f.left)
        cam.encode(f.right)
        c = time.perf_counter()
        cam.encode(cam.render(*p, right=False).left)
        d = time.perf_counter()
        total.append(c - a)
        render.append(b - a)
        jpeg.append(c - b)
        left_only.append(d - c)
    ms = lambda xs, q: round(1000 * float(np.percentile(xs, q)), 2)  # noqa: E731
    out = {
        "frame_ms_p50": ms(total, 50),
        "frame_ms_p90": ms(total, 90),
        "frame_ms_max": ms(total, 100),
        "render_ms_p50": ms(render, 50),
        "jpeg_ms_p50": ms(jpeg, 50),
        "left_only_ms_p50": ms(left_only, 50),
        "n_frames": len(poses),
        "setup_s": round(setup, 2),
    }
    print(
        f"{len(poses)} frames, p50 {out['frame_ms_p50']} ms (left only "
        f"{out['left_only_ms_p50']} ms)",
        file=sys.stderr,
    )
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
