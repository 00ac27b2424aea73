"""The planner node on a memory bus, the test driving the clock through ``step(t)``:
first solution published, global path passed through when free, infeasible only after
1 s of clock time, replan on request, path cut by new obstacles, bad input counted, the
executor's one-point hold passed on as a one-point local path."""

from __future__ import annotations

import numpy as np
import pytest
from support.helpers import HandledBus, NodeRig, wait_for
from support.planner_grids import GridBuilder, densify, distance_to_occupied

from common.bus import Bus
from common.messages import GlobalPath, LocalPath, OccupancyGrid, Odom, ReplanRequest
from services.planner.lateral_bitstar import PlannerParams
from services.planner.node import PlannerConfig, PlannerNode

PATH = np.column_stack([np.linspace(0, 60, 61), np.zeros(61)])


class Rig(NodeRig):
    def __init__(self, bus: Bus) -> None:
        self.node_bus = HandledBus(bus)
        cfg = PlannerConfig(vehicle_description="heron-sim", planner=PlannerParams(improve_s=0.1))
        super().__init__(bus, PlannerNode(self.node_bus, cfg))  # type: ignore[arg-type]
        self.paths: list[LocalPath] = self.record(LocalPath.TOPIC)

    def publish(self, topic: str, msg) -> None:  # noqa: ANN001
        n = self.node_bus.handled[topic]
        self.bus.publish(topic, msg)
        assert wait_for(lambda: self.node_bus.handled[topic] > n, 5.0, step=0.001)

    def inputs(self, t: float, grid, x: float = 0.0, path=PATH, edge_id: int = -1) -> None:  # noqa: ANN001
        self.publish(
            Odom.TOPIC,
            Odom(lat=0, lon=0, x=x, y=0, yaw=0, v=0, omega=0, fix_ok=True, hdop=1, stamp=t),
        )
        if grid is not None:
            self.publish(
                OccupancyGrid.TOPIC,
                OccupancyGrid(
                    origin_x=grid.origin_x,
                    origin_y=grid.origin_y,
                    resolution=grid.resolution,
                    width=grid.prob.shape[1],
                    height=grid.prob.shape[0],
                    prob=grid.prob,
                    stamp=t,
                ),
            )
        self.publish(
            GlobalPath.TOPIC,
            GlobalPath(
                action_id="a1",
                points=path,
                speed_hint=1.0,
                goal_tolerance_m=1.0,
                edge_id=edge_id,
                stamp=t,
            ),
        )

    def step(self, t: float) -> list[LocalPath]:
        """Step at clock ``t``; the local paths it published (delivered)."""
        n = self.node.counters[f"{LocalPath.TOPIC}.published"]
        self.node.step(t)
        m = self.node.counters[f"{LocalPath.TOPIC}.published"]
        assert wait_for(lambda: len(self.paths) >= m, 5.0, step=0.001)
        return self.paths[n:m] if m > n else []


@pytest.fixture
def rig():  # noqa: ANN201
    bus = Bus.memory()
    with Rig(bus) as r:
        yield r
    bus.close()


def test_free_water_the_global_path_is_published_as_the_local_path(rig: Rig) -> None:
    rig.inputs(100.0, GridBuilder().grid())
    out = rig.step(100.0)
    assert len(out) == 1 and out[0].feasible
    assert np.allclose(out[0].points[-1], PATH[-1]) and np.abs(out[0].points[:, 1]).max() < 1e-9
    h = rig.node.health()
    assert h.status == "ok" and "global path" in h.message and h.counters["trivial"] == 1


def test_rock_first_solution_published_and_clear_of_the_rock(rig: Rig) -> None:
    g = GridBuilder().disc(15.0, 0.0, 1.0).grid()
    rig.inputs(100.0, g)
    out = rig.step(100.0)
    assert out and all(p.feasible for p in out)
    d = distance_to_occupied(g, densify(out[-1].points))
    assert d.min() >= 0.99 - 1e-6
    assert rig.node.health().counters["searches"] == 1
    # the next steps do not search again: the path stands and is republished
    assert not rig.step(100.2) and rig.node.health().counters["plans"] == 1
    rig.node._republish()
    assert wait_for(lambda: len(rig.paths) == len(out) + 1, 5.0)


def test_infeasible_only_after_one_second_of_clock_then_every_step(rig: Rig) -> None:
    # a wall spanning the planner's widest window (100 m)
    g = GridBuilder(size_m=120.0, origin=(-20.0, -60.0)).box(20.0, -60, 21.0, 60).grid()
    rig.inputs(100.0, g)
    assert rig.step(100.0) == []  # no path yet, nothing published for 1 s
    assert rig.step(100.5) == []
    h = rig.node.health()
    assert h.status == "degraded" and "no collision-free path" in h.message
    out = rig.step(101.0)
    assert len(out) == 1 and not out[0].feasible and out[0].points.shape == (0, 2)
    assert rig.step(101.2)[0].feasible is False


