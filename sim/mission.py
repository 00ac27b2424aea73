"""``asv mission run POLICY --sim``: execute a policy against the simulator, end to end
(issue 21).

The whole onboard stack (by default vehicle, controller, perception, sonar, mapper,
planner, executor, webui; ``--services`` narrows it) and the simulator run under the
supervisor on free loopback ports with a random vehicle id (:class:`sim.stack.SimStack`),
at ``--time-scale`` (clock seconds per wall second). The run plays the operator only: it
arms the boat, sets MANUAL and sends ``executor/command start``; everything else is the
stack's. A progress line (phase, current action, targets sampled of the policy's,
distance, clock time) goes to stderr every ``progress_s`` wall seconds; the dashboard's
address and its token file are printed at start. The run ends when the executor reports
``done`` or ``aborted``, or after ``timeout`` wall seconds; then the boat is given
``settle_s`` clock seconds to come to rest on its hold and the executor's mission report
(:func:`services.executor.report.write_report`: ``report.json`` with ``completed``,
``targets_reachable``, ``targets_sampled``, ``collisions``, ``interventions``,
``distance_m``, ``expected_cost_m``, ``edges``, ``wall_s``, ``time_scale``; the Markdown
and the picture) is written into the report folder, which is also the executor's state
folder (its state, sample log, event log and track); the stack's own output goes to
``stack.log`` there.

:class:`MissionWatch` is the run's (and the mission tests') side of the bus: executor
state and events, ``sim/truth`` contacts, every service's health.
"""

from __future__ import annotations

import contextlib
import json
import math
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from common.bus import Bus
from common.bustools import wait_for_health
from common.messages import (
    ExecutorCommand,
    ExecutorEvent,
    ExecutorState,
    Health,
    SimTruth,
    VehicleCommand,
)
from mission.policy import Policy
from sim.stack import SimStack, sim_stack_args

SERVICES = (
    "vehicle",
    "controller",
    "perception",
    "sonar",
    "mapper",
    "planner",
    "executor",
    "webui",
)
"""The onboard stack a mission runs with (the simulator besides)."""
CAMERA_USERS = frozenset({"perception"})


class MissionRunError(RuntimeError):
    """The run could not start or follow the mission (the reason, with what the bus said)."""


