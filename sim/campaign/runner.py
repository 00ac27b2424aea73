"""The autonomy campaign's runner: draw missions, run each on an isolated stack, record.

Source: issue 25 (randomized simulated missions: per mission completed, targets sampled /
reachable, collisions, interventions - the mission stalled with no progress for a
configured time, needed an operator command, or hit the wall-clock cap -, distance vs the
policy's expected cost and vs the optimum of the drawn world, planner infeasible time, edge
outcomes decided right or wrong); Huang, Dugmag, Barfoot, Shkurti, "Stochastic Planning for
ASV Navigation Using Satellite Images", ICRA 2023 (interventions per mission as the
bottom line of its field trials).

One mission (:func:`run_one`): :func:`sim.campaign.world.draw_mission` writes its world
(lake, graph, exact policy, scenario with the drawn truth and the scattered obstacles)
under ``DIR/missions/<set>-<seed:05d>/``, then :func:`sim.mission.run_mission` runs the
whole onboard stack and the simulator on their own free loopback ports and vehicle id (so
missions run side by side) at ``time_scale``; the executor's report lands in ``.../run/``.
The run is watched for a **stall** (:class:`StallRule`): the boat within
``stall_radius_m`` (3 m) for ``stall_s`` (180) clock seconds while not sampling ends it
with the intervention "stalled"; running past the wall-clock cap (``run_mission``'s
timeout) is the intervention "wall-clock cap"; operator commands in the executor's report
count as they are. A hard case's early verdict (:mod:`sim.campaign.hardcases`: e.g. the
boat 15 m past the rock garden, the first collision) ends the run as soon as it is known;
it is recorded as ``stopped`` ("verdict: ..."), the mission not completed but no
intervention, and the set's success rule reads it. The planner's infeasible time integrates
its ``no_path_ms`` health counter (the time since it last had a path) over the run.

The campaign (:func:`run_campaign`): missions ``0..N-1`` with seeds ``S * 1000 + i``, the
finished ones (``results.jsonl``) skipped, the rest run by ``workers`` processes (a local
``spawn`` pool: each stack needs about two cores) and each record appended to
``DIR/results.jsonl`` as it comes back (:mod:`sim.campaign.results`). A mission that raises
is recorded with status ``error`` and retried by the next run.
"""

from __future__ import annotations

import json
import logging
import math
import multiprocessing
import os
import sys
import time
import traceback
from collections.abc import Callable, Iterator, Mapping
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path

from common.messages import Health
from sim.campaign import hardcases
from sim.campaign.results import MissionRecord, ResultsLog, score_edges
from sim.campaign.world import MissionSpec, WorldConfig, draw_mission, mission_name
from sim.mission import SERVICES, MissionRunError, MissionWatch, run_mission

log = logging.getLogger("asv.campaign")


@dataclass
class RunConfig:
    """How each mission is run (the campaign TOML's ``[run]``); clock seconds unless
    named wall."""

    time_scale: float = 2.0
    """Clock s per wall s: what the whole stack keeps up with on 2 cores (the log missions
    of seed 1 at 2x: every loop overran in < 3 % of its iterations; at 3x the simulator's,
    perception's and the planner's in 9-24 %, and one of the two collided)."""
    stall_s: float = 180.0
    """No progress (the boat within ``stall_radius_m``) for this long, not sampling: an
    intervention ("stalled"); the mission ends there."""
    stall_radius_m: float = 3.0
    timeout_s: float | None = None
    """The wall-clock cap (wall s); None = run_mission's (three times the policy's expected
    distance at 0.45 m/s plus 120 s per target)."""
    services: tuple[str, ...] = SERVICES
    progress_s: float = 5.0
    """How often (wall s) the stall rule looks."""
    record: bool = False
    """Record each mission's whole bus into ``run/log/`` (MCAP, ~28 MB for a 200 s garden
    run; ``asv campaign run --record``): a failure can then be looked at and its inputs
    replayed into the mapper or the sonar filter offline."""


