"""``asv sim ...``: simulator tools.

    asv sim render [--scenario FILE] [--n N] [--seed S] [--near-shore F] -o DIR
    asv sim stereo [--scenario FILE] [--n N] [--seed S] [--pose X,Y,YAW_DEG] [--fps F]
                -o FILE.mkv|DIR        (a side-by-side recording: :mod:`sim.stereo_video`)
    asv sim run POLICY --sim [--scenario FILE] [--time-scale N] [--report DIR]
                [--dashboard HOST:PORT] [--services a,b,...] [--timeout S] [--tiles F]
                (also ``asv mission run``: :mod:`sim.mission`)

``render`` writes ``N`` stereo frames of the scenario's lake from poses along the mission
graph's edges and near its shore (a fraction ``F``, default 0.5), for training sets and
inspection: ``left_NNNN.png``, ``right_NNNN.png`` (BGR), ``depth_NNNN.npy`` (float32
metres, NaN = no depth), ``mask_NNNN.png`` (255 = water, the true mask of the left
image), and ``frames.json`` (pose and camera intrinsics per frame). Every file is
written atomically; a bad scenario (its file, or a lake that cannot be built from it: a
missing graph, an ``[edges]`` id out of range, ...) or flag is refused (exit 2, one line)
before anything is written.

``stereo`` writes a side-by-side stereo recording (a lossless video, or a folder of
``sbs_NNNN.png``) and the poses beside it, for ``asv run camera --source``.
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

from common.cli import Bounds, check_flags
from common.config import ConfigError
from common.fileio import atomic_write_bytes, atomic_write_json
from mission.policy import Policy
from sim.camera import StereoCamera, poses_along_edges, poses_near_shore
from sim.mission import SERVICES, MissionRunError, run_mission, summary
from sim.scenario import load_scenario
from sim.world import World, build_world, lake_of

RENDER_FLAGS: dict[str, Bounds] = {
    "--n": {"ge": 1, "integer": True},
    "--near-shore": {"ge": 0, "le": 1},
}
STEREO_FLAGS: dict[str, Bounds] = {"--n": {"ge": 1, "integer": True}, "--fps": {"gt": 0}}
MISSION_FLAGS: dict[str, Bounds] = {
    "--time-scale": {"gt": 0, "le": 16},
    "--timeout": {"gt": 0},
}
"""The bounds of ``asv mission run``'s numeric flags (``--time-scale``: what the stack keeps
up with at most; ``asv demo`` runs its mission within them too)."""


def _png(img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def render(
    scenario: str | None,
    n: int,
    out: Path,
    seed: int = 0,
    near_shore: float = 0.5,
    world: World | None = None,
) -> dict:
    """Render ``n`` frames into ``out``; returns the frames.json document. ``world``: the
    scenario's world when already built (else it is built here)."""
    world = world if world is not None else build_world(load_scenario(scenario))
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
    st = sub.add_parser("stereo", help="write a side-by-side stereo video or image sequence")
    st.add_argument("--scenario", default=None, help="scenario TOML (default: bundled example)")
    st.add_argument("--n", type=int, default=50, help="number of frames")
    st.add_argument("--seed", type=int, default=0, help="seed of the near-shore poses")
    st.add_argument("--pose", default=None, help="X,Y,YAW_DEG (ENU m, deg): a still boat, n times")
    st.add_argument("--fps", type=float, default=5.0, help="frame rate written into a video")
    st.add_argument("-o", "--out", type=Path, required=True, help=".mkv/.avi/.mp4 or a folder")
    m = sub.add_parser("run", help="execute a policy against the simulator (asv mission run)")
    m.add_argument("policy", type=Path, help="policy file (*.policy.json)")
    m.add_argument("--sim", action="store_true", help="against the simulator (the only way yet)")
    m.add_argument("--scenario", default="example", help="scenario TOML (default: example)")
    m.add_argument(
        "--time-scale",
        type=float,
        default=2.0,
        help="clock s per wall s (2: what the whole stack keeps up with on 2 cores)",
    )
    m.add_argument("--report", type=Path, default=Path("out/mission"), help="report folder")
    m.add_argument("--dashboard", default=None, help="webui HOST:PORT (default: a free port)")
    m.add_argument(
        "--services", default=",".join(SERVICES), help="onboard services (comma-separated)"
    )
    m.add_argument("--timeout", type=float, default=None, help="wall s before giving up")
    m.add_argument(
        "--tiles", type=Path, default=None, help="base map (.mbtiles) for the dashboard and report"
    )
    m.add_argument(
        "--record", action="store_true", help="record the whole bus into REPORT/log (MCAP)"
    )
    a = ap.parse_args(argv)
    if a.cmd == "run":
        return cmd_run(a)
    if a.cmd == "stereo":
        return cmd_stereo(a)
    try:
        check_flags(a, RENDER_FLAGS)
        world = build_world(load_scenario(a.scenario))  # a lake that cannot be built: refused
    except ConfigError as e:
        print(f"asv sim render: {e}", file=sys.stderr)
        return 2
    doc = render(a.scenario, a.n, a.out, a.seed, a.near_shore, world=world)
    print(f"wrote {len(doc['frames'])} frames to {a.out}", file=sys.stderr)
    return 0


