"""``asv mission run`` (sim/mission.py) without running a mission: the refusals before
anything starts, and the watch's progress line from executor messages on a memory bus.
The whole run is tests/integration/test_demo_mission.py's (``make test-mission``)."""

from __future__ import annotations

import math
from pathlib import Path

from support.executor_policies import tiny, write_policy
from support.helpers import run_asv, wait_for

from common.bus import Bus
from common.messages import ExecutorState, Health, SimTruth
from common.supervisor import load_stack
from sim.mission import SERVICES, MissionWatch, mission_stack
from sim.stack import SimStack, sim_stack_args


def test_mission_run_refuses_bad_input_before_starting_anything(tmp_path: Path) -> None:
    bad = tmp_path / "bad.policy.json"
    bad.write_text("{}")
    r = run_asv("mission", "run", str(bad), "--sim", "--report", str(tmp_path / "r"))
    assert r.returncode == 2 and "bad.policy.json" in r.stderr
    good = write_policy(tmp_path / "p.policy.json", tiny())
    r = run_asv("mission", "run", str(good), "--sim", "--services", "vehicle,teleporter")
    assert r.returncode == 2 and "teleporter" in r.stderr
    r = run_asv("mission", "run", str(good), "--sim", "--services", "vehicle,controller")
    assert r.returncode == 2 and "executor" in r.stderr
    r = run_asv("mission", "run", str(good), "--sim", "--time-scale", "0")
    assert r.returncode == 2 and "time-scale" in r.stderr
    r = run_asv("mission", "run", str(good), "--sim", "--scenario", str(tmp_path / "no.toml"))
    assert r.returncode == 2 and "no.toml" in r.stderr
    r = run_asv("mission", "run", str(good), "--report", str(tmp_path / "r"))
    assert r.returncode == 2 and "only --sim" in r.stderr
    r = run_asv("mission", "run", str(good), "--sim", "--tiles", str(tmp_path / "no.mbtiles"))
    assert r.returncode == 2 and "no.mbtiles" in r.stderr
    assert not (tmp_path / "r").exists()


def test_the_watch_reports_progress_and_the_end() -> None:
    bus = Bus.memory()
    try:
        w = MissionWatch(bus)
        assert "waiting" in w.progress(3, 0.0)
        bus.publish(
            "health/executor",
            Health(status="ok", message="", loop_hz=5.0, counters={"distance_m": 412, "pid": 7},
                   latency_ms=1.0),
        )  # fmt: skip
        bus.publish(
            "executor/state",
            ExecutorState(policy_node="3", phase="sampling", visited=[1, 2], edges=["T", "A"],
                          timer_left_s=0.0, last_event="sampling at T2", paused=True),
        )  # fmt: skip
        assert wait_for(lambda: w.state() is not None and "executor" in w.health, 5.0)
        line = w.progress(3, 1234.0)
        assert "sampling (paused): sampling at T2" in line
        assert "sampled 2/3" in line and "412 m" in line and "edges TA" in line
        assert not w.ended.is_set() and w.pid("executor") == 7
        bus.publish(
            "executor/state",
            ExecutorState(policy_node="9", phase="done", visited=[1, 2, 3], edges=["T", "T"],
                          timer_left_s=0.0, last_event="mission done"),
        )  # fmt: skip
        assert w.ended.wait(5.0)
        assert not w.wait_truth(lambda _t: True, 0.1)  # no sim/truth yet
        bus.publish("sim/truth", SimTruth(x=3.0, y=4.0, yaw=0.0, v=0.1, collisions=0,
                                          in_contact=False))  # fmt: skip
        assert w.wait_truth(lambda t: math.hypot(t.x, t.y) == 5.0, 5.0)
    finally:
        bus.close()


def test_recording_adds_the_recorder_writing_into_the_given_folder(tmp_path: Path) -> None:
    policy = write_policy(tmp_path / "p.policy.json", tiny())
    plain = mission_stack(policy, tmp_path / "state")
    assert "recorder" not in plain.services
    st = mission_stack(policy, tmp_path / "state", record_dir=tmp_path / "log")
    assert st.services == (*SERVICES, "recorder")
    spec = {p.name: p for p in st.stack(tmp_path).process}["recorder"]
    assert spec.run == "recorder" and spec.args == ["-o", str((tmp_path / "log").resolve())]


def test_a_mission_runs_perception_as_the_simulator_stack_file_says(tmp_path: Path) -> None:
    """The mission's services take their arguments from common/stacks/sim.toml (perception
    on the onnx backend, as on the Jetson), the mission's own ones added."""
    policy = write_policy(tmp_path / "p.policy.json", tiny())
    procs = {p.name: p for p in mission_stack(policy, tmp_path / "state").stack(tmp_path).process}
    assert procs["perception"].args == ["--backend", "onnx"]
    assert procs["executor"].args[:2] == ["--policy", str(policy)]
    file_args = sim_stack_args()
    assert file_args["perception"] == ["--backend", "onnx"]
    # Another stack file's arguments are what that file says, no more.
    other = tmp_path / "other.toml"
    other.write_text(
        '[stack]\nvehicle = "heron"\n'
        '[[process]]\nname = "sim"\nrun = "sim"\n'
        '[[process]]\nname = "p"\nrun = "perception"\nargs = ["--backend", "torch"]\n'
        '[[process]]\nname = "c"\nrun = "controller"\n'
    )
    assert sim_stack_args(other) == {"perception": ["--backend", "torch"]}
    like = SimStack.like(load_stack(other))
    assert like.args == {"perception": ["--backend", "torch"]}
    assert like.services == ("perception", "controller")
