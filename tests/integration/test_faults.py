"""Faults during a whole mission (issue 21's acceptance), the full stack as real processes.

Router, simulator (bundled ``example`` scenario: the rock breaking the surface on the
start-T4 line, a submerged one, a 3 m/s gusting westerly, tree cover at the launch) and
every onboard service (vehicle, controller, perception, sonar, mapper, planner, executor,
webui) under the supervisor at ``ASV_FAULT_SCALE`` (default 2) clock s per wall s. The
policy is the drill lake's: the quick lake (start and T4, 295 m apart) with its one edge
made stochastic (windy, p_block 0.2), so the outbound leg is an *attempt* with a timer and
an edge outcome to get wrong; solved here with :func:`mission.pcctp.solve`. The test is
the operator (arm, MANUAL, start) and the saboteur:

* ``kills``: SIGKILL of each service in turn, each waited on until the supervisor's
  restart reports health with another pid: executor, sonar, webui while attempting the
  edge; mapper, perception, planner, controller, vehicle on the way back (the vehicle
  bridge's restart outlasts the autopilot's 3 s GCS failsafe, which puts the boat in HOLD:
  the executor's mode watch sets MANUAL again).
* ``outages``: a GPS outage of 20 clock s 30 m into the attempt (no edge outcome may be
  decided meanwhile: the edge is open, so never U); the autopilot link lost 5 clock s at
  70 m (the simulator's trace: thrust neutral within 0.5 clock s; the mission resumes);
  the router killed for 5 wall s on the way back (thrust neutral within 0.5 clock s of
  the kill, every service heard again through the new router, the mission completes).

Verdicts: the executor done, the policy's one target sampled exactly once (the sample
log), the edge T, 0 collisions (``sim/truth``), 0 interventions. Marker ``mission``
(``make test-mission``): ~10 wall min each at 2x, and the whole stack needs the machine to
itself. The neutral-thrust times are clock times read off the simulator's trace, where
the stamps are the physics ticks' own.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import pytest
from support.helpers import wait_for

from common import clock
from common.fileio import atomic_write_json
from common.messages import SimFault
from mission.graph import MissionGraph
from mission.pcctp import solve
from mission.policy import policy_document
from services.executor.report import write_report
from sim.mission import SERVICES, MissionWatch, mission_stack, wait_until
from sim.stack import SimStack

ROOT = Path(__file__).resolve().parents[2]
QUICK = ROOT / "mission/examples/lake/quick.graph.json"
SCALE = float(os.environ.get("ASV_FAULT_SCALE", "2"))
NEUTRAL_WITHIN_S = 0.5  # clock s from the fault to neutral thrust at the autopilot
MIN_SPEED = 0.45  # m/s the boat makes at least (for the timeouts only)
RESTART_WALL_S = 120.0  # a killed service's new pid in its health within this (wall s)

pytestmark = [pytest.mark.mission, pytest.mark.timeout(int(4 * 1500 / SCALE) + 600)]


def drill_policy(tmp_path: Path) -> tuple[Path, dict]:
    """The quick lake with its edge stochastic, solved; the policy file and document."""
    g = json.loads(QUICK.read_text())
    edge = g["edges"].pop(0)
    g["stochastic_edges"] = [{**edge, "p_block": 0.2, "kind": "windy"}]
    g["name"] = "example-lake-drill"
    g["raster"] = str(QUICK.parent / g["raster"])
    graph_path = tmp_path / "drill.graph.json"
    atomic_write_json(graph_path, g)
    mg = MissionGraph.load(graph_path)
    doc = policy_document(mg, solve(mg))
    path = tmp_path / "drill.policy.json"
    atomic_write_json(path, doc)
    return path, doc


def wall_timeout(doc: dict) -> float:
    """3x the mission's expected clock time (there and back at the slowest speed, the
    sample), in wall s."""
    clock_s = 2.0 * doc["graph"]["stochastic_edges"][0]["length"] / MIN_SPEED + 120.0
    return 3.0 * clock_s / SCALE + 120.0


def along(m: MissionWatch, xy: list[float], metres: float, timeout: float) -> None:
    """Wait (on ``sim/truth``) until the boat is ``metres`` from ``xy``."""
    ok = m.wait_truth(lambda t: math.hypot(t.x - xy[0], t.y - xy[1]) >= metres, timeout)
    assert ok, f"the boat never got {metres} m from {xy}; {m.said()}"


def phase_is(m: MissionWatch, phase: str, timeout: float) -> None:
    ok = wait_for(lambda: (s := m.state()) is not None and s.phase == phase, timeout, step=0.2)
    assert ok, f"no phase {phase}; {m.said()}"


def kill_and_wait(st: SimStack, m: MissionWatch, name: str) -> None:
    """SIGKILL ``name``; wait until its health names another pid (restarted, running)."""
    old = m.pid(name)
    assert old > 0, f"no health from {name} yet; {m.said()}"
    assert st.supervisor.kill(name) == old
    ok = wait_for(lambda: m.pid(name) not in (0, old), RESTART_WALL_S, step=0.2)
    assert ok, f"{name} not back {RESTART_WALL_S:.0f} s after SIGKILL; {m.said()}"


def trace_records(path: Path, kind: str) -> list[dict]:
    lines = path.read_text().splitlines() if path.exists() else []
    return [r for r in map(json.loads, lines) if r["kind"] == kind]


def neutral_delay(trace: Path, t_fault: float) -> float:
    """Clock s from ``t_fault`` to the thrust turning neutral at the autopilot, which must
    have been driving then (the simulator's trace)."""
    thrust = trace_records(trace, "thrust")
    before = [r for r in thrust if r["t"] <= t_fault]
    assert before and before[-1]["neutral"] is False, f"not driving at {t_fault}: {before[-3:]}"
    after = [r["t"] for r in thrust if r["t"] > t_fault and r["neutral"]]
    assert after, f"thrust never neutral after {t_fault}: {thrust[-5:]}"
    return after[0] - t_fault


def fly(tmp_path: Path, drill) -> tuple[MissionWatch, dict, dict]:  # noqa: ANN001
    """Run the drill mission with ``drill(stack, watch, doc, trace)`` as saboteur once it
    started; returns the watch, the policy document and the report."""
    policy, doc = drill_policy(tmp_path)
    state_dir = tmp_path / "state"
    trace = tmp_path / "sim-trace.jsonl"
    stack = mission_stack(
        policy, state_dir, "example", SCALE, SERVICES, sim_args=["--trace", str(trace)]
    )
    with stack as st:
        m = MissionWatch(st.client(), SERVICES)
        m.arm(wait_until)
        m.start(wait_until)
        drill(st, m, doc, trace)
        assert m.ended.wait(wall_timeout(doc)), f"mission not ended; {m.said()}"
        s = m.state()
        assert s is not None and s.phase == "done", f"mission not done; {m.said()}"
    report = json.loads(write_report(state_dir, policy)["json"].read_text())
    return m, doc, report


def check(m: MissionWatch, doc: dict, report: dict) -> None:
    """Completed; T4 sampled exactly once; the edge decided T, never U; no contact."""
    target = doc["graph"]["targets"][0]
    assert report["completed"] is True, report["status"]
    assert [s["target_id"] for s in report["samples"]] == [target], report["samples"]
    assert report["targets_sampled"] == report["targets_reachable"] == [target]
    assert report["edges"] == {"0": "T"}, report["edges"]
    with m.lock:
        letters = {s.edges[0] for _, s in m.states}
    assert "U" not in letters, "the open edge was taken as blocked at some point"
    assert report["collisions"] == 0 and m.contacts == [], m.contacts
    assert report["interventions"] == 0


def test_each_service_killed_in_turn_mid_mission(tmp_path: Path) -> None:
    def drill(st: SimStack, m: MissionWatch, doc: dict, trace: Path) -> None:
        start, t4 = doc["graph"]["xy"][0], doc["graph"]["xy"][1]
        phase_is(m, "attempting", 300.0)
        along(m, start, 20.0, 300.0)
        for name in ("executor", "sonar", "webui"):
            kill_and_wait(st, m, name)
        s = m.state()
        assert s is not None and s.phase == "attempting", f"after the kills: {m.said()}"
        assert any(e.kind == "resumed" for e in m.events), [e.kind for e in m.events]
        phase_is(m, "returning", wall_timeout(doc))
        along(m, t4, 10.0, 300.0)
        for name in ("mapper", "perception", "planner", "controller", "vehicle"):
            kill_and_wait(st, m, name)

    m, doc, report = fly(tmp_path, drill)
    check(m, doc, report)


def test_gps_link_and_router_outages_mid_mission(tmp_path: Path) -> None:
    seen: dict[str, float] = {}

    def drill(st: SimStack, m: MissionWatch, doc: dict, trace: Path) -> None:
        start, t4 = doc["graph"]["xy"][0], doc["graph"]["xy"][1]
        phase_is(m, "attempting", 300.0)
        along(m, start, 30.0, 300.0)
        assert m.query(SimFault.TOPIC, SimFault(kind="gps_outage", duration_s=20.0))
        along(m, start, 70.0, 300.0)
        s = m.state()
        assert s is not None and s.phase == "attempting" and s.edges[0] == "A", m.said()
        assert m.query(SimFault.TOPIC, SimFault(kind="link_loss", duration_s=5.0))
        ok = wait_for(lambda: any(e.kind == "mode_restored" for e in m.events), 120.0, 0.2)
        assert ok, f"MANUAL not restored after the link outage; {m.said()}"
        on = [r["t"] for r in trace_records(trace, "fault") if r["fault"] == "link_loss"]
        seen["link"] = neutral_delay(trace, on[0])
        phase_is(m, "returning", wall_timeout(doc))
        along(m, t4, 15.0, 300.0)
        before = {k: id(v) for k, v in m.health.items()}
        t_kill = clock.now()
        st.supervisor.kill("router", down_s=5.0)
        ok = wait_for(
            lambda: all(id(m.health.get(k)) != before.get(k) for k in ("sim", *SERVICES)),
            RESTART_WALL_S,
            step=0.2,
        )
        assert ok, f"not every service heard again after the router's restart; {m.said()}"
        seen["router"] = neutral_delay(trace, t_kill)

    m, doc, report = fly(tmp_path, drill)
    print(f"neutral thrust after the fault, clock s: {seen}")  # shown with pytest -rP
    check(m, doc, report)
    assert seen["link"] <= NEUTRAL_WITHIN_S, seen
    assert seen["router"] <= NEUTRAL_WITHIN_S, seen
