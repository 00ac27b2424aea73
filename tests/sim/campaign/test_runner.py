"""sim.campaign.runner: the stall rule, the planner's infeasible time, the campaign loop
(resume, error records) with a stub mission on a thread pool. Whole missions are not run
here (minutes each: bench/campaign.py)."""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from common.messages import ExecutorState, Health, SimTruth
from sim.campaign.results import ResultsLog
from sim.campaign.runner import (
    InfeasibleClock,
    StallRule,
    error_record,
    mission_ids,
    overrun_rates,
    run_campaign,
)


@dataclass
class FakeWatch:
    lock: threading.Lock = field(default_factory=threading.Lock)
    truth: list = field(default_factory=list)
    states: list = field(default_factory=list)

    def at(self, t: float, x: float, y: float, phase: str = "moving") -> None:
        self.truth.append(SimTruth(x=x, y=y, yaw=0.0, v=0.0, collisions=0, in_contact=False,
                                   stamp=t))  # fmt: skip
        state = ExecutorState(policy_node=0, phase=phase, visited=[], edges=[],
                              timer_left_s=0.0, last_event="", stamp=t)  # fmt: skip
        self.states.append((1, state))


def health(**counters: int) -> Health:
    return Health(status="ok", message="", loop_hz=5.0, counters=counters, latency_ms=1.0)


def test_overrun_rates_are_each_services_overruns_per_loop() -> None:
    rates = overrun_rates(
        {
            "sim": health(loops=1000, loop_overruns=25),
            "controller": health(loops=400, loop_overruns=0),
            "old": health(frames=3),  # a service without the counters: left out
            "new": health(loops=0, loop_overruns=0),  # no loop ran yet: left out
        }
    )
    assert rates == {"controller": 0.0, "sim": 0.025}


def test_a_boat_that_stays_put_while_moving_is_stalled() -> None:
    rule, w = StallRule(stall_s=100.0, radius_m=3.0), FakeWatch()
    for t in range(0, 100, 10):  # wandering within 2 m for 90 s: not yet
        w.at(float(t), 50.0 + (t % 20) / 10, 20.0)
        assert rule(w) is None
    w.at(101.0, 51.0, 20.5)
    why = rule(w)
    assert why is not None and "stalled" in why and "moving" in why


def test_progress_or_sampling_resets_the_stall_clock() -> None:
    rule, w = StallRule(stall_s=100.0, radius_m=3.0), FakeWatch()
    w.at(0.0, 0.0, 0.0)
    rule(w)
    w.at(90.0, 4.0, 0.0)  # moved 4 m: the clock starts again
    assert rule(w) is None
    w.at(180.0, 4.5, 0.0)
    assert rule(w) is None
    w.at(185.0, 4.5, 0.0, phase="sampling")  # holding station to sample is no stall
    assert rule(w) is None
    w.at(400.0, 4.5, 0.0, phase="sampling")
    assert rule(w) is None
    w.at(401.0, 4.5, 0.0)  # moving again: a new clock
    assert rule(w) is None


def _health(no_path_ms: int) -> Health:
    return Health(status="ok", message="", loop_hz=1.0, counters={"no_path_ms": no_path_ms},
                  latency_ms=0.0, stamp=0.0)  # fmt: skip


def test_infeasible_time_sums_the_episodes() -> None:
    c = InfeasibleClock()
    for ms in (0, 0, 1000, 2000, 3000, 0, 0, 500, 1500, 0):  # 3 s, then 1.5 s without a path
        c(_health(ms))
    assert abs(c.seconds - 4.5) < 1e-9


def test_mission_ids_are_the_seeds() -> None:
    assert mission_ids(3, 7, "random") == [
        ("random-07000", 7000),
        ("random-07001", 7001),
        ("random-07002", 7002),
    ]


RAN: list[int] = []
TRIES: dict[int, int] = {}


