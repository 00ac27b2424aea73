"""The executor node on a memory bus, the test driving the clock (the node's ``now`` and
``step(t)``, the stamps of the odometry it publishes): the first action's path after
start, arrival → sampling → the sampler's servo query and one sample record → the next
action, the crossing timer, operator commands answered ok/error, the state file and a
resumed node (phase and the timer's elapsed time kept), refusal of another policy's state
and of a disagreeing mission/origin, malformed input counted."""

from __future__ import annotations

import json
import math
import threading
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest
from support.executor_policies import ORIGIN, tiny, write_policy
from support.helpers import HandledBus, NodeRig, wait_for, wait_or_fail

from common.bus import Bus
from common.config import ConfigError, load
from common.messages import (
    ExecutorCommand,
    ExecutorEvent,
    ExecutorState,
    GlobalPath,
    LocalPath,
    MissionOrigin,
    Odom,
    Reply,
    SimTruth,
    SonarDepth,
    VehicleCommand,
)
from services.executor import node as node_module
from services.executor import statefile
from services.executor.cli import main as report_main
from services.executor.node import (
    ExecutorConfig,
    ExecutorNode,
    main,
)
from services.executor.replan import ReplanError
from services.executor.report import load_events, load_track
from services.executor.samplelog import SampleLog, SampleRecord
from services.executor.samplelog import load as load_samples
from services.executor.walker import WalkerParams

T0 = 100.0
LAT, LON = 43.0001, -78.9999  # what the fake odometry says (any valid value)
LIMIT0 = 5.0 / 0.8 * 1.5 + 30.0  # the pinch's timer (walker defaults), s


class FakeVehicle:
    """A ``vehicle/command`` queryable answering ``ok`` (or ``error``) and recording requests."""

    def __init__(self, bus: Bus) -> None:
        self.requests: list[VehicleCommand] = []
        self.error: str | None = None
        bus.serve(VehicleCommand.TOPIC, self.handle)

    def handle(self, req: VehicleCommand) -> Reply:
        self.requests.append(req)
        return Reply(ok=True) if self.error is None else Reply(ok=False, error=self.error)


class Rig(NodeRig):
    def __init__(self, bus: Bus, cfg: ExecutorConfig, t: float = T0) -> None:
        self.t = t
        self.node_bus = HandledBus(bus)
        node = ExecutorNode(self.node_bus, cfg, now=lambda: self.t)  # type: ignore[arg-type]
        super().__init__(bus, node)
        self.node: ExecutorNode
        # published before the recorders below existed (a resumed node's command)
        self._early = {
            t: node.counters[f"{t}.published"] for t in (GlobalPath.TOPIC, ExecutorEvent.TOPIC)
        }
        self.paths: list[GlobalPath] = self.record(GlobalPath.TOPIC)
        self.states: list[ExecutorState] = self.record(ExecutorState.TOPIC)
        self.events: list[ExecutorEvent] = self.record(ExecutorEvent.TOPIC)
        self.origins: list[MissionOrigin] = self.record(MissionOrigin.TOPIC)

    # -- inputs ----------------------------------------------------------------------------
    def publish(self, topic: str, msg: Any) -> None:
        n = self.node_bus.handled[topic]
        self.bus.publish(topic, msg)
        assert wait_for(lambda: self.node_bus.handled[topic] > n, 5.0, step=0.001), topic

    def odom(self, x: float, y: float, t: float, fix_ok: bool = True, v: float = 0.0) -> None:
        """One nav/odom at clock ``t`` (the node's clock moves there too)."""
        self.t = t
        self.publish(
            Odom.TOPIC,
            Odom(
                lat=LAT, lon=LON, x=x, y=y, yaw=0.0, v=v, omega=0.0, fix_ok=fix_ok, hdop=1.0,
                stamp=t,
            ),
        )  # fmt: skip

    def stay(self, x: float, y: float, t0: float, n: int = 8, dt: float = 0.2) -> float:
        """``n`` fixes at (x, y) from ``t0`` every ``dt`` s; returns the last stamp."""
        for i in range(n):
            self.odom(x, y, t0 + i * dt)
        return t0 + (n - 1) * dt

    def step(self, t: float) -> None:
        self.t = t
        self.node.step(t)

    def cmd(self, op: str, **kw: Any) -> Reply:
        return self.bus.query(
            ExecutorCommand.TOPIC, ExecutorCommand(op=op, stamp=self.t, **kw), timeout=5.0
        )

    # -- outputs ---------------------------------------------------------------------------
    def published(self, n: int) -> list[GlobalPath]:
        """The node's global paths once ``n`` have been delivered (fails after 5 s)."""
        wait_or_fail(lambda: len(self.paths) >= n, 5.0, f"{n} global paths")
        return self.paths

    def last_path(self) -> GlobalPath:
        n = self.node.counters[f"{GlobalPath.TOPIC}.published"]
        return self.published(n - self._early[GlobalPath.TOPIC])[-1]

    def kinds(self) -> list[str]:
        n = (
            self.node.counters[f"{ExecutorEvent.TOPIC}.published"]
            - self._early[ExecutorEvent.TOPIC]
        )
        wait_or_fail(lambda: len(self.events) >= n, 5.0, f"{n} events")
        return [e.kind for e in self.events]

    def wait_sampler(self) -> None:
        th = self.node.sampler_thread
        assert th is not None
        th.join(10.0)
        assert not th.is_alive()


