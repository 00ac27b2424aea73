"""sim.campaign.raypool: the campaign's missions as Ray tasks on a local, loopback-only Ray
instance of 2 CPUs started once for the module (usage stats off, its session folder and
token in a temporary folder), with stub missions (whole missions take minutes:
bench/campaign.py). The stubs are module-level functions of this module, sent to the
workers by value: the workers import the project (the editable install) but this module
only when pytest runs from the project root (Ray puts the driver's working folder on
their path)."""

from __future__ import annotations

import os
import secrets
import shutil
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from support.helpers import wait_for

from sim.campaign.raypool import RAY_HINT, RayExecutor, RayMissingError
from sim.campaign.results import ResultsLog
from sim.campaign.runner import error_record, run_campaign

ray = pytest.importorskip("ray")


def stub_task(root: str, seed: int, scenario_set: str, wcfg, cfg) -> dict:  # noqa: ANN001
    """A mission that 'runs' at once in a Ray worker: leaves ``ran/<seed>.<pid>`` and
    returns a finished record."""
    ran = Path(root) / "ran"
    ran.mkdir(exist_ok=True)
    (ran / f"{seed}.{os.getpid()}").touch()
    rec = error_record(f"{scenario_set}-{seed:05d}", seed, scenario_set, "x", 1.0).to_dict()
    rec.update(status="finished", error=None, completed=True, targets_sampled=1,
               targets_reachable=1, distance_m=100.0, expected_cost_m=90.0, optimum_m=90.0,
               success=True, report_dir=f"missions/{seed}/run")  # fmt: skip
    return rec


def raising_task(root: str, seed: int, scenario_set: str, wcfg, cfg) -> dict:  # noqa: ANN001
    raise RuntimeError(f"boom {seed}")


def blocking_task(seconds: float, started: str) -> str:
    """Says it runs (touches ``started``), then holds its worker until Ray kills it (or
    ``seconds`` pass), in 0.1 s waits as a mission's run loop does."""
    Path(started).touch()
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        threading.Event().wait(0.1)
    return "not cancelled"


def echo_task(x: int) -> tuple[int, int]:
    return x, os.getpid()


@pytest.fixture(scope="module")
def local_ray() -> Iterator[RayExecutor]:
    """One local Ray instance for the module (started by a RayExecutor, which the tests'
    own executors then share without shutting it down)."""
    temp = tempfile.mkdtemp(prefix="asvray-")  # short: Ray's Unix sockets live in it
    token = Path(temp) / "auth_token"  # the instance's token here, not in ~/.ray
    token.touch(mode=0o600)
    token.write_text(secrets.token_hex(32))
    old_token = os.environ.get("RAY_AUTH_TOKEN_PATH")
    os.environ["RAY_AUTH_TOKEN_PATH"] = str(token)
    host = RayExecutor("local", num_cpus=2, temp_dir=temp)
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        host.__enter__()
        assert ray.is_initialized()
        assert os.environ["RAY_USAGE_STATS_ENABLED"] == "0"
        nodes = ray.nodes()
        assert [n["NodeManagerAddress"] for n in nodes] == ["127.0.0.1"]
        assert ray.cluster_resources()["CPU"] == 2
        yield host
    finally:
        ray.cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
        host.shutdown()
        assert not ray.is_initialized()
        if old_token is None:
            os.environ.pop("RAY_AUTH_TOKEN_PATH", None)
        else:
            os.environ["RAY_AUTH_TOKEN_PATH"] = old_token
        shutil.rmtree(temp, ignore_errors=True)


def _ran(root: Path) -> list[str]:
    d = root / "ran"
    return sorted(p.name for p in d.iterdir()) if d.is_dir() else []


def test_missions_run_as_ray_tasks_and_a_rerun_skips_them(local_ray, tmp_path: Path) -> None:
    got: list = []
    out = run_campaign(tmp_path, 2, 3, task=stub_task, on_record=got.append,
                       executor=RayExecutor("local", cpus_per_task=1))  # fmt: skip
    assert sorted(r.mission_id for r in out) == ["random-03000", "random-03001"]
    assert len(got) == 2
    recs = ResultsLog(tmp_path).records()
    assert sorted(r.mission_id for r in recs) == ["random-03000", "random-03001"]
    assert all(r.status == "finished" for r in recs)
    ran = _ran(tmp_path)
    assert [n.split(".")[0] for n in ran] == ["3000", "3001"]
    assert all(int(n.split(".")[1]) != os.getpid() for n in ran)  # in Ray's workers
    assert ray.is_initialized()  # the run's executor did not stop the module's Ray
    # The rerun has nothing to do: no task runs, nothing is appended.
    lines = (tmp_path / "results.jsonl").read_text()
    assert run_campaign(tmp_path, 2, 3, task=stub_task, executor=RayExecutor("local")) == []
    assert _ran(tmp_path) == ran and (tmp_path / "results.jsonl").read_text() == lines


def test_a_failing_mission_is_an_error_record(local_ray, tmp_path: Path) -> None:
    # The real mission task in a Ray worker (so the workers import the project): world
    # seeds -1000 and -999 cannot be drawn; _task records the error, the next run retries.
    out = run_campaign(tmp_path, 2, -1, executor=RayExecutor("local", cpus_per_task=1))
    assert sorted(r.mission_id for r in out) == ["random--0999", "random--1000"]
    assert all(r.status == "error" and "WorldError" in (r.error or "") for r in out)
    assert ResultsLog(tmp_path).finished_ids() == set()


def test_a_task_that_raises_ends_the_campaign_loop(local_ray, tmp_path: Path) -> None:
    # A task that raises (not the real one, which records the error) propagates its
    # exception out of run_campaign, as with the process pool; nothing is recorded.
    with pytest.raises(RuntimeError, match="boom 4000"):
        run_campaign(tmp_path, 1, 4, task=raising_task, executor=RayExecutor("local"))
    assert ResultsLog(tmp_path).records() == []
    assert ray.is_initialized()


def test_cancelling_a_future_frees_its_cpus(local_ray, tmp_path: Path) -> None:
    ex = RayExecutor("local", cpus_per_task=2)  # the whole instance
    started = tmp_path / "hog-started"
    with ex:
        hog = ex.submit(blocking_task, 600.0, str(started))
        assert wait_for(started.exists, 60.0), "the hog did not start"  # running: interrupted
        assert hog.cancel() and hog.cancelled()
        # runs only once the hog is gone (its worker killed; a new one starts: slow when loaded)
        x, pid = ex.submit(echo_task, 7).result(timeout=120)
        assert x == 7 and pid != os.getpid()
    with pytest.raises(RuntimeError, match="after shutdown"):
        ex.submit(echo_task, 1)


def test_cli_refuses_ray_with_workers(tmp_path: Path, capsys) -> None:
    from sim.campaign.cli import main

    out = tmp_path / "c"
    argv = ["run", "--missions", "1", "--ray", "local", "--workers", "2", "-o", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--ray" in err and "--workers" in err
    assert not out.exists()


def test_without_ray_a_one_line_hint(tmp_path: Path, monkeypatch, capsys) -> None:
    from sim.campaign.cli import main

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray fails
    with pytest.raises(RayMissingError, match="pip install 'asv-nav\\[ray\\]'"):
        RayExecutor("local")
    assert main(["run", "--missions", "1", "--ray", "local", "-o", str(tmp_path / "c")]) == 2
    assert capsys.readouterr().err.strip() == f"asv campaign run: {RAY_HINT}"
    assert not (tmp_path / "c").exists()
