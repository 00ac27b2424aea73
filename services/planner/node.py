"""``asv run planner``: the local planner (Lateral BIT* on OMPL) — executor/global_path +
map/occupancy + nav/odom → planner/local_path; serves planner/replan (DESIGN "planner";
the paper's Sec. "Local Path Tracking and Control").

The callbacks only store the newest inputs. Two timers:

* ``plan`` (``rate_hz``, 5): one :meth:`~.session.PlannerSession.step` — plans when the
  global path changed, new occupied cells cut the current path, the window slides, the
  global path is free again, a replan was asked, or no path exists yet (the session's
  doc). The first solution is published the moment BIT* has it, better ones as they come.
  A search gets ``infeasible_after_s`` of *clock* time (so ``infeasible_after_s /
  ASV_TIME_SCALE`` of wall time) to find a first solution; after searches that found
  nothing, twice as long each, up to ``retry_max_factor`` times (the session's "Longer
  searches").
* ``publish`` (``publish_hz``, 5): republishes the current path with a fresh stamp (the
  controller holds on a path older than 1 s), or, once no collision-free path has existed
  for ``infeasible_after_s``, a path with ``feasible = false`` (the controller stops and
  holds) — on every tick until a path is found.

A one-point ``executor/global_path`` is the executor's hold (sampling at a target, paused,
done; ``speed_hint`` 0): the session enters hold mode and plans nothing, and the node
publishes that point as a one-point ``planner/local_path`` (``feasible``, cost 0) at once,
then at ``publish_hz`` like any path; the controller holds station at it. A global path of
two or more points ends the hold. A global path without a point, or without two distinct
points, is unusable: counted (``global_path.unusable``), health degraded for that step,
and the previous path or hold stands.

``planner/replan`` (``ReplanRequest``) answers ``ok`` at once and plans at the next step
(nothing to plan while holding).

Occupied cells stay obstacles for ``obstacle_memory_s`` (30 clock s) after they were last
seen (:mod:`.memory`): the fused grid can lose a rock while the boat avoids it.

Clearance: the vehicle description's hull half-width plus ``collision.margin_m``
(``vehicle_description`` as everywhere: "" = ``ASV_VEHICLE_DESCRIPTION``, else heron).

Health: status ok ("on the global path", "veering around obstacles", "holding station
at (x, y): the executor's hold", "idle"), degraded without odometry, without a map (the
global path is then passed on unchecked), while no path exists (the reason and for how
long) and for an unusable global path; counters ``plans``, ``trivial``, ``searches``,
``holds`` (holds entered), ``no_path``, ``longer_searches`` (searches given more time after
failed ones), ``path_cut``, ``window_slides``, ``replans_requested``,
``first_solution_ms`` and ``planning_ms`` of the last search; ``latency_ms`` the moving
average of the time to a first solution.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass, field

import numpy as np

from common import clock, vehicle
from common.config import ConfigError
from common.messages import GlobalPath, LocalPath, OccupancyGrid, Odom, ReplanRequest, Reply
from common.service import Service, ServiceConfig, run_service
from services.planner.collision import CollisionParams, Grid
from services.planner.lateral_bitstar import LateralPlanner, PlannerParams, clearance_of_hull
from services.planner.memory import ObstacleMemory
from services.planner.session import GlobalPathIn, PathOut, PlannerSession


@dataclass
class PlannerConfig(ServiceConfig):
    """The planner service's settings (TOML-overridable; the algorithm's in [planner] and
    [collision])."""

    vehicle_description: str = ""
    """Vehicle description name or path; "" = ``ASV_VEHICLE_DESCRIPTION``, else heron."""
    rate_hz: float = 5.0
    """Planning steps per clock second."""
    publish_hz: float = 5.0
    """Republish rate of the current path (clock-Hz)."""
    infeasible_after_s: float = 1.0
    """Clock seconds without a collision-free path before ``feasible = false``."""
    cut_stop_m: float = 2.0
    """A path cut by new obstacles is published cut short this far (m) before its first
    blocked point while it is replanned (:mod:`.session`)."""
    retry_max_factor: float = 1.0
    """After searches that found no path in their time, each next one gets twice the time,
    up to this many times ``infeasible_after_s`` (:mod:`.session`, "Longer searches"); 1
    (the default): off (see the session's doc for the campaign's evidence)."""
    slide_margin_m: float = 10.0
    """Replan when the boat is this close (m of arc length) to the searched window's end."""
    stale_s: float = 1.0
    """Odometry older than this (clock s) counts as none."""
    obstacle_memory_s: float = 30.0
    """Occupied cells stay obstacles this long (clock s) after last seen (``memory``)."""
    planner: PlannerParams = field(default_factory=PlannerParams)
    collision: CollisionParams = field(default_factory=CollisionParams)

    def __post_init__(self) -> None:
        if self.retry_max_factor < 1 or self.cut_stop_m < 0:
            raise ValueError("retry_max_factor must be >= 1 and cut_stop_m >= 0")
        make_planner(self)  # refuse a bad description at load (exit 2)


def make_planner(cfg: PlannerConfig) -> LateralPlanner:
    """The Lateral BIT* planner of ``cfg``, its clearance from the vehicle description."""
    try:
        v = vehicle.load(cfg.vehicle_description)
    except (ConfigError, ValueError) as e:
        raise ConfigError(f"planner: {e}") from e
    return LateralPlanner(
        cfg.planner, cfg.collision, clearance_of_hull(v.hull.width_m, cfg.collision.margin_m)
    )