@pytest.fixture
def bus():  # noqa: ANN201
    b = Bus.memory()
    yield b
    b.close()


@pytest.fixture
def vehicle(bus: Bus) -> FakeVehicle:
    return FakeVehicle(bus)


@pytest.fixture
def bus2():  # noqa: ANN201
    """Another memory bus with its own fake vehicle, for a second node: a stopped node's
    queryable stays declared on its bus (a process's would go with it)."""
    b = Bus.memory()
    yield b, FakeVehicle(b)
    b.close()


@pytest.fixture
def policy_file(tmp_path: Path) -> Path:
    return write_policy(tmp_path / "tiny.policy.json")


@pytest.fixture
def make(bus: Bus, tmp_path: Path, policy_file: Path):  # noqa: ANN201
    rigs: list[Rig] = []

    def build(t: float = T0, on: Bus | None = None, **changes: Any) -> Rig:
        kw: dict[str, Any] = {"policy": str(policy_file), "state_dir": str(tmp_path / "state")}
        kw.update(changes)
        rig = Rig(bus if on is None else on, ExecutorConfig(**kw), t)
        rigs.append(rig)
        return rig

    yield build
    for r in rigs:
        r.close()


def to_sampling(rig: Rig) -> float:
    """Start at T0 and arrive at T1 (10, 0): the node holds there to sample. Returns the
    clock time of the arrival."""
    assert rig.cmd("start").ok
    t = rig.stay(10.0, 0.0, T0 + 1.0)
    assert rig.node.mission is not None and rig.node.mission.walker.phase == "sampling"
    return t


def to_attempt(rig: Rig, vehicle: FakeVehicle) -> float:
    """Start, arrive at T1, sample it: the crossing of edge 0 begins. Returns its start."""
    t = to_sampling(rig) + 30.5
    rig.step(t)
    rig.wait_sampler()
    assert rig.node.mission is not None and rig.node.mission.walker.phase == "attempting"
    return t


def state_doc(rig: Rig) -> dict[str, Any]:
    assert rig.node.mission is not None
    return json.loads(rig.node.mission.state_file.read_text())


# ------------------------------------------------------------------------------------ tests


def test_start_publishes_the_first_actions_path_and_state(make) -> None:  # noqa: ANN001
    rig = make()
    assert rig.node.health().status == "ok", rig.node.health().message
    assert rig.cmd("start").ok
    p = rig.last_path()
    assert p.action_id == "0" and p.edge_id == -1
    assert np.allclose(p.points[0], [0, 0]) and np.allclose(p.points[-1], [10, 0])
    assert np.max(np.hypot(*np.diff(p.points, axis=0).T)) <= 2.0 + 1e-9
    assert p.speed_hint == pytest.approx(0.8) and p.goal_tolerance_m == pytest.approx(3.0)
    assert rig.kinds()[:2] == ["start", "action"]
    rig.node.publish_state()
    st = wait_or_fail(lambda: rig.states, 5.0, "executor/state")[-1]
    assert (st.phase, st.policy_node, st.visited, st.edges) == ("moving", "0", [], ["A", "A"])
    doc = state_doc(rig)
    assert doc["policy_sha256"] == rig.node.mission.sha256
    assert doc["state"]["walker"]["phase"] == "moving"
    # republished with the same action and a fresh stamp
    rig.t = T0 + 0.5
    rig.node.republish()
    again = rig.last_path()
    assert again.action_id == "0" and again.stamp == T0 + 0.5


def test_arrival_sampling_fires_the_servo_once_logs_one_record_then_the_next_action(
    make,  # noqa: ANN001
    vehicle: FakeVehicle,
) -> None:
    rig = make()
    t_arr = to_sampling(rig)
    hold = rig.last_path()
    assert hold.action_id == "0/sample-1" and hold.points.shape == (1, 2)
    assert np.allclose(hold.points[0], [10, 0]) and hold.speed_hint == 0.0
    assert rig.node.counters["arrivals"] == 1
    rig.step(t_arr + 29.0)  # still holding
    assert vehicle.requests == [] and rig.node.sampler_thread is None
    rig.t = t_arr + 30.4
    rig.publish(SonarDepth.TOPIC, SonarDepth(depth_m=2.5, confidence=90, stamp=rig.t))
    rig.odom(10.6, 0.8, rig.t)  # where the boat is when the sampler fires
    rig.step(t_arr + 30.5)
    rig.wait_sampler()
    assert [(r.op, r.channel, r.pwm) for r in vehicle.requests] == [("servo", 9, 1900)]
    records = load_samples(rig.node.mission.samples.path)
    assert len(records) == 1
    r = records[0]
    assert (r.target_id, r.name, r.lat, r.lon) == (1, "T1", LAT, LON)
    assert r.distance_m == pytest.approx(1.0) and r.depth_m == 2.5
    assert r.stamp == pytest.approx(t_arr + 30.5)
    # the next action: the crossing of the pinch (edge 0) from T1 to T2
    p = rig.last_path()
    assert p.action_id == "1/cross-0" and p.edge_id == 0
    assert np.allclose(p.points[-1], [10, 5])
    assert {"sampler", "sample_logged", "sampled", "attempt"} <= set(rig.kinds())
    rig.step(t_arr + 40.0)
    assert len(vehicle.requests) == 1  # never twice
    assert rig.node.counters["samples_logged"] == 1


