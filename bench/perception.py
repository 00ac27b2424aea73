"""Perception benchmark (no arguments; JSON on stdout, logs on stderr; well under 2 minutes).

Renders 60 frames of the bundled example scenario with the simulated stereo camera
(``sim/camera.py``; poses near the shore and along the mission graph's edges) and times,
per frame, the waterline pipeline the perception node runs after segmentation, on the
frame's true water mask and its stereo-like depth: extraction (s = 5), RANSAC, the
per-column Kalman filter and the projection to boat FLU points (the frames are fed in
sequence, four passes). Keys:

* ``waterline_ms_p50``, ``waterline_ms_p99``: that pipeline per frame (ms);
* ``seg_fps``: :class:`services.perception.segment.Segmenter` inference (batch 1, 2 torch
  threads, at the model's input size, resizing included) on the rendered left images;
  null with ``seg_note`` when the model or its weights are absent; ``seg_ms_p50``;
* ``hit_fraction``: share of HIT columns over all frames; ``n_frames``, ``setup_s``.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from services.perception.projection import (  # noqa: E402
    CameraExtrinsics,
    ProjectionConfig,
    far_to_free,
    project_cfg,
)
from services.perception.waterline import HIT, WaterlineFilter  # noqa: E402
from sim.camera import StereoCamera, poses_along_edges, poses_near_shore  # noqa: E402
from sim.scenario import load_scenario  # noqa: E402
from sim.world import build_world  # noqa: E402

N = 60
PASSES = 4
SEG_RUNS = 20


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def seg_bench(frames: list) -> dict:
    try:
        from services.perception.model import DEFAULT_WEIGHTS
        from services.perception.segment import Segmenter
    except ImportError as e:
        return {"seg_fps": None, "seg_ms_p50": None, "seg_note": f"no model: {e}"}
    if not Path(DEFAULT_WEIGHTS).is_file():
        return {"seg_fps": None, "seg_ms_p50": None, "seg_note": f"no weights {DEFAULT_WEIGHTS}"}
    seg = Segmenter.load(DEFAULT_WEIGHTS, threads=2)
    imgs = [f.left for f in frames]
    for img in imgs[:3]:
        seg.predict(img)  # warm-up
    ts = []
    for i in range(SEG_RUNS):
        t0 = time.perf_counter()
        seg.predict(imgs[i % len(imgs)])
        ts.append(time.perf_counter() - t0)
    p50 = float(np.median(ts))
    return {
        "seg_fps": round(1.0 / p50, 1),
        "seg_ms_p50": round(1000 * p50, 2),
        "seg_note": f"input {getattr(seg, 'input_size', '?')}, batch 1, 2 threads",
    }


def main() -> int:
    t0 = time.perf_counter()
    world = build_world(load_scenario())
    cam = StereoCamera(world)
    poses = poses_near_shore(world, 3 * N // 4, 1) + poses_along_edges(world, N // 4, 1)
    frames = [cam.render(*p) for p in poses]
    setup = time.perf_counter() - t0
    log(f"{len(frames)} frames rendered in {setup:.1f} s")
    c = cam.cfg
    K = (c.fx, c.fy, c.cx, c.cy)
    ext = CameraExtrinsics(height_m=c.height_m, forward_m=c.forward_m)
    pcfg = ProjectionConfig()
    flt = WaterlineFilter()
    depths = [f.depth.astype(np.float16) for f in frames]  # as it travels on the bus
    flt.update(frames[0].water)  # warm-up
    ts, hits, cols = [], 0, 0
    for _ in range(PASSES):
        flt.reset()
        for f, d in zip(frames, depths, strict=True):
            a = time.perf_counter()
            rows, state = flt.update(f.water)
            pts = project_cfg(rows, state, d, K, ext, pcfg)
            state = far_to_free(state, pts)
            ts.append(time.perf_counter() - a)
            hits += int((state == HIT).sum())
            cols += state.size
    ms = lambda q: round(1000 * float(np.percentile(ts, q)), 3)  # noqa: E731
    out = {
        "waterline_ms_p50": ms(50),
        "waterline_ms_p99": ms(99),
        "n_frames": len(frames),
        "n_timed": len(ts),
        "hit_fraction": round(hits / cols, 3),
        "setup_s": round(setup, 2),
    }
    out.update(seg_bench(frames))
    log(f"waterline p50 {out['waterline_ms_p50']} ms, seg_fps {out['seg_fps']}")
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
