"""Closed loop against the simulator: controller → vehicle bridge → MAVLink autopilot →
boat dynamics, all real processes on a real router at 2x time; errors against sim/truth.

Paths (straight 30 m, circle R = 8 m, S-curve) start at the boat's true pose and are
published as the planner would (planner/local_path at 2 Hz, executor/global_path with
the speed hint). Cross-track error = distance from sim/truth to the path polyline,
computed here from geometry, over the samples between the first metre of progress and
the last half metre (the stop at the end is not path tracking).
"""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest
from support.helpers import wait_for
from support.polyline import dist_and_progress

from common import clock
from common.messages import GlobalPath, LocalPath, Reply, SimTruth, VehicleCommand
from sim.stack import SimStack

SPEED = 0.8
SCALE = 2.0  # 4x works on an idle machine; 2x leaves headroom on a loaded one


def straight(x, y, yaw, length=30.0) -> np.ndarray:
    s = np.linspace(0, length, 61)
    return np.column_stack([x + s * math.cos(yaw), y + s * math.sin(yaw)])


def circle(x, y, yaw, r=8.0) -> np.ndarray:
    # Counter-clockwise lap starting at the boat, tangent to its heading.
    cx, cy = x - r * math.sin(yaw), y + r * math.cos(yaw)
    a0 = math.atan2(y - cy, x - cx)
    a = a0 + np.linspace(0, 2 * math.pi, 121)
    return np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a)])


def s_curve(x, y, yaw, length=36.0, amp=3.0, wave=18.0) -> np.ndarray:
    """Two sine periods (radius of curvature down to 2.7 m) about an axis turned so that
    the curve leaves the boat along its heading (a planner's path starts tangent to it)."""
    s = np.linspace(0, length, 145)
    lat = amp * np.sin(2 * math.pi * s / wave)
    axis = yaw - math.atan(amp * 2 * math.pi / wave)
    c, si = math.cos(axis), math.sin(axis)
    return np.column_stack([x + s * c - lat * si, y + s * si + lat * c])


class Driver:
    """The test's side of the bus: arm, publish paths, record sim/truth."""

    def __init__(self, bus) -> None:  # noqa: ANN001
        self.bus = bus
        self.truth: list[SimTruth] = []
        self.lock = threading.Lock()
        bus.subscribe(SimTruth.TOPIC, self._on_truth)
        assert wait_for(lambda: self.truth, 60.0), "no sim/truth"

    def _on_truth(self, m: SimTruth) -> None:
        with self.lock:
            self.truth.append(m)

    def arm(self) -> None:
        def ok(**kw) -> bool:  # noqa: ANN003
            return self.bus.query(VehicleCommand.TOPIC, VehicleCommand(**kw), timeout=5.0).ok

        assert wait_for(lambda: ok(op="arm"), 60.0, step=0.5), "could not arm"
        assert wait_for(lambda: ok(op="mode", mode="MANUAL"), 20.0, step=0.5)

    def pose(self) -> tuple[float, float, float]:
        with self.lock:
            t = self.truth[-1]
        return t.x, t.y, t.yaw

    def follow(self, path: np.ndarray, timeout_s: float) -> tuple[float, float, list]:
        """Publish ``path`` until the boat is near its end; (rms, max, samples)."""
        length = float(np.hypot(*np.diff(path, axis=0).T).sum())
        gp = GlobalPath(
            action_id="test", points=path, speed_hint=SPEED, goal_tolerance_m=1.0, edge_id=-1
        )
        with self.lock:
            start = len(self.truth)
        t0 = clock.monotonic()
        while clock.monotonic() - t0 < timeout_s:
            self.bus.publish(GlobalPath.TOPIC, gp)
            self.bus.publish(LocalPath.TOPIC, LocalPath(points=path, feasible=True, cost=length))
            x, y, _ = self.pose()
            # Done near the end once most of the path's time has passed (a circle ends
            # where it starts; with GPS error the boat stops within a few metres).
            late = clock.monotonic() - t0 > 0.8 * length / SPEED
            if late and math.hypot(x - path[-1, 0], y - path[-1, 1]) < 4.0:
                break
            clock.sleep(0.5)
        else:
            x, y, _ = self.pose()
            pytest.fail(
                f"did not reach the end of a {length:.0f} m path in {timeout_s} s: at "
                f"({x:.1f}, {y:.1f}), end ({path[-1, 0]:.1f}, {path[-1, 1]:.1f})"
            )
        with self.lock:
            got = self.truth[start:]
        errs = []
        for m in got:
            d, prog = dist_and_progress(path, np.array([m.x, m.y]))
            # Tracking: after the first metre, before the last half metre (where the
            # boat brakes to stop and "cross-track" degenerates to distance to the end).
            if 1.0 < prog < length - 0.5:
                errs.append(d)
        e = np.asarray(errs)
        return float(np.sqrt(np.mean(e**2))), float(e.max()), errs


@pytest.mark.parametrize(
    ("scenario", "limit"), [("tracking", 0.3), ("gusty", 1.5)], ids=["calm-exact-gps", "gusty"]
)
def test_tracks_line_circle_and_s_curve(scenario: str, limit: float) -> None:
    with SimStack(scenario, services=("vehicle", "controller"), time_scale=SCALE) as st:
        drv = Driver(st.client())
        drv.arm()
        results = {}
        for name, make, budget in (
            ("straight", straight, 150.0),
            ("circle", circle, 150.0),
            ("s-curve", s_curve, 150.0),
        ):
            path = make(*drv.pose())
            rms, mx, errs = drv.follow(path, budget)
            results[name] = (rms, mx, len(errs))
        print(
            f"{scenario}: "
            + ", ".join(f"{k} rms {v[0]:.3f} max {v[1]:.2f} m" for k, v in results.items())
        )
        for name, (rms, _, n) in results.items():
            assert n > 50, name
            assert rms < limit, (scenario, name, rms)
        with drv.lock:
            assert drv.truth[-1].collisions == 0


def test_pinned_against_a_log_backs_off_and_asks_for_a_replan() -> None:
    with SimStack("log", services=("vehicle", "controller"), time_scale=SCALE) as st:
        bus = st.client()
        replans: list[str] = []

        def on_replan(req) -> Reply:  # noqa: ANN001
            replans.append(req.reason)
            return Reply(ok=True)

        bus.serve("planner/replan", on_replan)
        drv = Driver(bus)
        drv.arm()
        x, y, yaw = drv.pose()
        path = straight(x, y, yaw, 30.0)  # straight through the log 15 m ahead
        gp = GlobalPath(
            action_id="log", points=path, speed_hint=SPEED, goal_tolerance_m=1.0, edge_id=-1
        )
        t0 = clock.monotonic()
        while clock.monotonic() - t0 < 90.0 and not replans:
            bus.publish(GlobalPath.TOPIC, gp)
            bus.publish(LocalPath.TOPIC, LocalPath(points=path, feasible=True, cost=30.0))
            clock.sleep(0.5)
        assert replans, "no planner/replan while pinned against the log"
        with drv.lock:
            tr = list(drv.truth)
        assert any(m.in_contact for m in tr) and tr[-1].collisions >= 1
        # It backed off: the farthest point north (at the log) vs where it asked to replan.
        ys = np.array([m.y for m in tr])
        assert ys.max() - ys[-1] > 1.0
        assert not tr[-1].in_contact