def test_an_attempt_reached_in_time_is_open_and_a_late_one_blocked(
    make,  # noqa: ANN001
    vehicle: FakeVehicle,
) -> None:
    rig = make()
    t_cross = to_attempt(rig, vehicle)
    rig.step(t_cross + LIMIT0 + 0.1)  # the timer runs out: blocked branch (node 4)
    w = rig.node.mission.walker
    assert w.edges == ["U", "A"] and w.node_id == 4
    p = rig.last_path()
    assert p.action_id == "4/approach" and np.allclose(p.points[-1], [0, 0])
    assert "edge_blocked" in rig.kinds()
    # the approach back to the dock completes on fixes there: the windy edge's crossing
    rig.stay(0.0, 0.0, t_cross + LIMIT0 + 1.0)
    p = rig.last_path()
    assert p.action_id == "4/cross-1" and p.edge_id == 1
    assert rig.node.detector.status(rig.t).done is False


def test_a_slow_crossing_under_way_stretches_the_timer_from_the_odometry(
    make,  # noqa: ANN001
    vehicle: FakeVehicle,
) -> None:
    """The wind-aware timer's wiring: each nav/odom's forward speed during the crossing
    goes to the walker (services/executor/underway.py); at 0.3 m/s, under half the
    nominal 0.8, the pinch's 5 m get the limit of 0.4 m/s (the stretch's cap)."""
    rig = make()
    t_cross = to_attempt(rig, vehicle)
    t = t_cross
    while t < t_cross + LIMIT0 + 0.5:  # under way, 1 m into the 5 m pinch
        t += 0.5
        rig.odom(10.0, 1.0, t, v=0.3)
        rig.step(t)
    w = rig.node.mission.walker
    stretched = 5.0 / 0.4 * 1.5 + 30.0
    assert w.phase == "attempting" and w.edges == ["A", "A"]
    assert w.timer_left_s(t) == pytest.approx(stretched - (t - t_cross))
    rig.step(t_cross + stretched + 0.1)
    assert w.edges == ["U", "A"]


def test_operator_commands_are_answered_ok_or_with_the_reason(
    make,  # noqa: ANN001
    bus: Bus,
    policy_file: Path,
) -> None:
    rig = make(policy="")
    h = rig.node.health()
    assert h.status == "degraded" and "no policy" in h.message
    r = rig.cmd("start")
    assert not r.ok and "no policy loaded" in r.error
    r = rig.cmd("load", path=str(policy_file.parent / "missing.json"))
    assert not r.ok and "load refused" in r.error and "missing.json" in r.error
    assert rig.cmd("load", path=str(policy_file)).ok
    assert "load" in rig.kinds()
    assert rig.cmd("start").ok
    r = rig.cmd("start")
    assert not r.ok and "already started" in r.error
    r = rig.cmd("force", outcome="T")
    assert not r.ok and "no attempt in progress" in r.error
    rig.odom(2.0, 0.0, T0 + 1.0)
    assert rig.cmd("pause").ok
    hold = rig.last_path()
    assert hold.action_id == "0/pause" and np.allclose(hold.points, [[2.0, 0.0]])
    assert hold.speed_hint == 0.0
    r = rig.cmd("pause")
    assert not r.ok and "already paused" in r.error
    r = rig.cmd("skip", target_id=2)
    assert not r.ok and "paused" in r.error
    assert rig.cmd("resume").ok
    assert rig.last_path().action_id == "0"
    r = rig.cmd("skip", target_id=0)
    assert not r.ok and "not a target" in r.error
    assert rig.cmd("skip", target_id=2).ok
    r = rig.cmd("load", path=str(policy_file))
    assert not r.ok and "phase moving" in r.error
    assert rig.cmd("abort").ok
    p = rig.last_path()
    assert p.action_id == "abort" and np.allclose(p.points[0], [2, 0])
    assert np.allclose(p.points[-1], [0, 0])
    kinds = rig.kinds()
    assert {"start", "pause", "resume", "skip", "abort", "refused"} <= set(kinds)
    # a request that does not decode: answered ok=false by the bus, counted
    replies = list(
        bus._session.get(
            bus.key(ExecutorCommand.TOPIC),
            payload=msgpack.packb(
                {
                    "v": 1,
                    "stamp": 1.0,
                    "op": "skip",
                    "path": None,
                    "target_id": None,
                    "outcome": None,
                }
            ),  # fmt: skip
            timeout=5.0,
        )
    )
    bad = Reply.decode(replies[0].ok.payload.to_bytes())
    assert not bad.ok and "target_id" in bad.error
    c = rig.node.health().counters
    assert c["executor/command.dropped_bad"] == 1
    assert c["commands_ok"] == 6 and c["commands_refused"] == 8


def test_a_replayed_or_stale_command_is_refused_and_changes_nothing(make, bus: Bus) -> None:  # noqa: ANN001
    rig = make()
    age = rig.node.cfg.max_command_age_s
    for stamp, why in ((0.0, "not a clock time"), (rig.t - age - 1.0, "ago"),
                       (rig.t + age + 1.0, "future")):  # fmt: skip
        r = bus.query(ExecutorCommand.TOPIC, ExecutorCommand(op="start", stamp=stamp), 5.0)
        assert not r.ok and why in r.error, r.error
    assert rig.node.mission is not None and rig.node.mission.walker.phase == "idle"
    assert rig.node.counters["commands_refused"] == 3
    r = bus.query(ExecutorCommand.TOPIC, ExecutorCommand(op="start", stamp=rig.t - age + 1), 5.0)
    assert r.ok, r.error  # within the age: acted on
    assert rig.node.mission.walker.phase == "moving"


