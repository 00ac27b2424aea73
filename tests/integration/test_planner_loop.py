"""The local planner in the loop, as real processes on a real router.

1. **Closed loop** (scenario ``planner-obstacles``, sim/scenarios/planner-obstacles.toml):
   simulator (camera on) → vehicle, sonar, perception → mapper → planner → controller →
   vehicle → the simulated boat. The test plays the executor: it arms the boat and
   publishes a 150 m straight ``executor/global_path`` north from the start (150, 400) at
   1 Hz; it never publishes ``planner/local_path`` (the planner does). On the way: a
   submerged rock on the path 50 m out (only the sonar can see it) and a floating log
   across it 100 m out (only the camera can). Verdict from ``sim/truth``: no collision,
   and 15 m (along the path) past each obstacle the boat is back within 2 m of the global
   path. Time scale 1, like the sensing-stack test: the rendered camera and the learnt
   segmentation are what a busy 2-core machine keeps up with.

2. **No way through** (scenario ``tracking``, no sensors, no mapper): the test itself
   publishes ``map/occupancy`` around the boat (80 m x 80 m at 0.5 m, all free) and the
   global path; once the boat is under way a wall of occupied cells across the whole grid
   appears 10 m ahead of it (wider than the planner's window): the planner must say
   ``feasible = false``, the controller (real process) must bring the thrust to (near)
   zero — |left|, |right| <= 0.1 for 5 clock s, then 5 more — with the boat at rest, and
   the boat must stay short of the wall. Time scale 2 (no camera), as the closed-loop
   controller tests.

Waits are on events (``wait_for`` on what ``sim/truth`` and the planner say) with
generous wall-clock timeouts; a failure says where the boat was and what health said.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

import numpy as np
import pytest
from support.helpers import wait_for
from support.polyline import dist_and_progress

from common import clock
from common.messages import (
    GlobalPath,
    Health,
    LocalPath,
    OccupancyGrid,
    SimTruth,
    Thrust,
    VehicleCommand,
)
from sim.stack import SimStack

SPEED = 0.8  # m/s, the global path's speed hint (the controller's default cruise)
OCCUPIED = 166  # the mapper's obstacle level (p >= 0.65), for the diagnostics only

# Closed loop: the scenario's geometry (sim/scenarios/planner-obstacles.toml).
LOOP_SCALE = 1.0
START = np.array([150.0, 400.0])
RUN_M = 150.0
ROCK = (150.0, 450.0, 1.0)  # x, y, radius (m); top 0.15 m under the surface
LOG = (147.0, 500.0, 153.0, 500.0, 0.25)  # x0, y0, x1, y1, radius (m)
OBSTACLES = (("rock", 50.0), ("log", 100.0))  # along-path position of each (m)
BACK_AFTER_M = 15.0
BACK_WITHIN_M = 2.0
END_WITHIN_M = 3.0

# No way through.
WALL_SCALE = 2.0
GRID_RES = 0.5
WALL_AHEAD_M, WALL_THICK_M = 10.0, 2.0
# Near zero: the controller's station keeping (it holds where it lost its path) ends in a
# limit cycle of |thrust| 0.045-0.052 (period ~20 clock s, +-2 cm, +-0.02 m/s) in calm
# water with exact GPS, so 0.05 would sit on its edge; cruising is 0.5-0.6.
THRUST_ZERO = 0.1
AT_REST_MPS = 0.05
SETTLE_S = 5.0  # clock s of near-zero thrust that count as stopped (> its ~5 s surge period)


def north(x: float, y: float, length: float) -> np.ndarray:
    """A straight path north from (x, y), a point per metre."""
    s = np.linspace(0.0, length, int(round(length)) + 1)
    return np.column_stack([np.full_like(s, x), y + s])


def seg_dist(px: float, py: float, x0: float, y0: float, x1: float, y1: float) -> float:
    dx, dy = x1 - x0, y1 - y0
    t = min(1.0, max(0.0, ((px - x0) * dx + (py - y0) * dy) / (dx * dx + dy * dy)))
    return math.hypot(px - (x0 + t * dx), py - (y0 + t * dy))


class Rig:
    """The test's side of the bus: sim/truth, planner/local_path, control/thrust and health
    recorded; arming; a 'where is the boat, what does health say' line for failures."""

    def __init__(self, bus, services: tuple[str, ...], path: np.ndarray) -> None:  # noqa: ANN001
        self.bus = bus
        self.path = path
        self.lock = threading.Lock()
        self.truth: list[SimTruth] = []
        self.paths: list[LocalPath] = []
        self.thrust: list[tuple[float, Thrust]] = []  # (clock time received, message)
        self.health: dict[str, Health] = {}
        self.changes: list[tuple[float, str, str]] = []  # (progress m, service, "status: msg")
        bus.subscribe(SimTruth.TOPIC, self._on_truth, latest_only=False)
        bus.subscribe(LocalPath.TOPIC, self._on_path, latest_only=False)
        bus.subscribe(Thrust.TOPIC, self._on_thrust, latest_only=False)
        for s in ("sim", *services):
            bus.subscribe(f"health/{s}", lambda m, s=s: self._on_health(s, m), msg_type=Health)
        assert wait_for(lambda: self.truth, 60.0), f"no sim/truth in 60 s; {self.said()}"

    def _on_truth(self, m: SimTruth) -> None:
        with self.lock:
            self.truth.append(m)

    def _on_path(self, m: LocalPath) -> None:
        with self.lock:
            self.paths.append(m)

    def _on_thrust(self, m: Thrust) -> None:
        with self.lock:
            self.thrust.append((clock.now(), m))

    def _on_health(self, s: str, m: Health) -> None:
        with self.lock:
            old = self.health.get(s)
            self.health[s] = m
            t = self.truth[-1] if self.truth else None
        if old is None or (old.status, old.message) != (m.status, m.message):
            s_m = dist_and_progress(self.path, np.array([t.x, t.y]))[1] if t else math.nan
            self.changes.append((s_m, s, f"{m.status}: {m.message or '-'}"))

    def transitions(self, *services: str) -> str:
        """The health changes of ``services`` and where along the path they came."""
        with self.lock:
            ch = [c for c in self.changes if c[1] in services]
        return "; ".join(f"@{s_m:.1f} m {svc} {text}" for s_m, svc, text in ch)

    def arm(self) -> None:
        def ok(**kw) -> bool:  # noqa: ANN003
            return self.bus.query(VehicleCommand.TOPIC, VehicleCommand(**kw), timeout=5.0).ok

        assert wait_for(lambda: ok(op="arm"), 60.0, step=0.5), f"could not arm; {self.said()}"
        assert wait_for(lambda: ok(op="mode", mode="MANUAL"), 20.0, step=0.5), self.said()

    def last(self) -> SimTruth:
        with self.lock:
            return self.truth[-1]

    def progress(self) -> float:
        t = self.last()
        return dist_and_progress(self.path, np.array([t.x, t.y]))[1]

    def collisions(self) -> int:
        with self.lock:
            return max(m.collisions for m in self.truth)

    def said(self) -> str:
        """Where the boat is and what health and the planner said (for failure messages)."""
        with self.lock:
            t = self.truth[-1] if self.truth else None
            health = dict(self.health)
            paths = list(self.paths)
        if t is None:
            where = "no sim/truth yet"
        else:
            d, s = dist_and_progress(self.path, np.array([t.x, t.y]))
            where = (
                f"boat at ({t.x:.1f}, {t.y:.1f}) yaw {math.degrees(t.yaw):.0f} deg, "
                f"v {t.v:.2f} m/s, {s:.1f} m along the global path, {d:.2f} m off it, "
                f"collisions {t.collisions}, in_contact {t.in_contact}"
            )
        if paths:
            lp = paths[-1]
            plan = (
                f"{len(paths)} local paths ({sum(not p.feasible for p in paths)} infeasible), "
                f"last feasible={lp.feasible} n={len(lp.points)} cost={lp.cost:.1f} "
                f"age {clock.now() - lp.stamp:.1f} s"
            )
        else:
            plan = "no planner/local_path"
        hs = {k: f"{v.status}: {v.message or '-'} ({v.loop_hz:.1f} Hz)" for k, v in health.items()}
        return f"{where}; {plan}; health {hs}"


class Publisher:
    """Publishes the global path at 1 clock-Hz (and, if given, ``grid()`` at ~7 clock-Hz)
    on a background thread until stopped."""

    def __init__(
        self,
        bus,  # noqa: ANN001 - common.bus.Bus
        path: np.ndarray,
        grid: Callable[[], OccupancyGrid] | None = None,
    ) -> None:
        self.bus = bus
        self.path = path
        self.grid = grid
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        last_gp = -math.inf
        while not self.stop.is_set():
            now = clock.monotonic()
            if now - last_gp >= 1.0:
                gp = GlobalPath(
                    action_id="planner-test",
                    points=self.path,
                    speed_hint=SPEED,
                    goal_tolerance_m=1.0,
                    edge_id=-1,
                )
                self.bus.publish(GlobalPath.TOPIC, gp)
                last_gp = now
            if self.grid is not None:
                self.bus.publish(OccupancyGrid.TOPIC, self.grid())
            clock.sleep(0.15 if self.grid is not None else 0.25)

    def __enter__(self) -> Publisher:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(5.0)


# ------------------------------------------------------------------------ closed loop


class MapWatch:
    """Where (boat progress, m) each obstacle showed up occupied on map/occupancy, and
    where it went off again (diagnostics: an obstacle that flickers makes the planner
    return to the global path and veer again)."""

    def __init__(self, rig: Rig) -> None:
        self.rig = rig
        self.first: dict[str, float] = {}
        self.flips: dict[str, list[str]] = {"rock": [], "log": []}
        self._on: dict[str, bool] = {"rock": False, "log": False}
        rig.bus.subscribe(OccupancyGrid.TOPIC, self._on_grid)

    def summary(self) -> str:
        return "; ".join(f"{k} {' '.join(v) or 'never'}" for k, v in self.flips.items())

    def _peak(self, g: OccupancyGrid, x0: float, y0: float, x1: float, y1: float) -> int:
        c0 = int((min(x0, x1) - g.origin_x) // g.resolution)
        c1 = int((max(x0, x1) - g.origin_x) // g.resolution) + 1
        r0 = int((min(y0, y1) - g.origin_y) // g.resolution)
        r1 = int((max(y0, y1) - g.origin_y) // g.resolution) + 1
        c0, c1 = max(c0, 0), min(c1, g.width)
        r0, r1 = max(r0, 0), min(r1, g.height)
        if c0 >= c1 or r0 >= r1:
            return 0
        return int(g.prob[r0:r1, c0:c1].max())

    def _on_grid(self, g: OccupancyGrid) -> None:
        if not self.rig.truth:
            return
        x, y, r = ROCK
        boxes = {
            "rock": (x - r, y - r, x + r, y + r),
            "log": (LOG[0], LOG[1] - 0.5, LOG[2], LOG[3] + 0.5),
        }
        s_m = self.rig.progress()
        for name, box in boxes.items():
            on = self._peak(g, *box) >= OCCUPIED
            if on and name not in self.first:
                self.first[name] = s_m
            if on != self._on[name]:
                self._on[name] = on
                self.flips[name].append(f"{'on' if on else 'off'}@{s_m:.1f}")


def _wait_progress(rig: Rig, watch: MapWatch, target_m: float, timeout_s: float, what: str) -> None:
    """Wait until the boat is ``target_m`` along the path (or it collided)."""
    wait_for(lambda: rig.progress() >= target_m or rig.collisions() > 0, timeout_s, step=0.2)
    history = (
        f"planner/controller health: {rig.transitions('planner', 'controller')}; "
        f"obstacles on map/occupancy (on/off at progress m): {watch.summary()}"
    )
    assert rig.collisions() == 0, f"collision on the way to {what}: {rig.said()}; {history}"
    assert rig.progress() >= target_m, (
        f"not {target_m:.0f} m along the path ({what}) after {timeout_s:.0f} s: {rig.said()}; "
        f"{history}"
    )


@pytest.mark.closed_loop  # 9 of 9 since the guided planner (5 of 6 before); make test-loop
@pytest.mark.timeout(900)  # ~4 min at time scale 1; the waits' budgets allow a loaded machine
def test_avoids_a_sonar_only_rock_and_a_camera_only_log_and_rejoins_the_path() -> None:
    t_wall = time.monotonic()
    services = ("vehicle", "controller", "sonar", "perception", "mapper", "planner")
    path = north(*START, RUN_M)
    with SimStack("planner-obstacles", services=services, time_scale=LOOP_SCALE, camera=True) as st:
        rig = Rig(st.client(), services, path)
        watch = MapWatch(rig)
        with Publisher(rig.bus, path):
            assert wait_for(lambda: rig.paths, 90.0), f"no planner/local_path: {rig.said()}"
            rig.arm()
            # Nominal times at SPEED: 81 s, 62 s, 44 s; allow a loaded machine 2.5x + 30 s.
            marks = [(s + BACK_AFTER_M, f"{BACK_AFTER_M:.0f} m past the {n}") for n, s in OBSTACLES]
            done = 0.0
            for target, what in (*marks, (RUN_M - END_WITHIN_M, "the end")):
                budget = 2.5 * (target - done) / (SPEED * LOOP_SCALE) + 30.0
                _wait_progress(rig, watch, target, budget, what)
                done = target
            end_ok = wait_for(
                lambda: (
                    math.hypot(rig.last().x - path[-1, 0], rig.last().y - path[-1, 1])
                    < END_WITHIN_M
                ),
                60.0,
                step=0.2,
            )
            assert end_ok, f"not within {END_WITHIN_M} m of the end: {rig.said()}"
        with rig.lock:
            truth = list(rig.truth)
            paths = list(rig.paths)
        said = rig.said()
        changes = rig.transitions("planner", "controller", "mapper", "perception", "sonar")
    wall = time.monotonic() - t_wall

    xy = np.array([[m.x, m.y] for m in truth])
    dp = np.array([dist_and_progress(path, p) for p in xy])  # (cross-track, progress)
    x, y, r = ROCK
    rock_gap = float((np.hypot(xy[:, 0] - x, xy[:, 1] - y) - r).min())
    log_gap = min(seg_dist(px, py, *LOG[:4]) for px, py in xy) - LOG[4]
    back = {}
    for name, s in OBSTACLES:
        after = np.flatnonzero(dp[:, 1] >= s + BACK_AFTER_M)
        back[name] = float(dp[after[0], 0]) if len(after) else math.nan
    veer = {
        name: float(dp[(dp[:, 1] > s - 15) & (dp[:, 1] < s + 15), 0].max()) for name, s in OBSTACLES
    }
    offs = [
        float(np.abs(p.points[:, 0] - START[0]).max())
        for p in paths
        if p.feasible and len(p.points)
    ]
    print(
        f"\nplanner loop: {wall:.0f} s wall; boat centre to the rock's edge min "
        f"{rock_gap:.2f} m, to the log's surface min {log_gap:.2f} m; max cross-track near "
        f"the rock {veer['rock']:.2f} m, near the log {veer['log']:.2f} m, overall "
        f"{dp[:, 0].max():.2f} m; cross-track {BACK_AFTER_M:.0f} m past the rock "
        f"{back['rock']:.2f} m, past the log {back['log']:.2f} m; on the map at progress "
        f"{watch.first}; {len(paths)} local paths, {sum(not p.feasible for p in paths)} "
        f"infeasible, max lateral offset {max(offs, default=0.0):.2f} m; collisions "
        f"{max(m.collisions for m in truth)}"
    )
    for name, s_obs in OBSTACLES:
        near = [
            f"{s_m:.0f}:{d:.1f}/{m.v:.2f}"
            for (d, s_m), m in zip(dp, truth, strict=True)
            if s_obs - 15 <= s_m <= s_obs + 17
        ]
        print(f"{name} (progress m:cross-track m/speed m/s) " + " ".join(near[::10]))
    print(f"health changes: {changes}")
    print(f"on the map (on/off at progress m): {watch.summary()}")
    assert max(m.collisions for m in truth) == 0, f"collided: {said}"
    for name, _ in OBSTACLES:
        assert back[name] <= BACK_WITHIN_M, (
            f"{BACK_AFTER_M:.0f} m past the {name} the boat was {back[name]:.2f} m off the "
            f"global path (limit {BACK_WITHIN_M} m); max cross-track near it {veer[name]:.2f} m; "
            f"at the end: {said}"
        )


# ----------------------------------------------------------------------- no way through


class WallGrid:
    """A ``size_m`` square grid at 0.5 m centred on the boat (origin on the 0.5 m lattice),
    all free; with ``wall_y`` set, every cell whose centre is in [wall_y, wall_y + 2 m) is
    occupied, across the whole width. 120 m by default: wider than the planner's widest
    window (100 m), so no way round the wall's ends through unknown cells."""

    def __init__(self, rig: Rig, size_m: float = 120.0) -> None:
        self.rig = rig
        self.wall_y: float | None = None
        self.size_m = size_m
        self.n = int(round(size_m / GRID_RES))

    def __call__(self) -> OccupancyGrid:
        t = self.rig.last()
        ox = math.floor((t.x - self.size_m / 2) / GRID_RES) * GRID_RES
        oy = math.floor((t.y - self.size_m / 2) / GRID_RES) * GRID_RES
        prob = np.zeros((self.n, self.n), np.uint8)
        if self.wall_y is not None:
            yc = oy + (np.arange(self.n) + 0.5) * GRID_RES
            prob[(yc >= self.wall_y) & (yc < self.wall_y + WALL_THICK_M), :] = 255
        return OccupancyGrid(
            origin_x=ox,
            origin_y=oy,
            resolution=GRID_RES,
            width=self.n,
            height=self.n,
            prob=prob,
        )