@dataclass
class MissionWatch:
    """Executor state and events, ``sim/truth`` and every service's health, as they come.

    ``ended`` is set when the executor reports ``done`` or ``aborted``; ``contacts`` are
    the rises of the simulator's collision count, with the executor's phase then and the
    true position (ENU m)."""

    bus: Bus
    services: Sequence[str] = SERVICES
    lock: threading.Lock = field(default_factory=threading.Lock)
    states: list[tuple[int, ExecutorState]] = field(default_factory=list)  # (executor pid, msg)
    events: list[ExecutorEvent] = field(default_factory=list)
    truth: list[SimTruth] = field(default_factory=list)
    health: dict[str, Health] = field(default_factory=dict)
    contacts: list[tuple[str, float, float]] = field(default_factory=list)
    ended: threading.Event = field(default_factory=threading.Event)

    def __post_init__(self) -> None:
        self._truth_cv = threading.Condition(self.lock)
        b = self.bus
        b.subscribe(ExecutorState.TOPIC, self._on_state, latest_only=False)  # type: ignore[attr-defined]
        b.subscribe(ExecutorEvent.TOPIC, self._on_event, latest_only=False)  # type: ignore[attr-defined]
        b.subscribe(SimTruth.TOPIC, self._on_truth, latest_only=False)  # type: ignore[attr-defined]
        b.subscribe("health/*", self._on_health, msg_type=Health)

    def _on_state(self, m: ExecutorState) -> None:
        with self.lock:
            self.states.append((self.pid("executor"), m))
        if m.phase in ("done", "aborted"):
            self.ended.set()

    def _on_event(self, m: ExecutorEvent) -> None:
        with self.lock:
            self.events.append(m)

    def _on_truth(self, m: SimTruth) -> None:
        with self.lock:
            if self.truth and m.collisions > self.truth[-1].collisions:
                phase = self.states[-1][1].phase if self.states else "-"
                self.contacts.append((phase, m.x, m.y))
            self.truth.append(m)
            self._truth_cv.notify_all()

    def wait_truth(self, pred: Callable[[SimTruth], bool], timeout: float) -> bool:
        """Wait (on ``sim/truth`` arrivals, at most ``timeout`` wall s) until ``pred`` holds
        for the latest ``sim/truth``."""
        with self._truth_cv:
            return self._truth_cv.wait_for(
                lambda: bool(self.truth) and pred(self.truth[-1]), timeout=timeout
            )

    def _on_health(self, topic: str, m: Health) -> None:
        with self.lock:
            self.health[topic.split("/", 1)[1]] = m

    def pid(self, service: str) -> int:
        """The process id a service's latest health names (0 before it)."""
        h = self.health.get(service)
        return int(h.counters.get("pid", 0)) if h is not None else 0

    def state(self) -> ExecutorState | None:
        with self.lock:
            return self.states[-1][1] if self.states else None

    def query(self, topic: str, msg: Any, timeout: float = 5.0) -> bool:
        return bool(self.bus.query(topic, msg, timeout=timeout).ok)

    def arm(self, wait: Callable[[Callable[[], bool], float], bool]) -> None:
        """Arm and set MANUAL (retrying while the autopilot link comes up)."""
        if not self.wait_truth(lambda _t: True, 60.0):
            raise MissionRunError(f"no sim/truth in 60 s; {self.said()}")
        if not wait(lambda: self.query("vehicle/command", VehicleCommand(op="arm")), 60.0):
            raise MissionRunError(f"could not arm; {self.said()}")
        # A new command per try: each stamped now (a stale stamp is refused as a replay).
        manual = lambda: VehicleCommand(op="mode", mode="MANUAL")  # noqa: E731
        if not wait(lambda: self.query("vehicle/command", manual()), 20.0):
            raise MissionRunError(f"could not set MANUAL; {self.said()}")

    def start(self, wait: Callable[[Callable[[], bool], float], bool]) -> None:
        if not wait(lambda: self.query("executor/command", ExecutorCommand(op="start")), 60.0):
            raise MissionRunError(f"the executor did not start; {self.said()}")

    def said(self) -> str:
        """What the bus says now, for error messages."""
        with self.lock:
            t = self.truth[-1] if self.truth else None
            s = self.states[-1][1] if self.states else None
            ev = [f"{e.kind}: {e.text}" for e in self.events[-6:]]
            hs = {k: f"{v.status}: {v.message or '-'}" for k, v in sorted(self.health.items())}
        where = (
            "no sim/truth"
            if t is None
            else f"boat at ({t.x:.0f}, {t.y:.0f}) v {t.v:.2f} collisions {t.collisions}"
        )
        st = (
            "no executor/state"
            if s is None
            else (
                f"phase {s.phase} node {s.policy_node} visited {s.visited} edges "
                f"{''.join(s.edges)} timer {s.timer_left_s:.0f} s"
            )
        )
        return f"{where}; {st}; last events {ev}; health {hs}"

    def progress(self, n_targets: int, clock_s: float) -> str:
        """One progress line: phase, action, targets sampled, distance, clock time."""
        s = self.state()
        h = self.health.get("executor")
        dist = h.counters.get("distance_m") if h is not None else None
        if s is None:
            return f"[{clock_s:7.0f} s] waiting for the executor"
        paused = " (paused)" if s.paused else ""
        d = f"{dist:.0f} m" if isinstance(dist, int | float) else "-"
        return (
            f"[{clock_s:7.0f} s] {s.phase}{paused}: {s.last_event or '-'} | sampled "
            f"{len(s.visited)}/{n_targets} | {d} | edges {''.join(s.edges)}"
        )