def parse_pose(text: str) -> tuple[float, float, float]:
    """``X,Y,YAW_DEG`` → (x m, y m, yaw rad); ValueError naming the text."""
    parts = text.split(",")
    try:
        x, y, yaw = (float(p) for p in parts)
    except ValueError:
        raise ValueError(f"--pose {text!r}: expected X,Y,YAW_DEG (three numbers)") from None
    if not all(np.isfinite((x, y, yaw))):
        raise ValueError(f"--pose {text!r}: not finite")
    return x, y, float(np.radians(yaw))


def cmd_stereo(a: argparse.Namespace) -> int:
    """``asv sim stereo``: a rendered side-by-side recording (exit 2 on a refusal)."""
    from common.fileio import NotRegularFileError, check_target
    from sim.stereo_video import VIDEO_CODECS, write_stereo

    try:
        check_flags(a, STEREO_FLAGS)
        pose = parse_pose(a.pose) if a.pose else None
        if a.out.suffix.lower() in VIDEO_CODECS:
            check_target(a.out)
        elif a.out.exists() and not a.out.is_dir():
            raise ValueError(f"-o {a.out}: exists and is neither a folder nor a video")
        world = build_world(load_scenario(a.scenario))
    except (ConfigError, ValueError, NotRegularFileError) as e:
        print(f"asv sim stereo: {e}", file=sys.stderr)
        return 2
    if pose is not None and not world.is_water(np.array([pose[0]]), np.array([pose[1]]))[0]:
        print(f"asv sim stereo: --pose {a.pose}: the boat would be on land", file=sys.stderr)
        return 2
    poses = [pose] * a.n if pose is not None else poses_near_shore(world, a.n, a.seed)
    doc = write_stereo(StereoCamera(world), poses, a.out, a.fps, a.scenario or "example")
    print(f"wrote {len(doc['frames'])} side-by-side frames to {a.out}", file=sys.stderr)
    return 0


def cmd_run(a: argparse.Namespace) -> int:
    """``asv sim run`` / ``asv mission run``: exit 0 only when the mission completed."""
    from mission.policy import PolicyError

    services = [s.strip() for s in a.services.split(",") if s.strip()]
    unknown = sorted(set(services) - set(SERVICES))
    if unknown or "executor" not in services:
        why = f"unknown services {unknown}" if unknown else "the executor is needed"
        print(f"asv mission run: {why} (known: {', '.join(SERVICES)})", file=sys.stderr)
        return 2
    if not a.sim:
        print(
            "asv mission run: only --sim runs here; on the boat the stack runs under `asv up` "
            "or systemd and the mission is started from the dashboard",
            file=sys.stderr,
        )
        return 2
    if a.tiles is not None and not a.tiles.is_file():
        print(f"asv mission run: --tiles {a.tiles}: no such file", file=sys.stderr)
        return 2
    try:
        check_flags(a, MISSION_FLAGS)
        Policy.load(a.policy)
        lake_of(load_scenario(None if a.scenario == "example" else a.scenario))
    except (PolicyError, ConfigError, OSError) as e:
        print(f"asv mission run: {e}", file=sys.stderr)
        return 2
    try:
        res = run_mission(
            a.policy,
            a.report,
            scenario=a.scenario,
            time_scale=a.time_scale,
            services=services,
            timeout_s=a.timeout,
            dashboard=a.dashboard,
            tiles=a.tiles,
            record=a.record,
        )
    except MissionRunError as e:
        print(f"asv mission run: {e}", file=sys.stderr)
        return 1
    print(summary(res))
    return 0 if res.report.get("completed") else 1


if __name__ == "__main__":
    sys.exit(main())