@dataclass
class StallRule:
    """ "The mission stalled": the true position stayed within ``radius_m`` for ``stall_s``
    clock seconds while the executor was moving, attempting or returning."""

    stall_s: float
    radius_m: float
    since: float | None = None
    anchor: tuple[float, float] | None = None

    def __call__(self, watch: MissionWatch) -> str | None:
        with watch.lock:
            t = watch.truth[-1] if watch.truth else None
            s = watch.states[-1][1] if watch.states else None
        if t is None or s is None or s.phase not in ("moving", "attempting", "returning"):
            self.since, self.anchor = None, None
            return None
        if self.anchor is None or math.dist(self.anchor, (t.x, t.y)) > self.radius_m:
            self.since, self.anchor = t.stamp, (t.x, t.y)
            return None
        assert self.since is not None
        if t.stamp - self.since >= self.stall_s:
            return (
                f"stalled {t.stamp - self.since:.0f} s within {self.radius_m:g} m of "
                f"({t.x:.0f}, {t.y:.0f}) while {s.phase}"
            )
        return None


@dataclass
class InfeasibleClock:
    """Clock seconds the planner had no path: its ``no_path_ms`` health counter (the wait
    since its last path), integrated over its 1 Hz health messages."""

    seconds: float = 0.0
    last: float = field(default=0.0)

    def __call__(self, m: Health) -> None:
        wait_s = m.counters.get("no_path_ms", 0) / 1e3
        # It grew since the last message, or restarted (a path came, then none again).
        self.seconds += wait_s - self.last if wait_s >= self.last else wait_s
        self.last = wait_s


def success(spec: MissionSpec, rec: dict) -> bool:
    """The scenario set's success rule (:data:`sim.campaign.hardcases.SCENARIO_SETS`; an
    unknown set: ``random``'s); ``random``: completed with every target reachable in the
    drawn world sampled, no collision and no intervention. ``rec``: ``completed``,
    ``targets_sampled``, ``collisions``, ``interventions``, and for the hard cases
    ``edges`` (as decided) and ``stopped`` (why the run was ended early)."""
    return hardcases.success(spec, rec)


def stop_rule(spec: MissionSpec, stall: StallRule) -> Callable[[MissionWatch], str | None]:
    """The run's ``stop`` hook: the stall rule and the scenario set's early verdict (its
    run hook, e.g. past the rock garden), both asked each time; the stall wins a tie."""
    case = hardcases.SCENARIO_SETS.get(spec.scenario_set)
    verdict = case.verdict(spec) if case is not None and case.verdict is not None else None
    if verdict is None:
        return stall

    def stop(watch: MissionWatch) -> str | None:
        stalled, said = stall(watch), verdict(watch)
        return stalled or said

    return stop


def overrun_rates(health: Mapping[str, Health]) -> dict[str, float]:
    """Service -> the fraction of its main loop's iterations that overran their period
    (its health counters ``loop_overruns`` / ``loops``, ``common.service``), for the services
    whose latest health has them: near 0 while the machine keeps up with the time scale."""
    out = {}
    for name, h in sorted(health.items()):
        loops = h.counters.get("loops", 0)
        if loops > 0 and "loop_overruns" in h.counters:
            out[name] = round(min(1.0, h.counters["loop_overruns"] / loops), 4)
    return out