def wait_until(pred: Callable[[], bool], timeout: float, step: float = 0.5) -> bool:
    """Retry ``pred`` (a bus query: arm, mode, start, answered refused until the autopilot
    link and the executor are up) every ``step`` wall s until it is true or ``timeout``
    wall s passed."""
    end = time.monotonic() + timeout
    while True:
        if pred():
            return True
        if time.monotonic() > end:
            return False
        time.sleep(step)


@dataclass
class RunResult:
    """What a mission run produced."""

    report: dict[str, Any]
    files: dict[str, Path]
    contacts: list[tuple[str, float, float]]
    url: str
    wall_s: float
    stopped: str | None = None
    """Why the run's ``stop`` hook ended it early (None: the mission ended by itself)."""


def mission_stack(
    policy: Path,
    state_dir: Path,
    scenario: str | None = "example",
    time_scale: float = 4.0,
    services: Sequence[str] = SERVICES,
    camera: bool | None = None,
    dashboard: str | None = None,
    tiles: str | Path | None = None,
    sim_args: Sequence[str] = (),
    record_dir: Path | None = None,
) -> SimStack:
    """The :class:`SimStack` a mission runs on: each service with its arguments in the
    simulator stack file (``common/stacks/sim.toml``: perception's backend), the executor
    and the webui given ``policy``, the executor's state in ``state_dir`` (the webui's in
    ``state_dir/webui``), the dashboard on ``dashboard`` with base map ``tiles``;
    ``camera`` None = on when perception runs; ``sim_args`` for ``asv run sim`` (e.g.
    ``--trace FILE``); ``record_dir``: the recorder too (``asv run recorder -o
    record_dir``: the whole bus into MCAP)."""
    cam = any(s in CAMERA_USERS for s in services) if camera is None else camera
    args = sim_stack_args()  # the simulator stack's own (perception's backend)
    for name, more in (
        ("executor", ["--policy", str(policy), "--state-dir", str(state_dir)]),
        ("webui", ["--policy", str(policy), "--state-dir", str(state_dir / "webui")]),
        ("sim", list(sim_args)),
    ):
        args[name] = args.get(name, []) + more
    if dashboard:
        args["webui"] += ["--listen", dashboard]
    if tiles:
        args["webui"] += ["--tiles", str(Path(tiles).resolve())]
    if record_dir is not None:
        services = (*[s for s in services if s != "recorder"], "recorder")
        args["recorder"] = ["-o", str(Path(record_dir).resolve())]
    return SimStack(scenario, services=services, time_scale=time_scale, camera=cam, args=args)


