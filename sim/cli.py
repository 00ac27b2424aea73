"""``asv sim ...``: offline simulator tools.

    asv sim render [--scenario FILE] [--n N] [--seed S] [--near-shore F] -o DIR

``render`` writes ``N`` stereo frames of the scenario's lake from poses along the mission
graph's edges and near its shore (a fraction ``F``, default 0.5), for training sets and
inspection: ``left_NNNN.png``, ``right_NNNN.png`` (BGR), ``depth_NNNN.npy`` (float32
metres, NaN = no depth), ``mask_NNNN.png`` (255 = water, the true mask of the left
image), and ``frames.json`` (pose and camera intrinsics per frame). Every file is
written atomically; a bad scenario is refused (exit 2) before anything is written.
"""

from __future__ import annotations

import argparse
import io
import sys
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from common.config import ConfigError
from common.fileio import atomic_write_bytes, atomic_write_json
from sim.camera import StereoCamera, poses_along_edges, poses_near_shore
from sim.scenario import load_scenario
from sim.world import build_world


def _png(img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def render(scenario: str | None, n: int, out: Path, seed: int = 0, near_shore: float = 0.5):
    """Render ``n`` frames into ``out``; returns the frames.json document."""
    world = build_world(load_scenario(scenario))
    cam = StereoCamera(world)
    k = int(round(n * near_shore))
    poses = poses_near_shore(world, k, seed) + poses_along_edges(world, n - k, seed)
    c = cam.cfg
    doc = {
        "scenario": scenario or "example",
        "camera": {
            "width": c.width,
            "height": c.height,
            "fx": c.fx,
            "fy": c.fy,
            "cx": c.cx,
            "cy": c.cy,
            "baseline_m": c.baseline_m,
            "height_m": c.height_m,
        },
        "frames": [],
    }
    out.mkdir(parents=True, exist_ok=True)
    for i, (x, y, yaw) in enumerate(tqdm(poses, desc="render", unit="frame", file=sys.stderr)):
        f = cam.render(x, y, yaw)
        stem = f"{i:04d}"
        atomic_write_bytes(out / f"left_{stem}.png", _png(f.left))
        atomic_write_bytes(out / f"right_{stem}.png", _png(f.right))
        atomic_write_bytes(out / f"mask_{stem}.png", _png(f.water.astype(np.uint8) * 255))
        buf = io.BytesIO()
        np.save(buf, f.depth)
        atomic_write_bytes(out / f"depth_{stem}.npy", buf.getvalue())
        doc["frames"].append({"id": stem, "x": x, "y": y, "yaw": yaw})
    atomic_write_json(out / "frames.json", doc)
    return doc


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="asv sim", description="offline simulator tools")
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("render", help="write stereo frames, depth and water masks")
    r.add_argument("--scenario", default=None, help="scenario TOML (default: bundled example)")
    r.add_argument("--n", type=int, default=20, help="number of frames")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--near-shore", type=float, default=0.5, help="fraction of near-shore poses")
    r.add_argument("-o", "--out", type=Path, required=True, help="output folder")
    a = ap.parse_args(argv)
    if a.n < 1 or not 0.0 <= a.near_shore <= 1.0:
        print("asv sim render: --n must be >= 1 and --near-shore in [0, 1]", file=sys.stderr)
        return 2
    try:
        load_scenario(a.scenario)
    except ConfigError as e:
        print(f"asv sim render: {e}", file=sys.stderr)
        return 2
    doc = render(a.scenario, a.n, a.out, a.seed, a.near_shore)
    print(f"wrote {len(doc['frames'])} frames to {a.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