def run_one(spec: MissionSpec, root: Path, cfg: RunConfig) -> MissionRecord:
    """Run the drawn mission ``spec`` (its files under ``root / "missions" / id``) and
    return its record (module docstring). Raises what the stack raises when it cannot
    start (the caller records an error)."""
    run_dir = spec.dir / "run"
    stall = StallRule(cfg.stall_s, cfg.stall_radius_m)
    infeasible = InfeasibleClock()
    watches: list[MissionWatch] = []

    def setup(w: MissionWatch) -> None:
        watches.append(w)
        w.bus.subscribe("health/planner", infeasible, msg_type=Health)

    log_path = spec.dir / "run.log"
    t0 = time.monotonic()
    with log_path.open("a", encoding="utf-8") as out:
        try:
            res = run_mission(
                spec.policy,
                run_dir,
                scenario=str(spec.scenario),
                time_scale=cfg.time_scale,
                services=cfg.services,
                timeout_s=cfg.timeout_s,
                progress_s=cfg.progress_s,
                out=out,
                record=cfg.record,
                stop=stop_rule(spec, stall),
                watch_setup=setup,
            )
            report, stopped = res.report, res.stopped
        except MissionRunError as e:
            if "did not end within" not in str(e):
                raise
            report = json.loads((run_dir / "report.json").read_text())
            stopped = "wall-clock cap"
    # The run was ended: stalled, or the cap (interventions), or a hard case's verdict (not).
    stops = [stopped] if stopped and not hardcases.is_verdict(stopped) else []
    operator = int(report.get("interventions", 0))
    reasons = stops + ["operator command"] * operator
    decided = {str(k): str(v) for k, v in (report.get("edges") or {}).items()}
    truth = {str(k): v for k, v in spec.truth.items()}
    correct, wrong = score_edges({k: v for k, v in decided.items() if k in truth}, truth)
    rec = {
        "targets_sampled": _count(report.get("targets_sampled")),
        "completed": bool(report.get("completed")) and not stopped,
        "collisions": int(report.get("collisions", 0)),
        "interventions": len(reasons),
        "edges": decided,
        "stopped": stopped,
    }
    png = run_dir / "report.png"
    return MissionRecord(
        mission_id=spec.mission_id,
        seed=spec.seed,
        scenario_set=spec.scenario_set,
        status="finished",
        error=None,
        completed=rec["completed"],
        targets_sampled=rec["targets_sampled"],
        targets_reachable=int(spec.targets_reachable),
        collisions=rec["collisions"],
        interventions=rec["interventions"],
        intervention_reasons=reasons,
        distance_m=float(report.get("distance_m", 0.0)),
        expected_cost_m=float(spec.expected_cost_m),
        optimum_m=float(spec.optimum_m),
        planner_infeasible_s=round(infeasible.seconds, 1),
        edges=decided,
        edges_truth=truth,
        edge_decisions_correct=correct,
        edge_decisions_wrong=wrong,
        success=success(spec, rec),
        wall_s=round(time.monotonic() - t0, 1),
        report_dir=os.path.relpath(run_dir, root),
        track_png=os.path.relpath(png, root) if png.is_file() else None,
        stopped=stopped,
        time_scale=cfg.time_scale,
        loop_overruns=_overruns(watches),
    )


def _overruns(watches: list[MissionWatch]) -> dict[str, float] | None:
    if not watches:
        return None
    with watches[0].lock:
        return overrun_rates(dict(watches[0].health))


def _count(v: object) -> int:
    """A report's target field: a list of target ids (the executor's report), or a count."""
    return len(v) if isinstance(v, list) else int(v or 0)  # type: ignore[arg-type]


def mission_ids(n: int, seed: int, scenario_set: str) -> list[tuple[str, int]]:
    """(mission id, world seed) of missions ``0..n-1`` of a campaign seeded ``seed``."""
    return [(mission_name(scenario_set, seed * 1000 + i), seed * 1000 + i) for i in range(n)]


def _task(root: str, seed: int, scenario_set: str, wcfg: WorldConfig, cfg: RunConfig) -> dict:
    """One mission in a worker process: its record as a dict (an ``error`` record when
    drawing or running it raised)."""
    root_p = Path(root)
    mission_id = mission_name(scenario_set, seed)
    t0 = time.monotonic()
    try:
        spec = draw_mission(root_p / "missions", seed, scenario_set, wcfg)
        return run_one(spec, root_p, cfg).to_dict()
    except Exception as e:  # noqa: BLE001 - one mission's failure is recorded, not fatal
        tail = traceback.format_exc(limit=3).strip().splitlines()[-1]
        return error_record(
            mission_id, seed, scenario_set, f"{type(e).__name__}: {e} ({tail})",
            round(time.monotonic() - t0, 1),
        ).to_dict()  # fmt: skip