@pytest.mark.parametrize("downtime_counts", [False, True])
def test_a_new_node_on_the_state_dir_resumes_the_attempt_with_its_elapsed_time(
    make,  # noqa: ANN001
    vehicle: FakeVehicle,
    bus2: tuple[Bus, FakeVehicle],
    downtime_counts: bool,
) -> None:
    params = WalkerParams(resume_counts_downtime=downtime_counts)
    rig = make(walker=params)
    t_cross = to_attempt(rig, vehicle)
    rig.step(t_cross + 10.0)
    assert rig.node.mission.walker.timer_left_s(rig.t) == pytest.approx(LIMIT0 - 10.0)
    rig.close()  # the process stops (its state was saved on every change and at stop)
    assert state_doc(rig)["state"]["walker"]["phase"] == "attempting"
    rig2 = make(t=t_cross + 25.0, on=bus2[0], walker=params)
    m = rig2.node.mission
    assert m is not None and m.resumed and rig2.node.health().status == "ok"
    w = m.walker
    assert (w.phase, w.node_id, w.leg, w.visited) == ("attempting", 1, 1, [1])
    elapsed = 25.0 if downtime_counts else 10.0
    assert w.timer_left_s(rig2.t) == pytest.approx(LIMIT0 - elapsed)
    rig2.node.republish()
    p = rig2.last_path()
    assert p.action_id == "1/cross-0" and p.edge_id == 0
    # the resumed crossing completes on fixes at its far end: T (then T2 is sampled)
    rig2.stay(10.0, 5.0, t_cross + 26.0)
    assert w.edges == ["T", "A"] and w.phase == "sampling"
    assert len(vehicle.requests) == 1 and bus2[1].requests == []


def test_a_state_written_for_another_policy_is_refused(
    make,  # noqa: ANN001
    tmp_path: Path,
    bus2: tuple[Bus, FakeVehicle],
    capsys: pytest.CaptureFixture[str],
) -> None:
    rig = make()
    assert rig.cmd("start").ok
    rig.close()
    other = write_policy(tmp_path / "other.policy.json", tiny(name="other lake"))
    rig2 = make(policy=str(other), on=bus2[0])
    h = rig2.node.health()
    assert h.status == "failed" and "sha256" in h.message and "refusing" in h.message
    r = rig2.cmd("start")
    assert not r.ok and "sha256" in r.error
    rig2.node.publish_origin()
    rig2.node.republish()
    rig2.node.step(T0 + 1.0)
    assert rig2.node.counters[f"{GlobalPath.TOPIC}.published"] == 0
    assert rig2.node.counters[f"{MissionOrigin.TOPIC}.published"] == 0
    # as a process: exit 2 with the reason, before any bus is opened
    state_dir = str(tmp_path / "state")
    assert main(["--policy", str(other), "--state-dir", state_dir]) == 2
    err = capsys.readouterr().err
    assert "asv run executor" in err and "sha256" in err
    # the state file is untouched
    doc = json.loads((tmp_path / "state" / "state.json").read_text())
    assert doc["policy_sha256"] == statefile.policy_hash(tmp_path / "tiny.policy.json")


def test_a_disagreeing_mission_origin_is_refused_with_the_difference(make) -> None:  # noqa: ANN001
    rig = make()
    rig.node.publish_origin()
    o = wait_or_fail(lambda: rig.origins, 5.0, "mission/origin")[-1]
    assert (o.lat0, o.lon0, o.alt0) == (ORIGIN["lat0"], ORIGIN["lon0"], 0.0)
    wait_or_fail(lambda: rig.node_bus.handled[MissionOrigin.TOPIC] == 1, 5.0, "own origin")
    # a simulator's origin that agrees: nothing happens
    rig.publish(MissionOrigin.TOPIC, MissionOrigin(lat0=43.0, lon0=-79.0000001, alt0=0.0))
    assert rig.node.health().status == "ok"
    # one 111 m north: refused, nothing is sent any more
    rig.publish(MissionOrigin.TOPIC, MissionOrigin(lat0=43.001, lon0=-79.0, alt0=0.0))
    h = rig.node.health()
    assert h.status == "failed" and "mission/origin" in h.message
    assert "111." in h.message and "43.0010000" in h.message
    r = rig.cmd("start")
    assert not r.ok and "111." in r.error
    n = rig.node.counters[f"{MissionOrigin.TOPIC}.published"]
    rig.node.publish_origin()
    assert rig.node.counters[f"{MissionOrigin.TOPIC}.published"] == n
    assert rig.node.counters[f"{GlobalPath.TOPIC}.published"] == 0
    assert rig.node.counters["origin_mismatch"] == 1


