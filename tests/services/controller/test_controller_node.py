"""The controller node on a memory bus, with the test driving time through ``step(t)``."""

from __future__ import annotations

import math
import threading
from collections.abc import Iterator

import numpy as np
import pytest
from helpers import HandledBus, NodeRig, wait_for

from common.bus import Bus
from common.messages import ControlCmd, GlobalPath, LocalPath, Odom, Reply, Thrust
from services.controller.node import ControllerConfig, ControllerNode, main


class Rig(NodeRig):
    """A node plus a recorder of its outputs; publishes inputs and waits until the node has
    handled them."""

    def __init__(self, bus: Bus, cfg: ControllerConfig | None = None) -> None:
        self.node_bus = HandledBus(bus)
        node = ControllerNode(self.node_bus, cfg or ControllerConfig())  # type: ignore[arg-type]
        super().__init__(bus, node)
        self.thrust: list[Thrust] = self.record("control/thrust")
        self.cmd: list[ControlCmd] = self.record("control/cmd")

    def publish(self, topic: str, msg) -> None:  # noqa: ANN001
        """Publish ``msg`` and wait until the node's callback for it has returned."""
        n = self.node_bus.handled[topic]
        self.bus.publish(topic, msg)
        assert wait_for(lambda: self.node_bus.handled[topic] > n, timeout=5.0), (
            f"the controller had not handled the {topic} message 5 s after it was published"
        )

    def odom(self, t: float, x=0.0, y=0.0, yaw=0.0, v=0.0) -> None:
        msg = Odom(lat=0, lon=0, x=x, y=y, yaw=yaw, v=v, omega=0, fix_ok=True, hdop=1, stamp=t)
        self.publish("nav/odom", msg)

    def path(self, t: float, points, feasible: bool = True) -> None:
        pts = np.asarray(points, float).reshape(-1, 2)
        msg = LocalPath(points=pts, feasible=feasible, cost=1.0 if feasible else math.inf, stamp=t)
        self.publish("planner/local_path", msg)

    def step(self, t: float) -> Thrust:
        n = len(self.thrust)
        self.node.step(t)
        assert wait_for(lambda: len(self.thrust) == n + 1 and len(self.cmd) >= n + 1, 5.0), (
            f"one control/thrust and control/cmd of step({t}) within 5 s: "
            f"{len(self.thrust) - n} thrust, {len(self.cmd) - n} cmd"
        )
        return self.thrust[-1]


@pytest.fixture
def rig(memory_bus: Bus) -> Iterator[Rig]:
    with Rig(memory_bus) as r:
        yield r


EAST = [[0.0, 0.0], [50.0, 0.0]]


def test_fresh_inputs_give_thrust_then_stale_path_stops(rig: Rig) -> None:
    t0 = 1000.0
    rig.path(t0, EAST)
    rig.odom(t0)
    for k in range(1, 6):
        th = rig.step(t0 + 0.1 * k)
    assert th.left > 0 and th.right > 0
    assert rig.cmd[-1].v > 0
    assert rig.node.status == "ok"
    # Odometry keeps coming; the path is last stamped t0. At t0 + 1.0 it is still fresh,
    # at the very next step (t0 + 1.1, within 0.2 s of going stale) it is not.
    rig.odom(t0 + 1.0)
    assert rig.step(t0 + 1.0).left > 0
    rig.odom(t0 + 1.1)
    th = rig.step(t0 + 1.1)
    assert (th.left, th.right) == (0.0, 0.0)
    assert (rig.cmd[-1].v, rig.cmd[-1].omega) == (0.0, 0.0)
    assert rig.node.status == "degraded" and "local path stale" in rig.node.message
    # A fresh path restores tracking.
    rig.path(t0 + 1.15, EAST)
    assert rig.step(t0 + 1.2).left > 0


def test_stale_odometry_stops(rig: Rig) -> None:
    t0 = 50.0
    rig.odom(t0)
    rig.path(t0, EAST)
    assert rig.step(t0 + 0.1).left > 0
    rig.path(t0 + 0.9, EAST)
    assert rig.step(t0 + 1.0).left > 0
    th = rig.step(t0 + 1.1)
    assert (th.left, th.right) == (0.0, 0.0)
    assert "odometry stale" in rig.node.message


