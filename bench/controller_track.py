"""Path tracking speed on the demo's scenario: how much of the asked speed the boat makes.

What it measures
    The closed loop of ``bench/controller_vfb.py`` (simulator at 50 Hz with the MAVLink
    autopilot emulator on loopback UDP → the vehicle bridge's classes → the controller
    node stepped at 10 Hz, lock-step on a simulated clock, deterministic) on
    ``sim/scenarios/example.toml`` — the bundled scenario ``asv demo`` runs: a 3 m/s
    westerly gusting 1 m/s, GPS sigma 0.7 m (tau 30 s), sigma 3 m under the trees at the
    launch. From the launch the boat follows a straight 80 m leg out (heading 28 deg, the
    way to T4: tail wind) and one back (208 deg: head wind) at the 0.8 m/s speed hint.
    Per controller setting (``SETTINGS``) and leg, over the samples from 10 m of progress
    to 10 m before the end:

    * ``progress_mps``: along-path progress of the *true* position per second;
    * ``omega_cmd_std``: standard deviation of the commanded turn rate (rad/s; a
      straight leg needs ~0);
    * ``cross_track_rms_m``: RMS distance of the true position to the path (it
      includes the receiver's error, which no controller can see: ~0.7 m here);
    * ``common_thrust_mean``: mean of (left + right) / 2, the part of the thrust that
      drives the boat forward (the differential takes its room first:
      ``thrust_model`` saturation).

    Settings: ``current`` (the defaults: the position filter of
    ``services/controller/pose_filter.py`` on, MPC q_pos 5, s_domega 20);
    ``no_filter`` (the same MPC, the filter off); ``before`` (the filter off and the
    previous MPC weights q_pos 20, s_domega 5, with which ``asv demo`` took 570–650 s).

Options (none needed): ``--seeds N`` runs seeds 1..N (default 1; gusts and GPS errors
differ per seed, the same seeds for every setting); ``--settings`` a subset.

Output: one JSON object on stdout (``results`` by setting and leg, means over seeds;
``config``; ``wall_s``); logs on stderr. About 20 s of one core per setting and seed.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from controller_vfb import PATH_EVERY, Loop, Progress, straight  # noqa: E402

from common import vehicle  # noqa: E402
from common.messages import GlobalPath, LocalPath  # noqa: E402
from services.controller.mpc import MpcConfig  # noqa: E402
from services.controller.node import ControllerConfig  # noqa: E402
from services.controller.pose_filter import PoseFilterConfig  # noqa: E402
from sim.scenario import load_scenario  # noqa: E402
from sim.world import build_world  # noqa: E402

log = logging.getLogger("bench.controller_track")

SCENARIO = "example"
VEHICLE = "heron-sim"
SPEED = 0.8  # m/s, the executor's speed hint
LEGS = (("out", 28.0), ("back", 208.0))  # heading, degrees ENU (0 = east, CCW)
LEG_M = 80.0
MARGIN_M = 10.0
LEG_TIMEOUT_S = 300.0
SETTINGS: dict[str, ControllerConfig] = {
    "current": ControllerConfig(),
    "no_filter": ControllerConfig(pose_filter=PoseFilterConfig(enabled=False)),
    "before": ControllerConfig(
        mpc=MpcConfig(q_pos=20.0, s_domega=5.0), pose_filter=PoseFilterConfig(enabled=False)
    ),
}


def leg(loop: Loop, yaw_deg: float) -> dict[str, float]:
    """Follow one straight leg from the boat's true position; the figures of the module doc."""
    truth = loop.sim.truth()
    path = straight(truth.x, truth.y, math.radians(yaw_deg), LEG_M)
    prog = Progress(path)
    gp = GlobalPath(action_id="b", points=path, speed_hint=SPEED, goal_tolerance_m=1.0, edge_id=-1)
    t0 = loop.t
    rows: list[tuple[float, float, float, float, float]] = []
    while loop.t - t0 < LEG_TIMEOUT_S:
        if loop.k % PATH_EVERY == 0:
            loop.ctl._on_global(dataclasses.replace(gp, stamp=loop.t))
            lp = LocalPath(points=path, feasible=True, cost=prog.length, stamp=loop.t)
            loop.ctl._on_path(lp)
        if not loop.tick():
            continue
        t = loop.sim.truth()
        d, s = prog(t.x, t.y)
        if MARGIN_M < s < prog.length - MARGIN_M:
            cmd, th = loop.out["control/cmd"], loop.out["control/thrust"]
            rows.append((loop.t, s, cmd.omega, d, 0.5 * (th.left + th.right)))
        if s > prog.length - 3.0:
            break
    a = np.asarray(rows)
    return {
        "progress_mps": float((a[-1, 1] - a[0, 1]) / (a[-1, 0] - a[0, 0])),
        "omega_cmd_std": float(np.std(a[:, 2])),
        "cross_track_rms_m": float(np.sqrt(np.mean(a[:, 3] ** 2))),
        "common_thrust_mean": float(np.mean(a[:, 4])),
    }


def run(world: Any, seed: int, cfg: ControllerConfig, gains: Path) -> dict[str, dict[str, float]]:
    loop = Loop(world, seed, gains, cfg)
    try:
        loop.arm()
        return {name: leg(loop, yaw) for name, yaw in LEGS}
    finally:
        loop.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=1, help="seeds 1..N (default 1)")
    ap.add_argument("--settings", nargs="+", choices=SETTINGS, default=list(SETTINGS))
    args = ap.parse_args(argv)
    if args.seeds < 1:
        ap.error("--seeds must be >= 1")
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(name)s: %(message)s")
    logging.getLogger("asv").setLevel(logging.ERROR)  # the node's per-step status lines
    wall0 = time.perf_counter()
    world = build_world(load_scenario(SCENARIO))
    gains = vehicle.load(VEHICLE).gains_path
    results: dict[str, Any] = {}
    for name in args.settings:
        per_seed = []
        for seed in range(1, args.seeds + 1):
            w0 = time.perf_counter()
            r = run(world, seed, SETTINGS[name], gains)
            log.info(
                "%s seed %d: %s (%.1f s wall)",
                name,
                seed,
                ", ".join(f"{k} {v['progress_mps']:.2f} m/s" for k, v in r.items()),
                time.perf_counter() - w0,
            )
            per_seed.append(r)
        results[name] = {
            lg: {k: round(float(np.mean([r[lg][k] for r in per_seed])), 3) for k in per_seed[0][lg]}
            for lg, _ in LEGS
        }
    out = {
        "results": results,
        "config": {
            "scenario": SCENARIO,
            "seeds": list(range(1, args.seeds + 1)),
            "speed_hint_mps": SPEED,
            "legs": {name: {"heading_deg": yaw, "length_m": LEG_M} for name, yaw in LEGS},
            "settings": {
                name: {
                    "q_pos": c.mpc.q_pos,
                    "s_domega": c.mpc.s_domega,
                    "pose_filter": c.pose_filter.enabled,
                }
                for name, c in SETTINGS.items()
                if name in args.settings
            },
        },
        "wall_s": round(time.perf_counter() - wall0, 1),
    }
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