def test_an_origin_mismatch_during_a_mission_pauses_it_first(make) -> None:  # noqa: ANN001
    rig = make()
    assert rig.cmd("start").ok
    rig.odom(3.0, 0.0, T0 + 1.0)
    rig.publish(MissionOrigin.TOPIC, MissionOrigin(lat0=43.0, lon0=-79.01, alt0=0.0))
    assert rig.node.health().status == "failed"
    hold = rig.last_path()
    assert hold.action_id == "0/pause" and np.allclose(hold.points, [[3.0, 0.0]])
    assert state_doc(rig)["state"]["walker"]["paused"] is True


def test_a_target_already_in_the_sample_log_is_not_sampled_again(
    make,  # noqa: ANN001
    vehicle: FakeVehicle,
    tmp_path: Path,
) -> None:
    (tmp_path / "state").mkdir()
    log = SampleLog(tmp_path / "state" / "samples.jsonl")
    log.append(SampleRecord(target_id=1, name="T1", stamp=50.0, lat=LAT, lon=LON, distance_m=0.5))
    rig = make()
    t = to_sampling(rig) + 30.5
    rig.step(t)
    assert vehicle.requests == [] and rig.node.sampler_thread is None
    assert "sample_already_logged" in rig.kinds()
    assert rig.last_path().action_id == "1/cross-0"
    assert len(load_samples(tmp_path / "state" / "samples.jsonl")) == 1


def test_a_failing_sampler_is_retried_then_reported_and_nothing_is_logged(
    make,  # noqa: ANN001
    vehicle: FakeVehicle,
) -> None:
    vehicle.error = "autopilot link down"
    rig = make(sampler_attempts=2)
    t = to_sampling(rig) + 30.5
    rig.step(t)
    rig.wait_sampler()
    assert len(vehicle.requests) == 2
    assert "sampler_failed" in rig.kinds() and rig.node.counters["sampler_failed"] == 1
    assert load_samples(rig.node.mission.samples.path) == []
    # the walker goes on unconfirmed after its confirmation timeout (60 s)
    rig.step(t + 60.5)
    assert rig.node.mission.walker.phase == "attempting"
    assert "sample_unconfirmed" in rig.kinds()


def test_no_fix_for_a_while_degrades_health(make) -> None:  # noqa: ANN001
    rig = make()
    rig.step(T0 + 6.0)
    h = rig.node.health()
    assert h.status == "degraded" and "no GNSS fix yet" in h.message
    rig.odom(0.0, 0.0, T0 + 6.5)
    rig.step(T0 + 6.6)
    assert rig.node.health().status == "ok"
    rig.odom(0.0, 0.0, T0 + 7.0, fix_ok=False)
    rig.step(T0 + 12.5)
    h = rig.node.health()
    assert h.status == "degraded" and "no GNSS fix for over 5 s" in h.message


def test_malformed_odometry_is_dropped_and_counted(make, bus: Bus) -> None:  # noqa: ANN001
    rig = make()
    bus.publish_raw(Odom.TOPIC, b"\x93not an odom")
    bus.publish_raw(Odom.TOPIC, msgpack.packb({"v": 1, "stamp": 1.0, "x": math.nan}))
    assert wait_for(lambda: rig.node.health().counters["nav/odom.dropped_bad"] == 2, 5.0)
    assert rig.node.health().counters["fixes"] == 0


def test_odometry_distance_is_kept_in_the_state(make) -> None:  # noqa: ANN001
    rig = make()
    assert rig.cmd("start").ok
    for i in range(11):
        rig.odom(0.1 * i, 0.0, T0 + 1.0 + 0.1 * i, v=1.0)
    assert rig.node.health().counters["distance_m"] == 1
    rig.close()
    assert state_doc(rig)["state"]["distance_m"] == pytest.approx(1.0)


def test_config_from_toml_and_refusals(tmp_path: Path) -> None:
    f = tmp_path / "executor.toml"
    f.write_text("state_hz = 4.0\n[walker]\nsample_hold_s = 5.0\n[completion]\nmin_fixes = 3\n")
    cfg = load(ExecutorConfig, f)
    assert cfg.state_hz == 4.0 and cfg.walker.sample_hold_s == 5.0
    assert cfg.completion.min_fixes == 3 and cfg.walker.speed_mps == 0.8
    f.write_text("[walker]\nsampler_pwm = 5\n")
    with pytest.raises(ConfigError, match="sampler_pwm"):
        load(ExecutorConfig, f)
    with pytest.raises(ConfigError, match="path_hz"):
        ExecutorConfig(path_hz=0.0)
    bad = tmp_path / "bad.policy.json"
    bad.write_text("{}")
    assert main(["--policy", str(bad), "--state-dir", str(tmp_path / "s")]) == 2


def test_commands_and_callbacks_from_several_threads_keep_the_walker_consistent(
    make,  # noqa: ANN001
) -> None:
    rig = make()
    assert rig.cmd("start").ok
    errors: list[BaseException] = []

    def ticker() -> None:
        try:
            for i in range(50):
                rig.node.step(T0 + 0.01 * i)
                rig.node.publish_state()
                rig.node.republish()
        except BaseException as e:  # noqa: BLE001
            errors.append(e)

    th = threading.Thread(target=ticker)
    th.start()
    for _ in range(5):
        assert rig.cmd("pause").ok
        assert rig.cmd("resume").ok
    th.join(10.0)
    assert not errors and rig.node.mission.walker.phase == "moving"


# ------------------------------------------------------- events log, track, onboard replan