def test_new_obstacle_cutting_the_path_triggers_a_replan(rig: Rig) -> None:
    rig.inputs(100.0, GridBuilder().grid())
    assert rig.step(100.0)[0].feasible
    rig.inputs(100.2, GridBuilder().disc(12.0, 0.0, 1.0).grid())
    out = rig.step(100.2)
    assert out and out[-1].feasible and np.abs(out[-1].points[:, 1]).max() > 1.0
    assert rig.node.health().counters["path_cut"] == 1


def test_replan_query_answers_ok_and_plans_at_the_next_step(rig: Rig) -> None:
    rig.inputs(100.0, GridBuilder().disc(15.0, 0.0, 1.0).grid())
    rig.step(100.0)
    reply = rig.bus.query(ReplanRequest.TOPIC, ReplanRequest(reason="stuck"), timeout=5.0)
    assert reply.ok
    assert rig.step(100.2)
    c = rig.node.health().counters
    assert c["plans"] == 2 and c["replans_requested"] == 1


def test_without_odometry_or_path_nothing_is_published(rig: Rig) -> None:
    assert rig.step(100.0) == []
    assert rig.node.health().message.startswith("idle")
    rig.publish(
        GlobalPath.TOPIC,
        GlobalPath(action_id="a", points=PATH, speed_hint=1, goal_tolerance_m=1, edge_id=-1),
    )
    assert rig.step(100.0) == []
    assert rig.node.health().message == "no odometry"


def test_a_global_path_of_one_repeated_point_is_counted_not_fatal(rig: Rig) -> None:
    same = np.array([[1.0, 1.0], [1.0, 1.0]])
    rig.inputs(100.0, GridBuilder().grid(), path=same)
    assert rig.step(100.0) == []
    h = rig.node.health()
    assert h.counters["global_path.unusable"] == 1 and "unusable" in h.message


def test_a_one_point_global_path_is_published_as_a_one_point_hold_at_once(rig: Rig) -> None:
    """The executor's hold (sampling, paused) replaces the previous leg's local path at
    once, not at the next republish, and is republished like any path."""
    g = GridBuilder().disc(15.0, 0.0, 1.0).grid()
    rig.inputs(100.0, g)
    assert rig.step(100.0)[-1].points.shape[0] > 2  # following the leg round the rock
    rig.inputs(100.2, g, x=3.0, path=np.array([[8.0, 2.5]]))
    out = rig.step(100.2)
    assert len(out) == 1 and out[0].feasible and out[0].cost == 0.0
    assert np.array_equal(out[0].points, [[8.0, 2.5]])
    h = rig.node.health()
    assert (h.status, h.message) == ("ok", "holding station at (8.0, 2.5): the executor's hold")
    assert h.counters["holds"] == 1 and h.counters["plans"] == 1  # no plan for the hold
    # The same hold again (the executor's 1 Hz republication): no new hold, nothing extra
    # published by the step; the publish timer keeps the hold fresh.
    rig.inputs(100.4, g, x=3.0, path=np.array([[8.0, 2.5]]))
    assert rig.step(100.4) == []
    n = len(rig.paths)
    rig.node._republish()
    assert wait_for(lambda: len(rig.paths) == n + 1, 5.0)
    assert np.array_equal(rig.paths[-1].points, [[8.0, 2.5]]) and rig.paths[-1].feasible
    assert rig.node.health().counters["holds"] == 1
    # A leg again: planned and published as before.
    rig.inputs(100.6, g, x=3.0)
    out = rig.step(100.6)
    assert out and out[-1].feasible and len(out[-1].points) > 2
    assert rig.node.health().counters["plans"] == 2


def test_a_global_path_without_a_point_is_counted_and_the_hold_stands(rig: Rig) -> None:
    rig.inputs(100.0, GridBuilder().grid(), path=np.array([[4.0, 0.0]]))
    assert np.array_equal(rig.step(100.0)[0].points, [[4.0, 0.0]])
    rig.inputs(100.2, GridBuilder().grid(), path=np.zeros((0, 2)))
    assert rig.step(100.2) == []
    h = rig.node.health()
    assert h.status == "degraded" and "unusable" in h.message
    assert h.counters["global_path.unusable"] == 1
    n = len(rig.paths)
    rig.node._republish()
    assert wait_for(lambda: len(rig.paths) == n + 1, 5.0)
    assert np.array_equal(rig.paths[-1].points, [[4.0, 0.0]])
