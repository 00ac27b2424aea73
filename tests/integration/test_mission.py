"""The executor's acceptance missions (issue 19), as real processes on a real router.

Simulator → vehicle (MAVLink) → executor → planner (Lateral BIT*; no map in this stack, so
it follows the executor's global path unchecked) → controller (MPC) → vehicle → the
simulated boat, on the example lake (``mission/examples/lake/lake.graph.json``) and its
exact PCCTP policy, solved here. The test plays the operator only: it arms the boat, puts
it in MANUAL and sends ``executor/command start``.

* ``mission-open`` (sim/scenarios/mission-open.toml): the strait (stochastic edge 0, a
  pinch) and the windy edges open; during the first attempt (the strait) the executor is
  killed with SIGKILL: the supervisor restarts it, it resumes from its state file with the
  attempt's timer elapsed time kept (``timer_left_s`` is not reset), and the mission goes
  on.
* ``mission-blocked``: the strait a shoal, so T1 behind it is unreachable; the timer runs
  out, the boat comes back and the policy's blocked branch visits the rest.

Each run must visit every reachable target, sample each exactly once (the sample log),
return home, report (``asv mission report STATE_DIR``) the outcomes the simulator's world
has, the branch cost this test computes itself from the policy file and a distance within
15 % of it; the open run without a collision, the blocked one with contacts only in the
strait (the shoal while attempting: how the world says "blocked"; the narrow channel's
bank on the way back: scraped once, 50 m short of the shoal, in the first full run).
"Home" is the boat at rest within 12 m of the start within 120 clock s of "done": the
executor declares arrival on its filtered fix (the launch point is under trees, GPS
sigma 3 m) and holds station there, so where the boat rests is off by that fix's error
(4 sigma).

Time scale ``ASV_MISSION_SCALE`` (default 4: the light stack takes ~0.6 cores at 4x, so
the two runs fit side by side on a 2-core machine, as ``make test-mission`` runs them).
A mission is 3.9-5.2 km at the ~0.6 m/s the boat makes of the walker's 0.8, 1.8-2.2
clock hours: ~27 and ~33 wall minutes at 4x. These tests are marked ``mission``, out of
``make test``. Waits are on ``executor/state`` and ``sim/truth`` with wall timeouts of
3x the mission's expected clock time; a failure says
where the boat was and what health said.
"""

from __future__ import annotations

import json
import math
import os
import signal
from pathlib import Path

import numpy as np
import pytest
from support.helpers import run_asv, wait_for
from support.polyline import dist_and_progress

from common import clock
from common.fileio import atomic_write_json
from common.messages import SimTruth
from mission.graph import MissionGraph
from mission.pcctp import solve
from mission.policy import policy_document
from sim.mission import MissionWatch, wait_until
from sim.stack import SimStack

ROOT = Path(__file__).resolve().parents[2]
GRAPH = ROOT / "mission/examples/lake/lake.graph.json"
SCALE = float(os.environ.get("ASV_MISSION_SCALE", "4"))
SERVICES = ("vehicle", "controller", "planner", "executor")
STRAIT = 0  # stochastic edge 0: the pinch between the basins (T1 behind it)
STRAIT_NODES = (6, 7)  # its ends, P1a and P1b (a straight edge)
STRAIT_WITHIN_M = 10.0  # contacts in the blocked run: this close to the strait's line
T1 = 1  # graph node of T1
HOME_WITHIN_M = 12.0  # truth distance to the start at the end (GPS sigma 3 m at home)
SETTLE_S = 120.0  # clock s after "done" for the boat to come to rest on its hold
DISTANCE_TOL = 0.15
MIN_SPEED = 0.45  # m/s the boat makes at least (for the timeouts only)
KILL_AFTER_S = 20.0  # clock s into the strait's attempt before SIGKILL