def stall(rig: Rig, x: float, y: float, t0: float, t1: float, dt: float = 1.0) -> float:
    """Fixes at (x, y) and a tick every ``dt`` clock s from ``t0`` to ``t1``; the last t."""
    t = t0
    while t <= t1 + 1e-9:
        rig.odom(x, y, t)
        rig.step(t)
        t += dt
    return t - dt


def test_the_events_log_holds_every_published_event_and_each_operator_command(
    make,  # noqa: ANN001
) -> None:
    rig = make()
    assert rig.cmd("start").ok
    rig.odom(2.0, 0.0, T0 + 1.0)
    assert rig.cmd("pause").ok
    assert not rig.cmd("skip", target_id=2).ok  # refused while paused
    assert rig.cmd("resume").ok
    assert rig.cmd("skip", target_id=2).ok
    # a simulator's collision count: the first message is the baseline, each rise an event
    for n in (1, 1, 2, 4, 4):
        rig.publish(SimTruth.TOPIC, SimTruth(x=2.0, y=0.0, yaw=0.0, v=0.0, collisions=n,
                                             in_contact=False, stamp=rig.t))  # fmt: skip
    kinds = rig.kinds()
    records = load_events(rig.node.events_path)
    assert [r["kind"] for r in records] == kinds
    assert len(records) == rig.node.counters[f"{ExecutorEvent.TOPIC}.published"]
    cmds = [r["data"] for r in records if r["kind"] == "command"]
    assert [(c["op"], c["ok"]) for c in cmds] == [
        ("start", True), ("pause", True), ("skip", False), ("resume", True), ("skip", True),
    ]  # fmt: skip
    assert cmds[2]["error"] and "paused" in cmds[2]["error"] and cmds[4]["target_id"] == 2
    assert cmds[0]["error"] is None
    hits = [r["data"]["collisions"] for r in records if r["kind"] == "collision"]
    assert hits == [2, 4]
    assert all(r["stamp"] >= T0 for r in records)


