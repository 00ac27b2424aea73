"""Speed feedback (``k_v_fb``) of the thrust model against a noisy, lagged GPS velocity.

What it measures
    The paper maps the MPC's commanded speed to thrust by a linear model, feed-forward,
    because GPS velocity is noisy. ``services/controller/thrust_model.py`` can add speed
    feedback, ``v + k_v_fb (v - v_meas)``, with ``v_meas`` = ``nav/odom`` speed. This
    bench runs the closed loop for ``k_v_fb`` in (0, 0.5, 1.0) and reports, per value:

    * ``cross_track_rms_m``: RMS distance of the *true* boat position to the path
      polyline, over the samples between the first metre of progress and the last half
      metre (as ``tests/integration/test_closed_loop.py``);
    * ``speed_error_rms_mps``: RMS of (true forward speed - the MPC's commanded speed,
      the speed the thrust model is asked to realise), same samples;
    * ``thrust_roughness``: RMS of the step-to-step change of the left and right thrust
      commands (normalised [-1, 1], at 10 Hz), same samples, both thrusters pooled;
    * ``completion_s``: time from each path's publication until the controller reports
      "at goal", summed over the paths (``null`` if one timed out after 150 s); the
      mean over seeds (``null`` if any run did not finish), ``completion_s_median`` (an
      unfinished run counted as infinitely long) and ``unfinished`` (runs).

    Two receivers (``CONDITIONS``): ``gusty``, the scenario as it is (GPS position error
    sigma 1 m per axis, first-order Gauss-Markov, 30 s correlation; velocity noise
    0.08 m/s per axis at 5 Hz, lagged 0.2 s: ``sim/gps.py``), and
    ``gusty_velocity_errors_only``, the same wind and velocity errors with an exact
    position, which isolates what the speed feedback does from the position error's
    effect on steering. Figures are means over ``SEEDS`` (wind gusts and GPS errors
    differ per seed; the same seeds for every ``k_v_fb``), per seed and per path beside.

The loop (everything in process, lock-step on a simulated clock, deterministic)
    ``sim/scenarios/gusty.toml`` (4 m/s SW wind gusting 1.5 m/s) →
    ``sim.runner.Simulation`` at 50 Hz with the MAVLink autopilot emulator on a loopback
    UDP port → the vehicle bridge's own classes (``services.vehicle.bridge.MavLink`` as
    system 255, ``VehicleState`` → ``nav/odom`` on every GLOBAL_POSITION_INT, 10 Hz;
    ``mixing.thrust_to_rc`` → RC_CHANNELS_OVERRIDE) →
    ``services.controller.node.ControllerNode`` (not started: the bench feeds its input
    callbacks and calls ``step(now)`` at 10 Hz, as its tests do, and takes its
    ``control/thrust`` / ``control/cmd`` from ``publish``). Every MAVLink datagram sent
    is read before the loop goes on, so the figures do not depend on the machine's load.
    Paths (from the boat's true pose, 0.8 m/s speed hint): straight 30 m, then an
    S-curve (two sine periods, amplitude 3 m, wavelength 18 m, 36 m; radius of curvature
    down to 2.7 m), published as the planner would (``planner/local_path`` at 2 Hz).

    Gains: the simulator-fitted ones the stack uses
    (``common/vehicles/heron-sim.gains.toml``, else the ``ThrustGains`` defaults) with
    ``k_v_fb`` replaced; the yaw-rate feedback stays as configured.

Options (none needed): ``--seeds N`` runs seeds 1..N (default 1, to stay well under
2 minutes; the figures behind the default ``k_v_fb`` in ``thrust_model.py`` are
``--seeds 6``); ``--conditions`` a subset of the two.

Output: one JSON object on stdout (``results`` by condition, then by ``k_v_fb``;
``config``; ``wall_s``); logs on stderr. About 45 s of one core (6 runs of ~120 s
simulated time each).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import socket
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common import vehicle  # noqa: E402
from common.bus import Bus  # noqa: E402
from common.geo import Origin  # noqa: E402
from common.messages import GlobalPath, LocalPath  # noqa: E402
from services.controller.node import ControllerConfig, ControllerNode  # noqa: E402
from services.controller.thrust_model import ThrustGains, load_gains, save_gains  # noqa: E402
from services.vehicle.bridge import MavLink, VehicleState, mav2  # noqa: E402
from services.vehicle.mixing import thrust_to_rc  # noqa: E402
from sim.mavlink_autopilot import Autopilot, AutopilotConfig  # noqa: E402
from sim.runner import DevicesConfig, SimParams, Simulation  # noqa: E402
from sim.scenario import GpsSection, load_scenario  # noqa: E402
from sim.world import World, build_world  # noqa: E402

log = logging.getLogger("bench.controller_vfb")

K_V_FB = (0.0, 0.5, 1.0)
SEEDS = (1,)  # --seeds 6 for the figures in thrust_model.py (~4 min of one core)
CONDITIONS = ("gusty", "gusty_velocity_errors_only")
SCENARIO = "gusty"
VEHICLE = "heron-sim"  # the simulated boat's description: its fitted thrust gains
SPEED = 0.8  # m/s, the speed hint
PHYSICS_DT = 0.02  # s, sim.runner's default 50 Hz
CONTROL_EVERY = 5  # physics steps per control step (10 Hz)
PATH_EVERY = 25  # physics steps per local path publication (2 Hz)
PATH_TIMEOUT_S = 150.0


# ------------------------------------------------------------------------ paths


def straight(x: float, y: float, yaw: float, length: float = 30.0) -> np.ndarray:
    s = np.linspace(0, length, 61)
    return np.column_stack([x + s * math.cos(yaw), y + s * math.sin(yaw)])


def s_curve(
    x: float, y: float, yaw: float, length: float = 36.0, amp: float = 3.0, wave: float = 18.0
) -> np.ndarray:
    """Two sine periods about an axis turned so that the curve leaves along the heading."""
    s = np.linspace(0, length, 145)
    lat = amp * np.sin(2 * math.pi * s / wave)
    axis = yaw - math.atan(amp * 2 * math.pi / wave)
    c, si = math.cos(axis), math.sin(axis)
    return np.column_stack([x + s * c - lat * si, y + s * si + lat * c])


PATHS = (("straight", straight), ("s_curve", s_curve))


class Progress:
    """Distance to a polyline and arc length of the closest point, searched near the last
    progress (so a closed circle's start is not mistaken for its end)."""

    def __init__(self, path: np.ndarray) -> None:
        self.a, b = path[:-1], path[1:]
        self.ab = b - self.a
        self.seg = np.hypot(self.ab[:, 0], self.ab[:, 1])
        self.s0 = np.concatenate([[0.0], np.cumsum(self.seg)[:-1]])
        self.length = float(self.seg.sum())
        self.s = 0.0

    def __call__(self, x: float, y: float) -> tuple[float, float]:
        p = np.array([x, y])
        t = np.clip(((p - self.a) * self.ab).sum(1) / np.maximum(self.seg**2, 1e-12), 0, 1)
        q = self.a + t[:, None] * self.ab
        d = np.hypot(*(q - p).T)
        near = (self.s0 + self.seg >= self.s - 2.0) & (self.s0 <= self.s + 5.0)
        d = np.where(near, d, np.inf)
        i = int(np.argmin(d))
        self.s = max(self.s, float(self.s0[i] + t[i] * self.seg[i]))
        return float(d[i]), self.s


# ------------------------------------------------------------------------ the loop


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Loop:
    """Simulator + MAVLink + vehicle bridge classes + controller node, in lock-step."""

    def __init__(
        self, world: World, seed: int, gains_file: Path, ctl: ControllerConfig | None = None
    ) -> None:
        """``ctl``: the controller's settings (default: ``ControllerConfig()``); its
        ``gains_file`` is replaced by ``gains_file``."""
        self.sim = Simulation(world, SimParams(seed=seed, devices=DevicesConfig(enabled=False)))
        port = free_udp_port()
        self.ap = Autopilot(AutopilotConfig(endpoint=f"udpin:127.0.0.1:{port}"))
        self.sim.autopilot = self.ap  # Simulation.step polls and updates it
        self.link = MavLink(f"udpout:127.0.0.1:{port}")
        self.link.open()
        self.state = VehicleState()
        o = world.origin
        self.origin = Origin(o.lat0, o.lon0, o.alt0)
        self.bus = Bus.memory()
        cfg = dataclasses.replace(ctl or ControllerConfig(), gains_file=str(gains_file))
        self.ctl = ControllerNode(self.bus, cfg)
        self.out: dict[str, Any] = {}
        self.ctl.publish = self._capture  # type: ignore[method-assign]
        self.t = 1_000_000.0  # clock seconds (stamps); any origin works
        self.k = 0
        self.sent = 0  # datagrams the bridge side sent
        self.received = 0  # datagrams the bridge side read

    def _capture(self, topic: str, msg: Any) -> None:
        self.out[topic] = msg

    def close(self) -> None:
        self.link.close()
        self.ctl.stop()
        self.bus.close()
        self.sim.close()

    def _send(self, ok: bool) -> None:
        if ok:
            self.sent += 1

    def _deliver(self) -> None:
        """Let the autopilot read everything the bridge sent (loopback UDP)."""
        deadline = time.monotonic() + 5.0
        while self.ap.counters["rx"] + self.ap.counters["dropped"] < self.sent:
            self.ap.poll(self.t)
            if time.monotonic() > deadline:
                raise RuntimeError("MAVLink to the autopilot lost on loopback")

    def _read(self) -> None:
        """Read every datagram the autopilot sent; odometry on each GLOBAL_POSITION_INT."""
        deadline = time.monotonic() + 5.0
        while self.received < self.ap.counters["tx"]:
            msg = self.link.recv(0.2)
            if time.monotonic() > deadline:
                raise RuntimeError("MAVLink telemetry lost on loopback")
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            self.received += 1
            if self.state.handle(msg, self.t) == "GLOBAL_POSITION_INT":
                odom = self.state.odom(self.origin, self.t, stamp=self.t)
                if odom is not None:
                    self.ctl._on_odom(odom)

    def tick(self) -> bool:
        """One physics step; True when a control step ran."""
        if self.k % 50 == 0:
            self._send(self.link.heartbeat())  # 1 Hz companion heartbeat
        self._deliver()
        self.t += PHYSICS_DT
        self.sim.step(PHYSICS_DT, now=self.t)
        self._read()
        self.k += 1
        if self.k % CONTROL_EVERY:
            return False
        self.ctl.step(self.t)
        th = self.out["control/thrust"]
        self._send(self.link.rc_override(*thrust_to_rc(th.left, th.right)))
        return True

    def arm(self) -> None:
        self._send(self.link.heartbeat())
        for _ in range(100):
            if self.ap.armed and self.ap.mode == "MANUAL":
                return
            self._send(self.link.command_long(mav2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
            self._send(self.link.set_mode(mav2.ROVER_MODE_MANUAL))
            self.tick()
        raise RuntimeError("could not arm / set MANUAL")

    def follow(self, path: np.ndarray) -> dict[str, Any]:
        prog = Progress(path)
        gp = GlobalPath(
            action_id="bench", points=path, speed_hint=SPEED, goal_tolerance_m=1.0, edge_id=-1
        )
        t0 = self.t
        xte: list[float] = []
        dv: list[float] = []
        thrust: list[tuple[float, float]] = []
        done_s: float | None = None
        while self.t - t0 < PATH_TIMEOUT_S:
            if self.k % PATH_EVERY == 0:
                self.ctl._on_global(dataclasses.replace(gp, stamp=self.t))
                lp = LocalPath(points=path, feasible=True, cost=prog.length, stamp=self.t)
                self.ctl._on_path(lp)
            if not self.tick():
                continue
            truth = self.sim.truth()
            d, s = prog(truth.x, truth.y)
            th, cmd = self.out["control/thrust"], self.out["control/cmd"]
            if 1.0 < s < prog.length - 0.5:
                xte.append(d)
                dv.append(truth.v - cmd.v)
                thrust.append((th.left, th.right))
            if self.ctl.message == "at goal" and s > prog.length - 3.0:
                done_s = self.t - t0
                break
        tr = np.asarray(thrust)
        dth = np.diff(tr, axis=0) if len(tr) > 1 else np.zeros((1, 2))
        return {
            "cross_track_rms_m": float(np.sqrt(np.mean(np.square(xte)))),
            "speed_error_rms_mps": float(np.sqrt(np.mean(np.square(dv)))),
            "thrust_roughness": float(np.sqrt(np.mean(dth**2))),
            "completion_s": done_s,
            "samples": len(xte),
            "collisions": self.sim.truth().collisions,
        }


def run(world: World, seed: int, gains: ThrustGains, tmp: Path) -> dict[str, Any]:
    gfile = save_gains(tmp / f"k{gains.k_v_fb:g}.gains.toml", gains)
    loop = Loop(world, seed, gfile)
    try:
        loop.arm()
        per_path = {}
        for name, make in PATHS:
            truth = loop.sim.truth()
            per_path[name] = loop.follow(make(truth.x, truth.y, truth.yaw))
    finally:
        loop.close()
    n = sum(p["samples"] for p in per_path.values())

    def pooled(key: str) -> float:  # RMS over all samples of the paths
        return math.sqrt(sum(p[key] ** 2 * p["samples"] for p in per_path.values()) / n)

    times = [p["completion_s"] for p in per_path.values()]
    return {
        "cross_track_rms_m": pooled("cross_track_rms_m"),
        "speed_error_rms_mps": pooled("speed_error_rms_mps"),
        "thrust_roughness": pooled("thrust_roughness"),
        "completion_s": None if None in times else float(sum(times)),
        "collisions": per_path[PATHS[-1][0]]["collisions"],
        "paths": per_path,
    }


def rnd(x: Any, nd: int = 4) -> Any:
    if isinstance(x, float):
        return round(x, nd)
    if isinstance(x, dict):
        return {k: rnd(v, nd) for k, v in x.items()}
    if isinstance(x, list):
        return [rnd(v, nd) for v in x]
    return x


def condition_gps(base: GpsSection, name: str) -> GpsSection:
    """The receiver of a condition: the scenario's, or its velocity errors alone."""
    if name == "gusty":
        return base
    # exact position, the scenario's velocity errors written out (sigma_m = 0 alone
    # would make the velocity exact too)
    return dataclasses.replace(
        base,
        sigma_m=0.0,
        sigma_v_mps=base.velocity_sigma_mps,
        v_delay_s=base.velocity_delay_s,
    )


def median_or_none(times: list[float | None]) -> float | None:
    """Median with an unfinished run (None) counted as infinitely long; None if infinite."""
    m = float(np.median([math.inf if t is None else t for t in times]))
    return m if math.isfinite(m) else None


def summary(per_seed: list[dict[str, Any]]) -> dict[str, Any]:
    times = [r["completion_s"] for r in per_seed]
    return {
        key: float(np.mean([r[key] for r in per_seed]))
        for key in ("cross_track_rms_m", "speed_error_rms_mps", "thrust_roughness")
    } | {
        "completion_s": None if None in times else float(np.mean(times)),
        "completion_s_median": median_or_none(times),
        "unfinished": sum(t is None for t in times),
        "collisions": int(sum(r["collisions"] for r in per_seed)),
        "per_seed": [{k: v for k, v in r.items() if k != "paths"} for r in per_seed],
        "per_path": {
            name: {
                key: float(np.mean([r["paths"][name][key] for r in per_seed]))
                for key in ("cross_track_rms_m", "speed_error_rms_mps", "thrust_roughness")
            }
            for name, _ in PATHS
        },
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=len(SEEDS), help="seeds 1..N (default 1)")
    ap.add_argument("--conditions", nargs="+", choices=CONDITIONS, default=list(CONDITIONS))
    args = ap.parse_args(argv)
    seeds = tuple(range(1, args.seeds + 1))
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(name)s: %(message)s")
    logging.getLogger("asv").setLevel(logging.ERROR)  # the node's per-step status lines
    wall0 = time.perf_counter()
    scenario = load_scenario(SCENARIO)
    world = build_world(scenario)
    gps0 = scenario.gps
    gains_path = vehicle.load(VEHICLE).gains_path
    base = load_gains(gains_path) if gains_path is not None else ThrustGains()
    log.info("world built in %.1f s; base gains %s", time.perf_counter() - wall0, base)
    results: dict[str, Any] = {}
    receivers: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for cond in args.conditions:
            gps = condition_gps(gps0, cond)
            world.scenario.gps = gps  # Simulation and World read it from here
            receivers[cond] = {
                "sigma_m": gps.sigma_m,
                "tau_s": gps.tau_s,
                "sigma_v_mps": gps.velocity_sigma_mps,
                "v_delay_s": gps.velocity_delay_s,
                "v_rate_hz": gps.v_rate_hz,
            }
            results[cond] = {}
            for k in K_V_FB:
                gains = dataclasses.replace(base, k_v_fb=k)
                per_seed = []
                for seed in seeds:
                    w0 = time.perf_counter()
                    r = run(world, seed, gains, Path(tmp))
                    log.info(
                        "%s k_v_fb %.1f seed %d: xte %.3f m, dv %.3f m/s, dthrust %.4f, "
                        "done in %s s (%.1f s wall)",
                        cond,
                        k,
                        seed,
                        r["cross_track_rms_m"],
                        r["speed_error_rms_mps"],
                        r["thrust_roughness"],
                        None if r["completion_s"] is None else round(r["completion_s"], 1),
                        time.perf_counter() - w0,
                    )
                    per_seed.append(r)
                results[cond][f"{k:g}"] = summary(per_seed)
    world.scenario.gps = gps0
    out = {
        "results": rnd(results),
        "config": {
            "scenario": SCENARIO,
            "conditions": receivers,
            "seeds": list(seeds),
            "speed_hint_mps": SPEED,
            "paths": [name for name, _ in PATHS],
            "wind": dataclasses.asdict(scenario.wind),
            "gains": dataclasses.asdict(base) | {"k_v_fb": list(K_V_FB), "from": str(gains_path)},
        },
        "wall_s": round(time.perf_counter() - wall0, 1),
    }
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