def run_mission(
    policy: str | Path,
    report_dir: str | Path,
    scenario: str | None = "example",
    time_scale: float = 4.0,
    services: Sequence[str] = SERVICES,
    camera: bool | None = None,
    timeout_s: float | None = None,
    settle_s: float = 60.0,
    progress_s: float = 10.0,
    dashboard: str | None = None,
    tiles: str | Path | None = None,
    out: TextIO = sys.stderr,
    record: bool = False,
    stop: Callable[[MissionWatch], str | None] | None = None,
    watch_setup: Callable[[MissionWatch], None] | None = None,
) -> RunResult:
    """Run ``policy`` against the simulator (see the module docstring). ``camera`` None =
    on when perception runs. ``timeout_s`` None = three times the policy's expected
    distance at 0.45 m/s plus 120 clock s per target, in wall s. ``dashboard``: the
    webui's HOST:PORT (default a free loopback port); ``tiles`` its base map; ``record``:
    the recorder records the whole bus into ``report_dir/log`` (MCAP); ``stop``: asked
    every ``progress_s`` wall s, a reason (str) ends the run there (a campaign's stall
    rule; the report is written and ``RunResult.stopped`` says why); ``watch_setup``: called
    with the run's :class:`MissionWatch` before the start (more subscriptions on its bus).
    Raises
    :class:`MissionRunError` when the stack cannot start or the run times out (the
    report is written all the same)."""
    from services.executor.report import write_report

    policy = Path(policy).resolve()
    pol = Policy.load(policy)
    report_dir = Path(report_dir).resolve()
    report_dir.mkdir(parents=True, exist_ok=True)
    n_targets = len(pol.graph.targets)
    if timeout_s is None:
        clock_s = pol.expected_cost / 0.45 + 120.0 * n_targets
        timeout_s = 3.0 * clock_s / time_scale + 120.0
    record_dir = report_dir / "log" if record else None
    stack = mission_stack(policy, report_dir, scenario, time_scale, services, camera,
                          dashboard, tiles, record_dir=record_dir)  # fmt: skip
    services = stack.services  # the recorder among them when recording
    t0 = time.monotonic()
    log_path = report_dir / "stack.log"
    print(f"the stack's logs: {log_path}", file=out, flush=True)
    if record_dir is not None:
        print(f"recording the bus into {record_dir} (asv log summary FILE)", file=out, flush=True)
    with (
        log_path.open("a", encoding="utf-8") as logf,
        contextlib.redirect_stderr(logf),  # the supervisor relays the children's lines here
        stack as st,
    ):
        bus = st.client()
        watch = MissionWatch(bus, services)
        if watch_setup is not None:
            watch_setup(watch)
        where = dashboard or f"127.0.0.1:{st.ports['webui']}"
        url = f"http://{where}/?vehicle={st.vehicle}"
        if "webui" in services:
            print(
                f"dashboard {url} (operator token in {report_dir / 'webui' / 'operator-token'})",
                file=out,
                flush=True,
            )
        silent = wait_for_health(bus, ("sim", *services), 120.0)
        if silent:
            raise MissionRunError(f"no health from {sorted(silent)} in 120 s; {watch.said()}")
        watch.arm(wait_until)
        watch.start(wait_until)
        c0 = time.monotonic()
        stopped: str | None = None
        while not watch.ended.wait(progress_s):
            clock_s = (time.monotonic() - c0) * time_scale
            print(watch.progress(n_targets, clock_s), file=out, flush=True)
            if stop is not None and (stopped := stop(watch)):
                print(f"stopped: {stopped}", file=out, flush=True)
                break
            if time.monotonic() - t0 > timeout_s:
                break
        ended = watch.ended.is_set()
        if ended:  # the boat comes to rest on its hold before the stack stops
            home = pol.graph.xy[pol.graph.start] if pol.graph.xy is not None else None

            def at_rest(t: SimTruth) -> bool:
                near = home is None or math.hypot(t.x - home[0], t.y - home[1]) < 15.0
                return abs(t.v) < 0.2 and near

            watch.wait_truth(at_rest, settle_s / time_scale + 10.0)
        print(watch.progress(n_targets, (time.monotonic() - c0) * time_scale), file=out)
        said = watch.said()
    files = write_report(report_dir, policy, tiles=tiles)
    report = json.loads(files["json"].read_text())
    if not ended and stopped is None:
        raise MissionRunError(
            f"the mission did not end within {timeout_s:.0f} wall s (report written to "
            f"{files['json']}); {said}"
        )
    return RunResult(
        report, files, list(watch.contacts), url, time.monotonic() - t0, stopped=stopped
    )


def summary(res: RunResult) -> str:
    """Three lines: outcome, targets and distance, safety."""
    r = res.report
    sampled, reach = r.get("targets_sampled", []), r.get("targets_reachable", [])
    exp = r.get("expected_cost_m")
    dist = r.get("distance_m")
    return "\n".join(
        [
            f"mission {'completed' if r.get('completed') else 'NOT completed'} "
            f"({r.get('status')}) in {res.wall_s:.0f} s wall at {r.get('time_scale')}x",
            f"sampled {len(sampled)} of {len(reach)} reachable targets; "
            f"{dist if dist is None else round(dist)} m driven, policy expected "
            f"{exp if exp is None else round(exp)} m",
            f"collisions {r.get('collisions')}, interventions {r.get('interventions')}; "
            f"report {res.files['md']}",
        ]
    )