def _thrust_trace(thrust: list[tuple[float, Thrust]], t0: float) -> str:
    """Max |thrust| per 5 clock seconds from ``t0`` (for the failure messages)."""
    out = []
    for k in range(int((thrust[-1][0] - t0) // 5.0) + 1 if thrust else 0):
        w = [th for tc, th in thrust if t0 + 5 * k <= tc < t0 + 5 * (k + 1)]
        if w:
            out.append(f"+{5 * k}s {max(max(abs(t.left), abs(t.right)) for t in w):.3f}")
    return " ".join(out)


def test_a_wall_across_the_window_makes_the_path_infeasible_and_the_boat_stops() -> None:
    t_wall = time.monotonic()
    services = ("vehicle", "controller", "planner")
    with SimStack("tracking", services=services, time_scale=WALL_SCALE) as st:
        bus = st.client()
        # The path starts at the boat's true start pose (tracking.toml: (150, 400) north).
        path = north(*START, 60.0)
        rig = Rig(bus, services, path)
        t0 = rig.last()
        grid = WallGrid(rig)
        with Publisher(bus, path, grid):
            assert wait_for(lambda: any(p.feasible for p in rig.paths), 90.0), (
                f"no feasible planner/local_path over a free grid: {rig.said()}"
            )
            rig.arm()
            moving = wait_for(lambda: rig.last().v > 0.4 and rig.progress() > 2.0, 90.0, 0.1)
            assert moving, f"the boat did not get under way on a free grid: {rig.said()}"
            with rig.lock:
                n_before = len(rig.paths)
            y_wall = rig.last().y + WALL_AHEAD_M
            grid.wall_y = y_wall
            t_wall_set = clock.now()

            def infeasible() -> bool:
                with rig.lock:
                    return any(not p.feasible for p in rig.paths[n_before:])

            assert wait_for(infeasible, 30.0, 0.05), (
                f"no feasible=false local path within 30 s of a wall at y = {y_wall:.1f}: "
                f"{rig.said()}"
            )

            def settled() -> bool:
                # Station keeping brakes, may back up to where it lost its path, then
                # rests: every thrust of the last SETTLE_S clock seconds near zero.
                now = clock.now()
                with rig.lock:
                    recent = [th for tc, th in rig.thrust if tc >= now - SETTLE_S]
                    first = rig.thrust[0][0] if rig.thrust else now
                return now - first > SETTLE_S and all(
                    abs(th.left) <= THRUST_ZERO and abs(th.right) <= THRUST_ZERO for th in recent
                )

            t_infeasible = clock.now()  # (within 0.05 s of the first feasible=false)
            if not wait_for(settled, 90.0, 0.05):
                with rig.lock:
                    thrust = list(rig.thrust)
                pytest.fail(
                    f"thrust not brought to zero (|left|, |right| <= {THRUST_ZERO} for "
                    f"{SETTLE_S:.0f} clock s) within 90 s of feasible=false; max |thrust| per "
                    f"5 clock s since: {_thrust_trace(thrust, t_infeasible)}; {rig.said()}"
                )
            settle_s = clock.now() - t_infeasible
            t_still = clock.now()
            clock.sleep(5.0)  # keep watching: it must stay at zero
            with rig.lock:
                after = [th for tc, th in rig.thrust if tc >= t_still]
                later = rig.paths[n_before:]
                truth = list(rig.truth)
                thrust = list(rig.thrust)
            said = rig.said()
    wall = time.monotonic() - t_wall
    worst = max((max(abs(th.left), abs(th.right)) for th in after), default=math.nan)
    y_max = max(m.y for m in truth)
    print(
        f"\nwall: {wall:.0f} s wall; start ({t0.x:.1f}, {t0.y:.1f}), wall at y = {y_wall:.1f}, "
        f"boat's farthest y {y_max:.1f} ({y_wall - y_max:.1f} m short); {len(after)} thrust "
        f"samples over 5 s after it read zero for {SETTLE_S:.0f} s "
        f"({settle_s:.1f} clock s after feasible=false), max |thrust| {worst:.3f}, "
        f"max |v| {max(abs(m.v) for m in truth if m.stamp >= t_still):.3f} m/s; "
        f"feasible=false {t_infeasible - t_wall_set:.1f} clock s after the wall appeared; "
        f"{len(later)} local paths after the wall, "
        f"{sum(p.feasible for p in later)} of them feasible"
    )
    trace = " ".join(
        f"{tc - t_infeasible:+.1f}:{th.left:+.2f}/{th.right:+.2f}"
        for tc, th in thrust[::5]
        if tc >= t_infeasible - 2.0
    )
    print(f"thrust (clock s from feasible=false: left/right) {trace}")
    assert len(after) >= 20, f"only {len(after)} control/thrust messages in 5 s: {said}"
    assert worst <= THRUST_ZERO, f"thrust came back to {worst:.3f} while held: {said}"
    v_max = max(abs(m.v) for m in truth if m.stamp >= t_still)
    assert v_max <= AT_REST_MPS, f"the boat still moves ({v_max:.2f} m/s) while held: {said}"
    assert y_max < y_wall, f"the boat reached the wall (y {y_max:.1f} >= {y_wall:.1f}): {said}"
    assert not later[-1].feasible, f"the planner found a way through the wall: {said}"