# The whole mission's budget (wall s): past wall_timeout() of the longer branch, ~4.7 km.
pytestmark = [pytest.mark.mission, pytest.mark.timeout(int(3 * 12000 / SCALE) + 900)]


def branch_cost(policy: dict, letters: str) -> float:
    """The policy's cost (m) of its branch under the edge outcomes ``letters``, walked here
    from the policy file (action costs; an attempt adds the edge's length when open, its
    blocked cost when blocked): the number the report must agree with."""
    nodes = {n["id"]: n for n in policy["nodes"]}
    edges = policy["graph"]["stochastic_edges"]
    cost, nid = 0.0, policy["root"]
    while nid is not None:
        n = nodes[nid]
        act = n["action"]
        cost += act["cost"]
        if act["kind"] == "home":
            break
        if act["kind"] == "attempt":
            e = edges[act["edge_id"]]
            blocked = letters[act["edge_id"]] == "U"
            cost += e.get("blocked_cost", e["length"]) if blocked else e["length"]
            nid = nodes[n["next"]]["blocked" if blocked else "traversable"]
        else:
            nid = n["next"]
    return cost


def solved_policy(tmp_path: Path) -> tuple[Path, dict]:
    g = MissionGraph.load(GRAPH)
    doc = policy_document(g, solve(g))
    path = tmp_path / "lake.policy.json"
    atomic_write_json(path, doc)
    return path, doc


def wall_timeout(doc: dict, letters: str) -> float:
    """3x the mission's expected clock time (slowest speed, samples), in wall s."""
    n_targets = len(doc["graph"]["targets"])
    clock_s = branch_cost(doc, letters) / MIN_SPEED + n_targets * 120.0
    return 3.0 * clock_s / SCALE + 120.0


def fly(
    tmp_path: Path, scenario: str, kill_during_attempt: bool
) -> tuple[MissionWatch, dict, dict]:
    """Run one mission; returns the recorder, the policy document and the report."""
    policy, doc = solved_policy(tmp_path)
    state_dir = tmp_path / "state"
    world = "T" * 4 if scenario == "mission-open" else "UTTT"
    with SimStack(
        scenario,
        services=SERVICES,
        time_scale=SCALE,
        args={"executor": ["--policy", str(policy), "--state-dir", str(state_dir)]},
    ) as st:
        m = MissionWatch(st.client(), SERVICES)
        m.arm(wait_until)
        m.start(wait_until)
        if kill_during_attempt:
            kill_and_resume(m)
        m.ended.wait(wall_timeout(doc, world))
        s = m.state()
        assert s is not None and s.phase == "done", f"mission not done; {m.said()}"
        # The boat ends home, held there (truth; the GPS is under trees there: its error,
        # sigma 3 m, is where the boat is held, so HOME_WITHIN_M is 4 sigma).
        home = doc["graph"]["xy"][doc["graph"]["start"]]

        def at_home(t: SimTruth) -> bool:
            return abs(t.v) < 0.2 and math.hypot(t.x - home[0], t.y - home[1]) <= HOME_WITHIN_M

        assert m.wait_truth(at_home, SETTLE_S / SCALE + 30.0), f"not home; {m.said()}"
    r = run_asv("mission", "report", str(state_dir), "--json", timeout=120.0)
    assert r.returncode == 0, r.stderr[-2000:]
    report = json.loads(r.stdout)
    assert (state_dir / "report.md").exists() and (state_dir / "report.png").exists()
    return m, doc, report