def test_missing_infeasible_or_empty_path_stops(rig: Rig) -> None:
    t0 = 10.0
    th = rig.step(t0)
    assert (th.left, th.right) == (0.0, 0.0) and rig.node.message == "no odometry"
    rig.odom(t0)
    assert rig.step(t0).left == 0.0 and rig.node.message == "no local path"
    rig.path(t0, EAST, feasible=False)
    assert rig.step(t0).left == 0.0 and rig.node.message == "local path infeasible"
    rig.path(t0, [[1.0, 1.0]])
    assert rig.step(t0).left == 0.0 and rig.node.message == "local path empty"


def test_speed_hint_and_turn_direction(rig: Rig) -> None:
    t0 = 5.0
    rig.publish(
        "executor/global_path",
        GlobalPath(
            action_id="a", points=np.array(EAST), speed_hint=0.4, goal_tolerance_m=1, edge_id=-1
        ),
    )
    # Path to the north-east of a boat heading east: turn left (CCW) → right > left.
    north = [[0.0, 0.0], [0.0, 30.0]]
    for k in range(1, 30):
        if k % 5 == 1:
            rig.path(t0 + 0.1 * k, north)
        rig.odom(t0 + 0.1 * k, x=0.0, y=0.0, yaw=0.0)
        th = rig.step(t0 + 0.1 * k)
    assert th.right > th.left
    assert rig.cmd[-1].omega > 0
    assert max(c.v for c in rig.cmd) <= 0.4 + 1e-6


def test_stuck_backs_off_and_asks_for_replan(memory_bus: Bus) -> None:
    called = threading.Event()
    reasons: list[str] = []

    def replan(req) -> Reply:
        reasons.append(req.reason)
        called.set()
        return Reply(ok=True)

    memory_bus.serve("planner/replan", replan)
    rig = Rig(memory_bus)
    try:
        t, k = 0.0, 0
        rig.path(t, EAST)
        modes = []
        while not called.is_set() and k < 200:  # the boat is stuck at the origin
            k += 1
            t = 0.1 * k
            if k % 5 == 0:
                rig.path(t, EAST)
            rig.odom(t, v=0.0)
            rig.step(t)
            modes.append(rig.node.evasive.mode)
            if modes[-1] == "REPLAN":
                break
        assert "BACKING" in modes
        first_back = modes.index("BACKING")
        assert 3.0 <= 0.1 * first_back + 0.1 <= 4.5  # stuck_s after the command went > 0.2
        backing = rig.cmd[first_back : first_back + 10]
        assert all(c.v == pytest.approx(-0.3) and c.omega == 0.0 for c in backing)
        assert rig.thrust[first_back].left < 0 and rig.thrust[first_back].right < 0
        assert called.wait(3.0)
        assert reasons == ["stuck"]
        rig.node.replan_thread.join(3.0)
        assert rig.node.replan_replies == [(True, None)]
        assert rig.node.counters["replan_requests"] == 1
        # While waiting for the new path: stopped; a new path → tracking again.
        rig.odom(t + 0.1)
        assert rig.step(t + 0.1).left == 0.0
        rig.path(t + 0.15, EAST)
        rig.odom(t + 0.2)
        rig.step(t + 0.2)
        assert rig.node.evasive.mode == "TRACKING"
        assert rig.cmd[-1].v >= 0.0
    finally:
        rig.close()


def test_timer_runs_step_with_clock_now(memory_bus: Bus) -> None:
    from common import clock

    rig = Rig(memory_bus)
    try:
        now = clock.now()
        rig.path(now, EAST)
        rig.odom(now)
        rig.node.start()
        assert wait_for(lambda: len(rig.thrust) >= 2, 5.0), (
            f"2 control/thrust from the running timer within 5 s: {len(rig.thrust)}"
        )
        assert rig.thrust[-1].left > 0
        assert rig.node.health().loop_hz >= 0
    finally:
        rig.close()


def test_gains_file(memory_bus: Bus, tmp_path) -> None:
    from services.controller.thrust_model import ThrustGains, save_gains

    p = save_gains(tmp_path / "g.toml", ThrustGains(k_v=0.5, k_omega=0.9))
    node = ControllerNode(memory_bus, ControllerConfig(gains_file=str(p)))
    assert node.gains == ThrustGains(k_v=0.5, k_omega=0.9)
    node.stop()
    missing = ControllerNode(memory_bus, ControllerConfig(gains_file=str(tmp_path / "no.toml")))
    assert missing.gains == ThrustGains()
    missing.stop()


def test_main_refuses_bad_config(tmp_path, capsys) -> None:
    bad = tmp_path / "c.toml"
    bad.write_text("[mpc]\nK_typo = 3\n")
    assert main(["--config", str(bad)]) == 2
    assert "K_typo" in capsys.readouterr().err