def error_record(
    mission_id: str, seed: int, scenario_set: str, error: str, wall_s: float
) -> MissionRecord:
    """The record of a mission that could not be drawn or run (retried by the next run)."""
    return MissionRecord(
        mission_id=mission_id, seed=seed, scenario_set=scenario_set, status="error",
        error=error, completed=False, targets_sampled=0, targets_reachable=0, collisions=0,
        interventions=0, intervention_reasons=[], distance_m=0.0, expected_cost_m=0.0,
        optimum_m=0.0, planner_infeasible_s=0.0, edges={}, edges_truth={},
        edge_decisions_correct=0, edge_decisions_wrong=0, success=False, wall_s=wall_s,
        report_dir="", track_png=None,
    )  # fmt: skip


def default_workers() -> int:
    """Local workers: one per two cores (a stack needs about two), at least one."""
    return max(1, (os.cpu_count() or 2) // 2)


def run_campaign(
    root: Path,
    missions: int,
    seed: int,
    workers: int | None = None,
    scenario_set: str = "random",
    wcfg: WorldConfig | None = None,
    cfg: RunConfig | None = None,
    on_record: Callable[[MissionRecord], None] | None = None,
    task: Callable[..., dict] | None = None,
    executor: Executor | None = None,
) -> list[MissionRecord]:
    """Run the campaign's unfinished missions (module docstring); the records of this run,
    in the order they finished. ``task(root, seed, scenario_set, wcfg, cfg) -> record dict``
    runs one mission (default :func:`_task`) on ``executor`` (default a ``spawn`` process
    pool of ``workers``)."""
    root.mkdir(parents=True, exist_ok=True)
    results = ResultsLog(root)
    done = results.finished_ids()
    todo = [(i, s) for i, s in mission_ids(missions, seed, scenario_set) if i not in done]
    log.info("%d missions: %d finished already, %d to run", missions, len(done), len(todo))
    wcfg, cfg = wcfg or WorldConfig(), cfg or RunConfig()
    out: list[MissionRecord] = []
    if not todo:
        return out
    n = max(1, min(workers or default_workers(), len(todo)))
    ctx = multiprocessing.get_context("spawn")  # no forked Zenoh sessions or threads
    with executor or ProcessPoolExecutor(max_workers=n, mp_context=ctx) as pool:
        fn = task or _task
        pending: set[Future] = {
            pool.submit(fn, str(root), s, scenario_set, wcfg, cfg) for _, s in todo
        }
        for rec in _as_finished(pending):
            results.append(rec)
            out.append(rec)
            if on_record is not None:
                on_record(rec)
    return out


def _as_finished(pending: set[Future]) -> Iterator[MissionRecord]:
    while pending:
        finished, pending = wait(pending, return_when=FIRST_COMPLETED)
        for f in finished:
            yield MissionRecord.from_dict(f.result())


def print_record(rec: MissionRecord, stream=sys.stderr) -> None:  # noqa: ANN001
    """One line per finished mission."""
    what = "error: " + (rec.error or "") if rec.status == "error" else (
        f"{'completed' if rec.completed else 'NOT completed'}, sampled "
        f"{rec.targets_sampled}/{rec.targets_reachable}, {rec.collisions} collisions, "
        f"{rec.interventions} interventions, {rec.distance_m:.0f} m (expected "
        f"{rec.expected_cost_m:.0f}, optimum {rec.optimum_m:.0f}), edges right "
        f"{rec.edge_decisions_correct} wrong {rec.edge_decisions_wrong}"
    )  # fmt: skip
    if rec.status != "error" and hardcases.is_verdict(rec.stopped):
        what += f"; {rec.stopped}: {'success' if rec.success else 'failure'}"
    print(f"{rec.mission_id}: {what} [{rec.wall_s:.0f} s]", file=stream, flush=True)