def test_the_track_is_written_at_most_once_a_clock_second_and_the_report_renders(
    make,  # noqa: ANN001
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    rig = make()
    rig.odom(0.0, 0.0, T0 + 0.1)  # idle: not on the track
    assert rig.cmd("start").ok
    for i in range(30):  # 6 clock s of fixes at 5 Hz along the first leg
        rig.odom(0.2 * i, 0.0, T0 + 1.0 + 0.2 * i, v=1.0)
    rig.odom(6.0, 0.0, T0 + 7.5, fix_ok=False)  # no fix: not on the track
    rig.close()
    text = (tmp_path / "state" / "track.csv").read_text()
    lines = text.splitlines()
    assert lines[0] == "stamp,x,y" and text.endswith("\n")
    track = load_track(tmp_path / "state" / "track.csv")
    assert track is not None and len(track) == 6
    assert np.all(np.diff(track[:, 0]) >= 1.0 - 1e-9)
    assert track[0, 0] == pytest.approx(T0 + 1.0) and track[-1, 1] == pytest.approx(5.0)
    # a restarted node appends (no second header), after cutting a truncated last line
    with (tmp_path / "state" / "track.csv").open("a") as f:
        f.write("123.4,5")
    rig2 = make(t=T0 + 8.0)
    rig2.odom(5.5, 0.0, T0 + 8.0)
    rig2.close()
    track = load_track(tmp_path / "state" / "track.csv")
    assert len(track) == 7 and (tmp_path / "state" / "track.csv").read_text().count("stamp") == 1
    # asv executor report renders the folder
    assert report_main(["report", str(tmp_path / "state")]) == 0
    assert "report.json" in capsys.readouterr().out
    rep = json.loads((tmp_path / "state" / "report.json").read_text())
    assert rep["distance_source"] == "track" and rep["distance_m"] == pytest.approx(5.5)
    assert rep["collisions"] == 0 and rep["interventions"] == 0
    assert [o["op"] for o in rep["operator_commands"]] == ["start"]
    assert (tmp_path / "state" / "report.png").stat().st_size > 0
    assert "Mission report" in (tmp_path / "state" / "report.md").read_text()


def test_a_stalled_boat_on_a_deterministic_edge_replans_and_a_restart_resumes_the_replan(
    make,  # noqa: ANN001
    tmp_path: Path,
    policy_file: Path,
    bus2: tuple[Bus, FakeVehicle],
) -> None:
    rig = make(replan_after_s=30.0)
    assert rig.cmd("start").ok
    old = rig.node.mission
    t = stall(rig, 1.0, 0.0, T0 + 1.0, T0 + 30.5)  # 29.5 s without progress: not yet
    assert rig.node.mission is old and "replan" not in rig.kinds()
    t = stall(rig, 1.2, 0.0, t + 1.0, t + 1.0)  # 30.5 s: edges[0] (dock–T1) is blocked
    m = rig.node.mission
    new_file = tmp_path / "tiny.replan-1.policy.json"
    assert m is not old and m.policy_path == new_file.resolve() and new_file.is_file()
    assert m.original == policy_file.resolve()
    assert all({e.u, e.v} != {0, 1} for e in m.policy.graph.edges)
    wait_or_fail(lambda: [e for e in rig.events if e.kind == "replan"], 5.0, "replan event")
    ev = [e for e in rig.events if e.kind == "replan"][-1]
    assert ev.data["edge"]["index"] == 0 and ev.data["at"] == 0 and ev.data["k"] == 1
    assert ev.data["path"] == str(m.policy_path)
    assert rig.node.counters["replans"] == 1
    # the new walker goes on: its first action is published, the state names the replan
    w = m.walker
    assert w.phase in ("moving", "attempting") and w.node_id == m.policy.root
    p = rig.last_path()
    assert p.action_id.startswith(f"{m.policy.root}")
    doc = state_doc(rig)
    assert doc["state"]["policy_path"] == str(new_file.resolve())
    assert doc["state"]["policy_original"] == str(policy_file.resolve())
    assert doc["policy_sha256"] == statefile.policy_hash(new_file)
    assert "replan" in [r["kind"] for r in load_events(rig.node.events_path)]
    rig.close()
    # a restart with the same --policy resumes on the replanned policy
    rig2 = make(t=t + 5.0, on=bus2[0], replan_after_s=30.0)
    m2 = rig2.node.mission
    assert m2 is not None and m2.resumed and rig2.node.health().status != "failed"
    assert m2.policy_path == new_file.resolve() and m2.original == policy_file.resolve()
    assert (m2.walker.phase, m2.walker.node_id) == (w.phase, w.node_id)
    rig2.node.republish()
    assert rig2.last_path().action_id == p.action_id
    # the replanned policy attempts the windy edge from the dock: reaching T2 opens it
    assert p.action_id == "0/cross-1" and m2.walker.phase == "attempting"
    rig2.stay(10.0, 5.0, t + 6.0)
    assert m2.walker.edges == ["A", "T"] and m2.walker.phase == "sampling"
    # and the report reads the replanned mission
    rig2.close()
    assert report_main(["report", str(tmp_path / "state"), "--no-png"]) == 0
    rep = json.loads((tmp_path / "state" / "report.json").read_text())
    assert len(rep["replans"]) == 1 and rep["removed_edges"][0]["u"] == 0


def test_no_replan_while_paused_or_while_progressing(make) -> None:  # noqa: ANN001
    rig = make(replan_after_s=30.0)
    assert rig.cmd("start").ok
    old = rig.node.mission
    # progressing slowly: 3 m per 30 s (> 2 m), the leg not yet done
    t = T0 + 1.0
    for i in range(60):
        t = T0 + 1.0 + i
        rig.odom(0.1 * i, 0.0, t)
        rig.step(t)
    assert rig.node.mission is old
    # stopped and paused: no replan however long
    assert rig.cmd("pause").ok
    t = stall(rig, 5.9, 0.0, t + 1.0, t + 100.0)
    assert rig.node.mission is old
    # resumed: the watch starts again from the resume
    assert rig.cmd("resume").ok
    t0 = t
    t = stall(rig, 5.9, 0.0, t0 + 1.0, t0 + 29.0)
    assert rig.node.mission is old
    assert "replan" not in rig.kinds() and "replan_refused" not in rig.kinds()
    stall(rig, 5.9, 0.0, t0 + 31.0, t0 + 31.0)
    assert rig.node.mission is not old


def test_coming_back_to_the_leg_from_off_the_path_is_progress_not_a_stall(
    make,  # noqa: ANN001
) -> None:
    # Found in the blocked mission (tests/integration/test_mission.py): after a timed-out
    # attempt the leg starts at the edge's near end, 100 m behind the boat; its projection
    # stays at the path's start all the way back. Here: the first leg dock -> T1 (east),
    # the boat 50 m west of the dock coming back at 1 m/s.
    rig = make(replan_after_s=30.0)
    assert rig.cmd("start").ok
    old = rig.node.mission
    t = T0 + 1.0
    for i in range(46):  # 45 s, from (-50, 0) to (-5, 0): s = 0 throughout
        t = T0 + 1.0 + i
        rig.odom(-50.0 + i, 0.0, t, v=1.0)
        rig.step(t)
    assert rig.node.mission is old and "replan" not in rig.kinds()
    # stopped there, off the path: a stall all the same
    stall(rig, -5.0, 0.0, t + 1.0, t + 31.0)
    assert rig.node.mission is not old and "replan" in rig.kinds()


WAY_ROUND = np.array([[0.0, 0.0], [0.0, 39.0], [10.0, 39.0], [10.0, 0.0]])
"""The planner's way round a line of rocks across the first leg (dock (0, 0) → T1
(10, 0)): 39 m to the side, across, back (rock-garden-01007's detour)."""


def on_the_way(d: float) -> tuple[float, float]:
    """The point ``d`` m along :data:`WAY_ROUND` (ENU m)."""
    if d <= 39.0:
        return 0.0, d
    if d <= 49.0:
        return d - 39.0, 39.0
    return 10.0, max(0.0, 88.0 - d)


def ticks_on_the_way(
    rig: Rig, t0: float, n: int, d0: float, speed: float, planner: bool = True
) -> float:
    """``n`` clock s from ``t0``, each: the planner's ``WAY_ROUND`` (a fresh stamp, as its
    5 Hz republication gives; none when not ``planner``), a fix ``d0 + speed·i`` m along
    it, a tick. Returns the last clock time."""
    t = t0
    for i in range(n):
        t = t0 + i
        if planner:
            rig.publish(
                LocalPath.TOPIC, LocalPath(points=WAY_ROUND, feasible=True, cost=88.0, stamp=t)
            )
        rig.odom(*on_the_way(d0 + speed * i), t)
        rig.step(t)
    return t


def test_a_detour_the_planner_leads_the_boat_on_is_progress_not_a_stall(
    make,  # noqa: ANN001
) -> None:
    # rock-garden-01007: the arc length minus the distance off the global path shrank all
    # the way out (the boat 39 m to the side): "no progress" for 120 s, the edge declared
    # blocked. Here 48 s at 1 m/s on the planner's way, the watch at 30 s.
    rig = make(replan_after_s=30.0)
    assert rig.cmd("start").ok
    old = rig.node.mission
    t = ticks_on_the_way(rig, T0 + 1.0, 49, 0.0, 1.0)  # up to (9, 39)
    assert rig.node._position().tolist() == [9.0, 39.0]
    assert rig.node.mission is old and "replan" not in rig.kinds()
    assert old.walker.phase == "moving" and rig.node.counters["arrivals"] == 0
    # stopped there, the planner still leading the way round: a stall all the same
    t = ticks_on_the_way(rig, t + 1.0, 29, 48.0, 0.0)
    assert rig.node.mission is old and "replan" not in rig.kinds()
    ticks_on_the_way(rig, t + 1.0, 2, 48.0, 0.0)
    assert rig.node.mission is not old and "replan" in rig.kinds()


def test_without_a_fresh_local_path_the_detour_is_measured_on_the_global_path(
    make,  # noqa: ANN001
) -> None:
    # the planner's path heard once, then no more (a planner stopped): the global measure
    rig = make(replan_after_s=30.0)
    assert rig.cmd("start").ok
    old = rig.node.mission
    t = ticks_on_the_way(rig, T0 + 1.0, 1, 0.0, 1.0)
    t = ticks_on_the_way(rig, t + 1.0, 28, 1.0, 1.0, planner=False)
    assert rig.node.mission is old
    ticks_on_the_way(rig, t + 1.0, 10, 29.0, 1.0, planner=False)
    assert rig.node.mission is not old and "replan" in rig.kinds()


def test_the_replan_watchs_planner_settings_must_be_positive(tmp_path: Path) -> None:
    for k in ("replan_local_path_max_age_s", "replan_detour_max_s"):
        with pytest.raises(ConfigError, match=k):
            ExecutorConfig(state_dir=str(tmp_path), **{k: 0.0})


def test_a_refused_replan_is_an_event_and_the_boat_keeps_its_command(
    make,  # noqa: ANN001
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def refuse(*a: Any, **k: Any) -> Any:
        raise ReplanError("cannot replan without edge 0–1: no way home")

    monkeypatch.setattr(node_module, "replan", refuse)
    rig = make(replan_after_s=30.0)
    assert rig.cmd("start").ok
    old = rig.node.mission
    before = rig.last_path()
    t = stall(rig, 1.0, 0.0, T0 + 1.0, T0 + 32.0)
    assert rig.node.mission is old and rig.node.counters["replans_refused"] == 1
    ev = [e for e in rig.events if e.kind == "replan_refused"]
    assert len(ev) == 1 and "no way home" in ev[0].data["reason"]
    assert rig.last_path().action_id == before.action_id == "0"
    assert old.walker.phase == "moving"
    stall(rig, 1.0, 0.0, t + 1.0, t + 31.0)  # tried again after another period
    assert rig.node.counters["replans_refused"] == 2


def test_after_a_link_outage_the_failsafes_hold_is_undone_with_manual(
    make,  # noqa: ANN001
    vehicle: FakeVehicle,
) -> None:
    from common.messages import VehicleStatus

    rig = make()
    assert rig.cmd("start").ok

    def status(t: float, mode: str, link_ok: bool = True) -> None:
        rig.t = t
        rig.publish(
            VehicleStatus.TOPIC,
            VehicleStatus(armed=True, mode=mode, battery_v=12.0, battery_pct=80.0,
                          link_ok=link_ok, stamp=t),
        )  # fmt: skip
        rig.step(t)

    status(T0 + 1.0, "MANUAL")
    status(T0 + 2.0, "HOLD")  # an operator's HOLD with the link up: left alone
    status(T0 + 3.0, "MANUAL")
    assert rig.node.counters.get("mode_requests", 0) == 0 and vehicle.requests == []
    status(T0 + 4.0, "MANUAL", link_ok=False)
    status(T0 + 9.0, "HOLD")  # back from the outage in the failsafe's HOLD
    th = wait_or_fail(lambda: rig.node.mode_thread, 5.0, "the MANUAL request")
    th.join(5.0)
    assert [(r.op, r.mode) for r in vehicle.requests] == [("mode", "MANUAL")]
    status(T0 + 10.0, "MANUAL")
    wait_or_fail(lambda: "mode_restored" in rig.kinds(), 5.0, "the mode_restored event")
    # The operator again, link up (statuses 1 s apart: a gap over status_timeout_s would be
    # an outage of its own): no request, once the node has seen that HOLD.
    status(T0 + 11.0, "MANUAL")
    status(T0 + 12.0, "HOLD")
    wait_or_fail(lambda: rig.node.modewatch._mode == "HOLD", 5.0, "the HOLD status")
    rig.step(T0 + 12.5)
    assert len(vehicle.requests) == 1 and not rig.node.modewatch.outage
