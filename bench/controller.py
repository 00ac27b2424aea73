"""Controller benchmark: MPC solve time and whole control-cycle time, closed loop.

What it measures
    The controller's per-cycle work (``services/controller``) in closed loop at
    h = 0.1 s on two paths, a circle (R = 8 m, 1.1 laps) and an S-curve (amplitude 3 m,
    wavelength 24 m, 60 m long), at 0.8 m/s:

    * ``solve_ms``: OSQP's own solve time (``info.solve_time``) of each MPC step;
    * ``cycle_ms``: the whole cycle as the node does it: encode an ``Odom`` and a
      ``LocalPath`` (the path as n x 2 float64, 1201-1501 points) with
      ``common.messages``, decode both, sample the reference (projection + K states),
      linearise and update the QP, solve, map (v, omega) to thrust, encode ``Thrust``
      and ``ControlCmd``.

    Plants: ``kinematic`` (an exact unicycle that does what it is told; the timing
    runs), and ``sim_boat`` (the simulator's 3-DOF ``sim.boat.Boat`` driven through the
    thrust model with its default, physics-derived gains and yaw-rate feedback from the
    boat's measured yaw rate: a check that the whole chain tracks a dynamic boat;
    reported, not timed separately; ``sim_boat_no_fb`` the same without the feedback).

    Cross-track error is measured geometrically: the plant's true position against the
    path polyline.

Output: one JSON object on stdout: ``solve_ms_p50``, ``solve_ms_p99``, ``cycle_ms_p50``,
``cycle_ms_p99`` (over all kinematic cycles), the problem size, iterations, per-path
tracking (RMS / max cross-track, m) for both plants. Logs on stderr. Targets (reported,
not asserted): solve p50 < 1 ms, p99 < 5 ms. Runs in a few seconds.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common.messages import ControlCmd, LocalPath, Odom, Thrust  # noqa: E402
from services.controller.mpc import MpcConfig, MpcController  # noqa: E402
from services.controller.reference import (  # noqa: E402
    Polyline,
    cross_track_error,
    sample_reference,
)
from services.controller.thrust_model import ThrustGains, thrust_from_cmd  # noqa: E402

log = logging.getLogger("bench.controller")
SPEED = 0.8


def paths() -> dict[str, tuple[np.ndarray, tuple[float, float, float], int]]:
    R = 8.0
    th = np.linspace(0.0, 2.2 * math.pi, 1501)
    circle = np.column_stack((R * np.cos(th), R * np.sin(th)))
    x = np.linspace(0.0, 60.0, 1201)
    s_curve = np.column_stack((x, 3.0 * np.sin(2 * math.pi * x / 24.0)))
    yaw_s = math.atan2(3.0 * 2 * math.pi / 24.0, 1.0)
    return {
        "circle_r8": (circle, (R, 0.0, math.pi / 2), 500),
        "s_curve": (s_curve, (0.0, 0.0, yaw_s), 600),
    }


class Kinematic:
    """Exact unicycle motion (arcs) over each step."""

    def __init__(self, x: float, y: float, yaw: float) -> None:
        self.x, self.y, self.yaw, self.v, self.w = x, y, yaw, 0.0, 0.0

    def step(self, v: float, w: float, left: float, right: float, dt: float) -> None:
        if abs(w) > 1e-9:
            self.x += v / w * (math.sin(self.yaw + w * dt) - math.sin(self.yaw))
            self.y -= v / w * (math.cos(self.yaw + w * dt) - math.cos(self.yaw))
        else:
            self.x += v * dt * math.cos(self.yaw)
            self.y += v * dt * math.sin(self.yaw)
        self.yaw = math.atan2(math.sin(self.yaw + w * dt), math.cos(self.yaw + w * dt))
        self.v, self.w = v, w


class SimBoat:
    """The simulator's boat dynamics driven by thrust commands."""

    def __init__(self, x: float, y: float, yaw: float) -> None:
        from sim.boat import Boat

        self.boat = Boat(x=x, y=y, yaw=yaw)
        self._sync()

    def _sync(self) -> None:
        s = self.boat.state
        self.x, self.y, self.yaw, self.v, self.w = s.x, s.y, s.yaw, s.u, s.r

    def step(self, v: float, w: float, left: float, right: float, dt: float) -> None:
        self.boat.step(dt, left, right)
        self._sync()