class PlannerNode(Service):
    """Lateral BIT*: executor/global_path + map/occupancy + nav/odom → planner/local_path."""

    name = "planner"
    Config = PlannerConfig
    inputs = {
        GlobalPath.TOPIC: GlobalPath,
        OccupancyGrid.TOPIC: OccupancyGrid,
        Odom.TOPIC: Odom,
    }
    outputs = {LocalPath.TOPIC: LocalPath}
    serves = {ReplanRequest.TOPIC: ReplanRequest}

    def setup(self) -> None:
        cfg: PlannerConfig = self.config  # type: ignore[assignment]
        self.cfg = cfg
        self.session = PlannerSession(
            make_planner(cfg),
            cfg.infeasible_after_s,
            cfg.slide_margin_m,
            cfg.retry_max_factor,
            cfg.cut_stop_m,
        )
        self.memory = ObstacleMemory(cfg.obstacle_memory_s, cfg.collision.occupied_level)
        self._memory_seq = 0
        self._last_outcome: tuple[bool, bool] | None = None
        self._lock = threading.Lock()  # guards the inputs below
        self._out_lock = threading.Lock()  # serialises publishing
        self._gp: GlobalPath | None = None
        self._odom: Odom | None = None
        self._grid: OccupancyGrid | None = None
        self._grid_seq = 0
        self._replan: str | None = None
        self.subscribe(GlobalPath.TOPIC, self._on_global)
        self.subscribe(OccupancyGrid.TOPIC, self._on_grid)
        self.subscribe(Odom.TOPIC, self._on_odom)
        self.serve(ReplanRequest.TOPIC, self._on_replan)
        # A step that searches runs as long as its search (up to infeasible_after_s and the
        # solver's improvement time): its work paces the loop when it plans.
        self.timer(cfg.rate_hz, self._tick, name="plan", main=True, hz_is_limit=True)
        self.timer(cfg.publish_hz, self._republish, name="publish")

    # -- inputs ------------------------------------------------------------------------
    def _on_global(self, msg: GlobalPath) -> None:
        with self._lock:
            self._gp = msg

    def _on_grid(self, msg: OccupancyGrid) -> None:
        with self._lock:
            self._grid, self._grid_seq = msg, self._grid_seq + 1

    def _on_odom(self, msg: Odom) -> None:
        with self._lock:
            if self._odom is None or msg.stamp >= self._odom.stamp:
                self._odom = msg

    def _on_replan(self, req: ReplanRequest) -> Reply:
        with self._lock:
            self._replan = req.reason or "unspecified"
        self.log.info("replan requested: %s", req.reason)
        return Reply(ok=True)

    # -- the planning step -------------------------------------------------------------
    def _tick(self) -> None:
        self.step(clock.now())

    def step(self, now: float) -> None:
        """One planning step at clock time ``now`` (the timer passes ``clock.now()``)."""
        with self._lock:
            gp, odom, grid_msg, seq, replan = (
                self._gp,
                self._odom,
                self._grid,
                self._grid_seq,
                self._replan,
            )
            self._replan = None
        changed = False
        if gp is not None:
            try:
                changed = self.session.set_global_path(
                    GlobalPathIn(gp.action_id, np.asarray(gp.points, float), int(gp.edge_id))
                )
            except ValueError as e:  # no point, every point the same: nothing to follow
                self.count("global_path.unusable")
                self.set_status("degraded", f"global path {gp.action_id!r} unusable: {e}")
                return
            if changed and self.session.holding:
                x, y = self.session.hold  # type: ignore[misc]
                self.log.info("global path %s: hold at (%.1f, %.1f)", gp.action_id, x, y)
            elif changed:
                self.log.info("global path %s (%d points)", gp.action_id, len(gp.points))
        boat = None
        if odom is not None and now - odom.stamp <= self.cfg.stale_s:
            boat = np.array([odom.x, odom.y])
        grid = None
        if grid_msg is not None:
            grid = Grid.from_message(grid_msg)
            if seq != self._memory_seq:
                self.memory.update(grid, now)
                self._memory_seq = seq
            grid = self.memory.overlay(grid)
            self.counters["remembered_cells"] = len(self.memory)
        res = self.session.step(
            now,
            boat,
            grid,
            seq,
            replan,
            on_solution=self._publish,
            first_solution_s=self.cfg.infeasible_after_s / clock.scale(),
        )
        if res.plan is not None:
            pl = res.plan
            outcome = (pl.feasible, pl.trivial)
            level = logging.INFO if outcome != self._last_outcome or pl.feasible else logging.DEBUG
            self._last_outcome = outcome
            self.log.log(
                level,
                "planned (%s): %s%s in %.0f ms",
                res.planned,
                "global path" if pl.trivial else ("path" if pl.feasible else "no path"),
                f", cost {pl.cost:.1f}" if pl.feasible and not pl.trivial else f": {pl.reason}",
                pl.planning_ms,
            )
            if not pl.trivial:
                self.counters["planning_ms"] = int(round(pl.planning_ms))
                if pl.first_solution_ms is not None:
                    self.counters["first_solution_ms"] = int(round(pl.first_solution_ms))
                    self.report_latency(pl.first_solution_ms)
        for k, v in self.session.counters.items():
            self.counters[k] = v
        self.set_status(res.status, res.message)  # type: ignore[arg-type]
        out = self.session.publishable()
        if out is not None and (not out.feasible or (changed and self.session.holding)):
            self._republish()  # an infeasible path on every step; a new hold at once

    # -- output ------------------------------------------------------------------------
    def _publish(self, out: PathOut) -> None:
        with self._out_lock:
            self.publish(
                LocalPath.TOPIC,
                LocalPath(points=out.points, feasible=out.feasible, cost=out.cost),
            )

    def _republish(self) -> None:
        out = self.session.publishable()
        if out is not None:
            self._publish(out)


def main(argv: list[str] | None = None) -> int:
    return run_service(PlannerNode, argv)


if __name__ == "__main__":
    raise SystemExit(main())