def stub_task(root: str, seed: int, scenario_set: str, wcfg, cfg) -> dict:  # noqa: ANN001
    """A mission that 'runs' instantly: seed 2001 errors on its first try."""
    RAN.append(seed)
    TRIES[seed] = TRIES.get(seed, 0) + 1
    if seed == 2001 and TRIES[seed] == 1:
        return error_record(f"{scenario_set}-{seed:05d}", seed, scenario_set, "boom", 0.1).to_dict()
    rec = error_record(f"{scenario_set}-{seed:05d}", seed, scenario_set, "x", 1.0).to_dict()
    rec.update(status="finished", error=None, completed=True, targets_sampled=1,
               targets_reachable=1, distance_m=100.0, expected_cost_m=90.0, optimum_m=90.0,
               success=True, report_dir=f"missions/{seed}/run")  # fmt: skip
    return rec


def test_the_campaign_records_each_mission_and_a_rerun_skips_the_finished(
    tmp_path: Path,
) -> None:
    RAN.clear()
    TRIES.clear()
    got: list = []
    out = run_campaign(tmp_path, 3, 2, task=stub_task, executor=ThreadPoolExecutor(2),
                       on_record=got.append)  # fmt: skip
    assert sorted(RAN) == [2000, 2001, 2002] and len(out) == 3 and len(got) == 3
    recs = {r.mission_id: r for r in ResultsLog(tmp_path).records()}
    assert recs["random-02001"].status == "error" and recs["random-02001"].error == "boom"
    assert recs["random-02000"].status == "finished"
    # The rerun retries the errored mission only; its new record replaces the old one.
    RAN.clear()
    run_campaign(tmp_path, 3, 2, task=stub_task, executor=ThreadPoolExecutor(2))
    assert RAN == [2001]
    recs = {r.mission_id: r for r in ResultsLog(tmp_path).records()}
    assert all(r.status == "finished" for r in recs.values()) and len(recs) == 3
    # Nothing left: nothing runs.
    RAN.clear()
    assert run_campaign(tmp_path, 3, 2, task=stub_task, executor=ThreadPoolExecutor(1)) == []
    assert RAN == []


def test_cli_refusals(tmp_path: Path, capsys) -> None:
    from sim.campaign.cli import main

    f = tmp_path / "f"
    f.write_text("x")
    for argv, what in (
        (["run", "--missions", "0", "-o", str(tmp_path / "c")], "--missions"),
        (["run", "--missions", "1", "--workers", "0", "-o", str(tmp_path / "c")], "--workers"),
        (["run", "--missions", "1", "--scenario-set", "nope", "-o", str(tmp_path)], "nope"),
        (["run", "--missions", "1", "-o", str(f)], "not a folder"),
        (["run", "--missions", "1", "--time-scale", "40", "-o", str(tmp_path)], "time-scale"),
    ):
        assert main(argv) == 2
        assert what in capsys.readouterr().err
    assert not (tmp_path / "c").exists()


def test_success_needs_every_reachable_target_and_no_incident() -> None:
    from types import SimpleNamespace

    from sim.campaign.runner import success

    spec = SimpleNamespace(targets_reachable=2)
    ok = {"completed": True, "targets_sampled": 2, "collisions": 0, "interventions": 0}
    assert success(spec, ok)  # type: ignore[arg-type]
    for change in ({"targets_sampled": 1}, {"collisions": 1}, {"interventions": 1},
                   {"completed": False}):  # fmt: skip
        assert not success(spec, {**ok, **change})  # type: ignore[arg-type]


def test_cli_record_flag_reaches_the_run_config(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from sim.campaign import runner
    from sim.campaign.cli import main

    seen: list = []

    def fake_campaign(*a, cfg=None, **k):  # noqa: ANN001, ANN002, ANN003, ANN202
        seen.append(cfg.record)
        return []

    monkeypatch.setattr(runner, "run_campaign", fake_campaign)
    for extra in ([], ["--record"]):
        main(["run", "--missions", "1", "-o", str(tmp_path / "c"), *extra])
    assert seen == [False, True]