def run(name: str, plant_cls, path: np.ndarray, start, cycles: int, gains: ThrustGains):
    cfg = MpcConfig()
    mpc = MpcController(cfg)
    pl = Polyline.of(path)
    plant = plant_cls(*start)
    hint = None
    solve, cycle, err, iters = [], [], [], []
    t = 0.0
    for _ in range(cycles):
        t += cfg.h
        c0 = time.perf_counter()
        odom_b = Odom(
            lat=0.0,
            lon=0.0,
            x=plant.x,
            y=plant.y,
            yaw=plant.yaw,
            v=plant.v,
            omega=plant.w,
            fix_ok=True,
            hdop=0.8,
            stamp=t,
        ).encode()
        path_b = LocalPath(points=path, feasible=True, cost=10.0, stamp=t).encode()
        odom = Odom.decode(odom_b)
        lp = LocalPath.decode(path_b)
        assert lp.points.shape == path.shape
        ref = sample_reference(pl, odom.x, odom.y, SPEED, cfg.K, cfg.h, s_hint=hint)
        hint = ref.progress
        res = mpc.solve((odom.x, odom.y, odom.yaw), ref)
        if not res.ok:
            raise RuntimeError(f"{name}: QP failed: {res.status}")
        left, right = thrust_from_cmd(res.v, res.omega, gains, omega_meas=odom.omega)
        Thrust(left=left, right=right, stamp=t).encode()
        ControlCmd(v=res.v, omega=res.omega, stamp=t).encode()
        cycle.append((time.perf_counter() - c0) * 1e3)
        solve.append(res.solve_ms)
        iters.append(res.iterations)
        plant.step(res.v, res.omega, left, right, cfg.h)
        err.append(cross_track_error(pl, plant.x, plant.y))
    e = np.abs(np.array(err))
    track = {
        "cross_track_rms_m": round(float(np.sqrt(np.mean(e**2))), 4),
        "cross_track_max_m": round(float(e.max()), 4),
        "cross_track_rms_after_10s_m": round(float(np.sqrt(np.mean(e[100:] ** 2))), 4)
        if len(e) > 100
        else None,
        "progress_m": round(float(hint or 0.0), 2),
        "cycles": cycles,
    }
    log.info("%s / %s: %s", name, plant_cls.__name__, track)
    return solve, cycle, iters, track, mpc


def pct(a, q) -> float:
    return round(float(np.percentile(np.asarray(a), q)), 4)


def main() -> int:
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(name)s: %(message)s")
    gains = ThrustGains()
    solve: list[float] = []
    cycle: list[float] = []
    iters: list[int] = []
    tracking: dict[str, dict] = {}
    mpc = None
    # Warm-up (imports, first allocations) outside the timed runs.
    for name, (path, start, _) in paths().items():
        run(name, Kinematic, path, start, 20, gains)
    for name, (path, start, cycles) in paths().items():
        s, c, it, tr, mpc = run(name, Kinematic, path, start, cycles, gains)
        solve += s
        cycle += c
        iters += it
        tracking[f"kinematic/{name}"] = tr
        _, _, _, tr, _ = run(name, SimBoat, path, start, cycles, gains)
        tracking[f"sim_boat/{name}"] = tr
        no_fb = dataclasses.replace(gains, k_omega_fb=0.0)
        _, _, _, tr, _ = run(name, SimBoat, path, start, cycles, no_fb)
        tracking[f"sim_boat_no_fb/{name}"] = tr
    assert mpc is not None
    out = {
        "solve_ms_p50": pct(solve, 50),
        "solve_ms_p99": pct(solve, 99),
        "cycle_ms_p50": pct(cycle, 50),
        "cycle_ms_p99": pct(cycle, 99),
        "solve_ms_max": round(max(solve), 4),
        "cycle_ms_max": round(max(cycle), 4),
        "iterations_p50": pct(iters, 50),
        "iterations_p99": pct(iters, 99),
        "cycles": len(solve),
        "problem": {
            "K": mpc.K,
            "variables": mpc.n,
            "constraints": mpc.m,
            "nnz_A": mpc.nnz_A,
            "nnz_P": mpc.nnz_P,
        },
        "tracking": tracking,
        "targets": {"solve_ms_p50": 1.0, "solve_ms_p99": 5.0},
        "machine": platform.machine(),
        "python": platform.python_version(),
    }
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