def kill_and_resume(m: MissionWatch) -> None:
    """SIGKILL the executor KILL_AFTER_S into the strait's attempt; it must come back
    (another pid) and resume the attempt with its timer's elapsed time kept."""
    attempt_s = KILL_AFTER_S * 40 / SCALE + 600.0  # wall s to reach the strait
    ok = wait_for(
        lambda: (s := m.state()) is not None and s.phase == "attempting", attempt_s, step=0.2
    )
    assert ok, f"no attempt; {m.said()}"
    limit = m.state().timer_left_s  # type: ignore[union-attr]
    ok = wait_for(lambda: m.state().timer_left_s <= limit - KILL_AFTER_S, 300.0, step=0.1)  # type: ignore[union-attr]
    assert ok, f"attempt timer not running; {m.said()}"
    with m.lock:
        pid, before = m.states[-1]
        n_before = len(m.states)
    t_before = clock.now()
    assert pid > 0 and before.phase == "attempting", m.said()
    os.kill(pid, signal.SIGKILL)
    ok = wait_for(lambda: any(p not in (0, pid) for p, _ in m.states[n_before:]), 120.0)
    assert ok, f"the executor did not come back after SIGKILL; {m.said()}"
    with m.lock:
        after = next(s for p, s in m.states[n_before:] if p not in (0, pid))
    t_after = clock.now()
    assert after.phase == "attempting" and after.policy_node == before.policy_node, (
        f"resumed in {after.phase} at {after.policy_node}, killed in {before.phase} at "
        f"{before.policy_node}"
    )
    # Elapsed time kept: not reset to the limit; the downtime counts (the boat went on).
    assert after.timer_left_s <= before.timer_left_s + 0.5, (before, after)
    assert after.timer_left_s >= before.timer_left_s - (t_after - t_before) - 2.0, (
        before,
        after,
    )
    assert any(e.kind == "resumed" for e in m.events), [e.kind for e in m.events]


def check_report(m: MissionWatch, doc: dict, report: dict, world: str) -> None:
    g = doc["graph"]
    targets = set(g["targets"])
    reachable = targets if world[STRAIT] == "T" else targets - {T1}
    assert report["completed"] is True, report["status"]
    assert report["time_scale"] == SCALE  # the executor's clock, in its state file
    assert set(report["targets_sampled"]) == reachable, report["targets_sampled"]
    assert set(report["targets_reachable"]) == reachable
    # Each sampled exactly once: the sample log itself.
    ids = [s["target_id"] for s in report["samples"]]
    assert sorted(ids) == sorted(reachable), ids
    # Every outcome decided is the world's; the strait always decided.
    final = m.state()
    assert final is not None
    letters = "".join(final.edges)
    assert letters[STRAIT] == world[STRAIT], letters
    for e, (got, truth) in enumerate(zip(letters, world, strict=True)):
        assert got in ("A", truth), f"edge {e}: {got}, the world's {truth}"
    # The branch and the distance agree with the policy.
    branch = branch_cost(doc, letters)
    assert report["branch_cost_m"] == pytest.approx(branch, rel=1e-9)
    dist = report["distance_m"]
    assert dist is not None and abs(dist / branch - 1.0) <= DISTANCE_TOL, (
        f"distance {dist:.0f} m vs the branch's {branch:.0f} m"
    )


def test_mission_strait_open_with_the_executor_killed_during_an_attempt(
    tmp_path: Path,
) -> None:
    m, doc, report = fly(tmp_path, "mission-open", kill_during_attempt=True)
    check_report(m, doc, report, "TTTT")
    assert m.contacts == [], m.contacts


def test_mission_strait_blocked(tmp_path: Path) -> None:
    m, doc, report = fly(tmp_path, "mission-blocked", kill_during_attempt=False)
    check_report(m, doc, report, "UTTT")
    # Contacts only in the strait: the shoal while attempting (how the world says
    # "blocked"), and its narrow channel on the way out and back.
    u, v = (np.asarray(doc["graph"]["xy"][i], float) for i in STRAIT_NODES)
    for _phase, x, y in m.contacts:
        off = dist_and_progress(np.array([u, v]), np.array([x, y]))[0]
        assert off <= STRAIT_WITHIN_M, f"contact at ({x:.0f}, {y:.0f}), {off:.0f} m off the strait"
    assert any(phase == "attempting" for phase, _, _ in m.contacts), "the shoal was not met"
