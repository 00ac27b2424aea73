"""The policy walker (services/executor/walker.py): every transition, clock under test control.

The main fixture is a hand-made policy whose structure is known (three nodes, two stochastic
edges, both branches of both attempts); the example lake's solved policy is walked in every
world and checked against ``mission.evaluate.run_policy``.
"""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from support.executor_policies import SOUTH, XY, tiny

from common.messages import ExecutorEvent, ExecutorState, GlobalPath
from mission.evaluate import all_worlds, run_policy
from mission.graph import MissionGraph
from mission.pcctp import solve
from mission.policy import Policy, policy_document
from services.executor.walker import (
    Done,
    Event,
    HoldStation,
    Output,
    PublishPath,
    TriggerSampler,
    Walker,
    WalkerParams,
)

ROOT = Path(__file__).resolve().parents[3]
LAKE = ROOT / "mission" / "examples" / "lake" / "lake.graph.json"

# support.executor_policies' TINY (dock 0, T1 10 m east, T2 5 m north of T1; stochastic
# 0 a pinch 1–2 of 5 m, 1 a windy 0–2 of 12 m, straight 11.2 m: shorter than the known way
# 2–1–0 of 15 m, so abort must not take it while it is A), here without its origin and
# with T2 unnamed.
DOC: dict[str, Any] = tiny(
    nodes=[{"kind": "start", "name": "dock"}, {"kind": "target", "name": "T1"}, {}]
)
del DOC["graph"]["origin"]
GRAPH: dict[str, Any] = DOC["graph"]
SPEED, FACTOR, MARGIN, HOLD = 0.8, 1.5, 30.0, 30.0


def limit(length_m: float) -> float:
    """The paper's timer as the issue states it (not the code's)."""
    return length_m / SPEED * FACTOR + MARGIN


LIMIT0, LIMIT1 = limit(5.0), limit(12.0)


def policy() -> Policy:
    return Policy.from_dict(copy.deepcopy(DOC))


def walker(**params: Any) -> Walker:
    return Walker(policy(), WalkerParams(**params))


def of(out: list[Output], cls: type) -> list[Any]:
    return [o for o in out if isinstance(o, cls)]


def kinds(out: list[Output]) -> list[str]:
    return [o.kind for o in out if isinstance(o, Event)]


def only_path(out: list[Output]) -> PublishPath:
    paths = of(out, PublishPath)
    assert len(paths) == 1, out
    return paths[0]


def near(points: np.ndarray, p: Any, tol: float = 1e-9) -> bool:
    return bool(np.min(np.hypot(*(np.atleast_2d(points) - np.asarray(p)).T)) <= tol)


def length(points: np.ndarray) -> float:
    return float(sum(math.dist(a, b) for a, b in zip(points[:-1], points[1:], strict=True)))


def assert_refused(w: Walker, out: list[Output], *words: str) -> None:
    assert len(out) == 1 and isinstance(out[0], Event) and out[0].kind == "refused", out
    for word in words:
        assert word in out[0].text, (word, out[0].text)


def plain(x: Any) -> Any:
    """Comparable plain data: arrays as lists, floats rounded to 1e-9 (a restored timer's
    start is recomputed from its elapsed time)."""
    if isinstance(x, np.ndarray):
        return plain(x.tolist())
    if isinstance(x, dict):
        return {k: plain(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [plain(v) for v in x]
    if isinstance(x, float):
        return round(x, 9)
    return x


def norm(outs: list[Any]) -> list[tuple[str, Any]]:
    """Outputs as comparable plain data."""
    return [(type(o).__name__, plain(vars(o) if o is not None else None)) for o in outs]


def to_first_attempt(w: Walker) -> float:
    """Start, reach T1 at 12 s, sample it (triggered at 42 s, confirmed at 43 s): the
    crossing of edge 0 starts at 43 s."""
    w.start(0.0)
    w.arrived(12.0)
    w.tick(12.0 + HOLD)
    w.sample_done(43.0)
    assert w.phase == "attempting"
    return 43.0


# --------------------------------------------------------------------------- params


def test_params_defaults_and_timer() -> None:
    p = WalkerParams()
    assert (p.speed_mps, p.timer_factor, p.timer_margin_s) == (0.8, 1.5, 30.0)
    assert (p.goal_tolerance_m, p.sample_hold_s) == (3.0, 30.0)
    assert (p.sampler_channel, p.sampler_pwm, p.max_step_m) == (9, 1900, 2.0)
    assert p.timer_limit_s(100.0) == pytest.approx(100.0 / 0.8 * 1.5 + 30.0)
    for bad in ({"speed_mps": 0.0}, {"timer_margin_s": -1.0}, {"sample_hold_s": math.inf},
                {"sampler_channel": 0}, {"sampler_pwm": 5000}, {"timer_factor": True}):  # fmt: skip
        with pytest.raises(ValueError, match="WalkerParams"):
            WalkerParams(**bad)


def test_bad_geometry_is_refused_at_construction() -> None:
    d = copy.deepcopy(DOC)
    d["graph"]["edges"][1]["path"] = [[0.0, 0.0], [10.0, -40.0], [30.0, 5.0]]
    with pytest.raises(ValueError, match=r"policy node \d: .*edges\[1\]"):
        Walker(Policy.from_dict(d))


# --------------------------------------------------------------------------- the walk


def test_start_publishes_the_first_move() -> None:
    w = walker()
    assert w.state_view(0.0)["phase"] == "idle" and w.current_command() is None
    out = w.start(0.0)
    assert kinds(out)[:2] == ["start", "action"]
    p = only_path(out)
    assert p.edge_id == -1 and p.speed_hint == 0.8 and p.goal_tolerance_m == 3.0
    assert np.array_equal(p.points[0], XY[0]) and np.array_equal(p.points[-1], XY[1])
    assert np.all(np.hypot(*np.diff(p.points, axis=0).T) <= 2.0 + 1e-9)
    GlobalPath(stamp=0.0, action_id=p.action_id, points=p.points, speed_hint=p.speed_hint,
               goal_tolerance_m=p.goal_tolerance_m, edge_id=p.edge_id).validate()  # fmt: skip
    view = w.state_view(0.0)
    assert view == {"policy_node": "0", "phase": "moving", "visited": [], "edges": ["A", "A"],
                    "timer_left_s": 0.0, "last_event": "node 0: go to T1 (node 1)",
                    "paused": False}  # fmt: skip
    ExecutorState(stamp=0.0, **view).validate()
    assert norm([w.current_command()]) == norm([p])


def test_move_done_holds_then_samples_then_attempts() -> None:
    w = walker()
    w.start(0.0)
    out = w.arrived(12.0)
    assert w.phase == "sampling" and kinds(out) == ["arrived", "sampling"]
    (hold,) = of(out, HoldStation)
    assert np.array_equal(hold.point, XY[1])
    assert w.tick(12.0 + HOLD - 0.01) == []  # still holding
    assert w.state_view(40.0)["visited"] == []
    out = w.tick(12.0 + HOLD)
    assert of(out, TriggerSampler) == [TriggerSampler(9, 1900, 1)]
    assert w.visited == [1] and w.phase == "sampling"
    assert w.tick(42.5) == []  # triggered once only
    out = w.sample_done(43.0)
    assert kinds(out)[0] == "sampled"
    # Node 1 attempts from T1 itself: no approach path, the crossing at once.
    p = only_path(out)
    assert p.edge_id == 0 and w.phase == "attempting" and w.node_id == 1
    assert np.array_equal(p.points[0], XY[1]) and np.array_equal(p.points[-1], XY[2])
    assert w.state_view(43.0)["timer_left_s"] == pytest.approx(LIMIT0)
    assert w.state_view(53.0)["timer_left_s"] == pytest.approx(LIMIT0 - 10.0)


def test_attempt_open_samples_the_far_end_and_goes_home() -> None:
    w = walker()
    t0 = to_first_attempt(w)
    out = w.arrived(t0 + LIMIT0 - 1.0)
    assert kinds(out) == ["arrived", "edge_open", "sampling"]
    assert w.edges == ["T", "A"] and w.phase == "sampling"
    assert np.array_equal(of(out, HoldStation)[0].point, XY[2])
    t = t0 + LIMIT0 - 1.0 + HOLD
    assert of(w.tick(t), TriggerSampler) == [TriggerSampler(9, 1900, 2)]
    out = w.sample_done(t + 1.0)
    p = only_path(out)  # node 3: home via T1 over the now open pinch
    assert w.phase == "returning" and w.node_id == 3 and p.edge_id == -1
    assert np.array_equal(p.points[0], XY[2]) and np.array_equal(p.points[-1], XY[0])
    assert near(p.points, XY[1]) and length(p.points) == pytest.approx(15.0)
    out = w.arrived(t + 20.0)
    assert w.phase == "done" and kinds(out)[-1] == "done"
    (done,) = of(out, Done)
    assert done == Done(True, "done", (1, 2), (1, 2), (), "TA")
    assert w.current_command() is None
    assert_refused(w, w.arrived(t + 21.0), "phase done")


def test_attempt_timed_out_takes_the_blocked_branch() -> None:
    w = walker()
    t0 = to_first_attempt(w)
    assert w.tick(t0 + LIMIT0 - 0.01) == []
    assert w.timer_left_s(t0 + LIMIT0 - 0.01) == pytest.approx(0.01)
    out = w.tick(t0 + LIMIT0)
    assert kinds(out)[:2] == ["edge_blocked", "action"] and w.edges == ["U", "A"]
    # Node 4: back from T1 to the dock (an approach), then the windy edge from the dock.
    p = only_path(out)
    assert w.node_id == 4 and w.phase == "moving" and p.edge_id == -1
    assert np.array_equal(p.points[0], XY[1]) and np.array_equal(p.points[-1], XY[0])
    out = w.arrived(t0 + LIMIT0 + 15.0)
    assert of(out, HoldStation) == []  # the dock is no target
    p = only_path(out)
    assert w.phase == "attempting" and p.edge_id == 1
    assert np.array_equal(p.points[0], XY[0]) and np.array_equal(p.points[-1], XY[2])
    t1 = t0 + LIMIT0 + 15.0
    assert w.timer_left_s(t1) == pytest.approx(LIMIT1)
    out = w.tick(t1 + LIMIT1)
    assert w.edges == ["U", "U"] and w.node_id == 7 and w.phase == "moving"
    p = only_path(out)  # the long way round
    assert near(p.points, SOUTH[1]) and near(p.points, SOUTH[2])
    assert np.array_equal(p.points[-1], XY[2])
    t = t1 + LIMIT1 + 130.0
    w.arrived(t)
    assert w.phase == "sampling"
    w.tick(t + HOLD)
    out = w.sample_done(t + HOLD)
    p = only_path(out)
    assert w.node_id == 8 and w.phase == "returning"
    assert near(p.points, SOUTH[2]) and np.array_equal(p.points[-1], XY[0])
    out = w.arrived(t + 200.0)
    assert of(out, Done) == [Done(True, "done", (1, 2), (1, 2), (), "UU")]


def test_arrival_after_the_timer_counts_as_blocked() -> None:
    w = walker()
    t0 = to_first_attempt(w)
    out = w.arrived(t0 + LIMIT0 + 5.0)  # nobody ticked in between
    assert "late_arrival" in kinds(out) and "edge_open" not in kinds(out)
    assert w.edges == ["U", "A"] and w.node_id == 4 and w.visited == [1]
    assert of(out, HoldStation) == []  # T2 is not sampled: the boat is taken back


def test_attempt_open_branch_of_the_windy_edge_goes_home_over_it() -> None:
    w = walker()
    t0 = to_first_attempt(w)
    w.tick(t0 + LIMIT0)
    w.arrived(t0 + LIMIT0 + 15.0)
    t1 = t0 + LIMIT0 + 15.0
    w.arrived(t1 + LIMIT1 / 2)  # across in time
    assert w.edges == ["U", "T"] and w.phase == "sampling"
    w.tick(t1 + LIMIT1 / 2 + HOLD)
    out = w.sample_done(t1 + LIMIT1 / 2 + HOLD)
    p = only_path(out)
    assert w.node_id == 6 and length(p.points) == pytest.approx(math.hypot(10, 5))
    assert of(w.arrived(t1 + 300.0), Done)[0].edges == "UT"


def drive(w: Walker, world: tuple[bool, ...], step_s: float = 7.0) -> dict[str, Any]:
    """Play the boat and the sampler in ``world``: report arrivals at once, let blocked
    attempts time out. Checks that every new path starts where the boat is."""
    g = w.policy.graph
    t = 0.0
    out = w.start(t)
    at = np.asarray(g.xy[g.start], float)
    travelled, blocked, crossings, outputs = 0.0, 0.0, 0, list(out)
    for _ in range(10_000):
        for p in of(out, PublishPath):
            assert np.allclose(p.points[0], at), (p.action_id, p.points[0], at)
        if w.phase in ("done", "aborted"):
            break
        cmd = w.current_command()
        if w.phase == "sampling":
            t += w.params.sample_hold_s
            out = w.tick(t)
            t += 1.0
            out += w.sample_done(t)
        elif w.phase == "attempting" and not world[cmd.edge_id]:
            t += w.timer_left_s(t)
            out = w.tick(t)
            blocked += g.stochastic_edges[cmd.edge_id].blocked_cost
            crossings += 1
        else:
            t += step_s
            out = w.arrived(t)
            travelled += length(cmd.points)
            crossings += cmd.edge_id >= 0
            at = cmd.points[-1]
        outputs += out
        ExecutorState(stamp=t, **w.state_view(t)).validate()
    return {"t": t, "distance": travelled + blocked, "outputs": outputs, "crossings": crossings}


def test_every_world_of_the_example_lake_agrees_with_the_policy_evaluation() -> None:
    g = MissionGraph.load(LAKE)
    pol = Policy.from_dict(policy_document(g, solve(g)))
    nodes = [pol.nodes[i] for i in sorted(pol.nodes)]
    for world, _ in all_worlds(g):
        w = Walker(pol)
        run = drive(w, world)
        ref = run_policy(g, nodes, pol.root, world)
        assert ref.ok, ref.error
        assert w.phase == "done"
        done = of(run["outputs"], Done)
        assert len(done) == 1 and done[0].completed
        assert set(w.sampled) == set(ref.visited) and len(w.sampled) == len(set(w.sampled))
        triggers = [o.target_id for o in of(run["outputs"], TriggerSampler)]
        assert sorted(triggers) == sorted(ref.visited)  # each reachable target exactly once
        for eid, letter in enumerate(w.edges):
            if letter != "A":
                assert letter == ("T" if world[eid] else "U")
        assert run["distance"] == pytest.approx(ref.distance, abs=1.0)
        for e in of(run["outputs"], Event):
            ExecutorEvent(stamp=0.0, kind=e.kind, text=e.text, data=e.data).encode()


# --------------------------------------------------------------------------- pause / resume


def test_pause_freezes_the_attempt_timer_and_resume_republishes() -> None:
    w = walker()
    t0 = to_first_attempt(w)
    crossing = w.current_command()
    out = w.pause(t0 + 10.0)
    assert kinds(out) == ["pause"] and w.paused and w.phase == "attempting"
    assert w.state_view(t0 + 10.0)["paused"] is True  # executor/state says so
    (hold,) = of(out, HoldStation)
    assert hold.point is None  # where the boat is
    for t in (t0 + 10.0, t0 + 500.0):
        assert w.timer_left_s(t) == pytest.approx(LIMIT0 - 10.0)
    assert w.tick(t0 + 500.0) == []
    assert_refused(w, w.arrived(t0 + 500.0), "paused")
    out = w.resume(t0 + 500.0)
    assert kinds(out) == ["resume"] and not w.paused
    assert w.state_view(t0 + 500.0)["paused"] is False
    assert norm(of(out, PublishPath)) == norm([crossing])
    assert w.timer_left_s(t0 + 500.0) == pytest.approx(LIMIT0 - 10.0)
    assert w.tick(t0 + 490.0 + LIMIT0 - 0.01) == []
    assert "edge_blocked" in kinds(w.tick(t0 + 490.0 + LIMIT0))


def test_pause_at_a_position_and_during_sampling() -> None:
    w = walker()
    w.start(0.0)
    out = w.pause(3.0, position=[4.0, 0.5])
    assert np.array_equal(of(out, HoldStation)[0].point, [4.0, 0.5])
    assert np.array_equal(w.current_command().point, [4.0, 0.5])
    w.resume(5.0)
    w.arrived(12.0)
    out = w.pause(22.0, position=[99.0, 99.0])  # sampling: held on the target
    assert np.array_equal(of(out, HoldStation)[0].point, XY[1])
    assert w.tick(1000.0) == []  # the hold is frozen too
    out = w.resume(1000.0)
    assert np.array_equal(of(out, HoldStation)[0].point, XY[1])
    assert w.tick(1000.0 + 19.9) == []  # 10 s were held before the pause
    assert of(w.tick(1000.0 + 20.0), TriggerSampler)
    w.pause(1021.0)
    out = w.sample_done(1022.0)  # confirmed while paused: no move yet
    assert kinds(out) == ["sampled"] and w.phase == "sampling"
    out = w.resume(1023.0)
    assert w.phase == "attempting" and only_path(out).edge_id == 0


def test_sample_confirmation_timeout_goes_on() -> None:
    w = walker(sample_confirm_timeout_s=10.0)
    w.start(0.0)
    w.arrived(12.0)
    w.tick(42.0)
    assert w.tick(51.9) == []
    out = w.tick(52.0)
    assert "sample_unconfirmed" in kinds(out) and w.phase == "attempting"
    assert w.visited == [1]


# --------------------------------------------------------------------------- abort


def test_abort_during_a_crossing_goes_back_over_known_open_edges() -> None:
    w = walker()
    t0 = to_first_attempt(w)
    out = w.abort(t0 + 2.0, position=[10.0, 2.5])  # half-way up the pinch
    assert kinds(out) == ["abort"] and w.phase == "returning"
    p = only_path(out)
    assert p.action_id == "abort" and p.edge_id == -1
    assert np.array_equal(p.points[0], [10.0, 2.5]) and np.array_equal(p.points[-1], XY[0])
    assert near(p.points, XY[1]) and length(p.points) == pytest.approx(12.5)
    assert np.all(np.hypot(*np.diff(p.points, axis=0).T) <= 2.0 + 1e-9)
    assert w.state_view(t0 + 3.0)["timer_left_s"] == 0.0
    assert w.tick(t0 + LIMIT0 + 1.0) == []  # the attempt's timer is gone
    out = w.arrived(t0 + LIMIT0 + 20.0)
    assert w.phase == "aborted"
    assert of(out, Done) == [Done(False, "aborted", (1,), (1,), (), "AA")]
    assert_refused(w, w.abort(t0 + LIMIT0 + 21.0), "phase aborted")


def test_abort_without_position_starts_at_the_last_node() -> None:
    w = walker()
    t0 = to_first_attempt(w)
    p = only_path(w.abort(t0 + 2.0))
    assert np.array_equal(p.points[0], XY[1]) and np.array_equal(p.points[-1], XY[0])
    assert length(p.points) == pytest.approx(10.0)


def test_abort_goes_on_along_a_known_open_leg_when_that_is_shorter() -> None:
    w = walker()
    t0 = to_first_attempt(w)
    w.tick(t0 + LIMIT0)  # blocked: node 4 takes the boat from T1 back to the dock
    p = only_path(w.abort(t0 + LIMIT0 + 9.0, position=[1.0, 0.5]))
    assert np.array_equal(p.points[-1], XY[0]) and not near(p.points, XY[1], 1.0)
    assert length(p.points) == pytest.approx(0.5 + 1.0)  # onto the leg, then on to the dock


def test_abort_while_sampling_never_uses_an_ambiguous_edge() -> None:
    w = walker()
    t0 = to_first_attempt(w)
    w.arrived(t0 + 5.0)  # pinch open: sampling T2, windy edge still A
    out = w.abort(t0 + 6.0)
    p = only_path(out)
    # The A windy edge (12 m) would be shorter than 2–1–0 (15 m): not taken.
    assert np.array_equal(p.points[0], XY[2]) and near(p.points, XY[1])
    assert length(p.points) == pytest.approx(15.0)
    assert of(w.tick(t0 + 100.0), TriggerSampler) == []  # the sample is not taken
    assert w.visited == [1]


def test_abort_never_uses_a_blocked_edge() -> None:
    w = walker()
    t0 = to_first_attempt(w)
    w.tick(t0 + LIMIT0)
    w.arrived(t0 + LIMIT0 + 10.0)
    t1 = t0 + LIMIT0 + 10.0
    w.tick(t1 + LIMIT1)  # both edges blocked: the long way round to T2
    w.arrived(t1 + LIMIT1 + 100.0)
    assert w.phase == "sampling"
    p = only_path(w.abort(t1 + LIMIT1 + 101.0))
    assert near(p.points, SOUTH[1]) and near(p.points, SOUTH[2])


def test_abort_refusals() -> None:
    w = walker()
    assert_refused(w, w.abort(0.0), "phase idle")
    t0 = to_first_attempt(w)
    w.arrived(t0 + 1.0)
    w.tick(t0 + 1.0 + HOLD)
    w.sample_done(t0 + 2.0 + HOLD)
    assert w.phase == "returning"
    assert_refused(w, w.abort(t0 + 3.0 + HOLD), "already returning home")
    w2 = walker()
    w2.start(0.0)
    w2.abort(1.0)
    assert_refused(w2, w2.abort(2.0), "already returning home after an abort")
    w3 = walker()
    w3.start(0.0)
    assert_refused(w3, w3.abort(1.0, position=[math.nan, 0.0]), "non-finite")
    assert w3.phase == "moving"


# --------------------------------------------------------------------------- skip / force


def test_skip_before_start_passes_the_target_unsampled() -> None:
    w = walker()
    out = w.skip(0.0, 2)
    assert kinds(out) == ["skip"] and w.visited == [2] and w.skipped == [2]
    t0 = to_first_attempt(w)
    out = w.arrived(t0 + 3.0)  # at T2 over the open pinch: no sampling, straight home
    assert w.phase == "returning" and of(out, HoldStation) == []
    out = w.arrived(t0 + 30.0)
    assert of(out, Done) == [Done(True, "done", (2, 1), (1,), (2,), "TA")]


def test_skip_the_target_being_held_leaves_it_at_once() -> None:
    w = walker()
    w.start(0.0)
    w.arrived(12.0)
    out = w.skip(20.0, 1)
    assert of(out, TriggerSampler) == [] and w.phase == "attempting"
    assert only_path(out).edge_id == 0
    assert w.visited == [1] and w.sampled == []


def test_skip_refusals() -> None:
    w = walker()
    assert_refused(w, w.skip(0.0, 0), "node 0 is not a target")
    assert_refused(w, w.skip(0.0, 7), "not a target")
    assert_refused(w, w.skip(0.0, True), "not an int")
    to_first_attempt(w)
    assert_refused(w, w.skip(50.0, 1), "already sampled")
    w.skip(50.0, 2)
    assert_refused(w, w.skip(51.0, 2), "already skipped")
    w.pause(52.0)
    assert_refused(w, w.skip(53.0, 2), "paused")


def test_force_blocked_takes_the_blocked_branch_now() -> None:
    w = walker()
    t0 = to_first_attempt(w)
    out = w.force(t0 + 3.0, "U")
    assert kinds(out)[:2] == ["edge_blocked", "action"] and w.edges == ["U", "A"]
    assert of(out, Event)[0].data["how"] == "forced"
    assert w.node_id == 4 and np.array_equal(only_path(out).points[-1], XY[0])


def test_force_traversable_stops_the_timer_and_carries_on() -> None:
    w = walker()
    t0 = to_first_attempt(w)
    out = w.force(t0 + 3.0, "T")
    assert kinds(out) == ["edge_open"] and w.edges == ["T", "A"] and of(out, PublishPath) == []
    assert w.phase == "attempting" and w.timer_left_s(t0 + 4.0) == 0.0
    assert w.tick(t0 + LIMIT0 + 100.0) == []  # no timeout any more
    out = w.arrived(t0 + LIMIT0 + 200.0)
    assert kinds(out) == ["arrived", "sampling"] and w.edges == ["T", "A"]
    assert_refused(w, w.force(t0 + LIMIT0 + 201.0, "U"), "phase sampling")


def test_force_refusals() -> None:
    w = walker()
    assert_refused(w, w.force(0.0, "U"), "no attempt in progress", "phase idle")
    w.start(0.0)
    assert_refused(w, w.force(1.0, "U"), "phase moving")
    w = walker()
    t0 = to_first_attempt(w)
    assert_refused(w, w.force(t0 + 1.0, "X"), "'X' is not 'T' or 'U'")
    w.force(t0 + 1.0, "T")
    assert_refused(w, w.force(t0 + 2.0, "U"), "already decided T")
    w = walker()
    t0 = to_first_attempt(w)
    w.pause(t0 + 1.0)
    assert_refused(w, w.force(t0 + 2.0, "U"), "paused")


# --------------------------------------------------------------------------- refusals


def test_refused_commands_change_nothing() -> None:
    w = walker()
    before = w.snapshot()
    for out, words in [
        (w.resume(0.0), ("resume", "not paused")),
        (w.arrived(0.0), ("no path is being followed", "phase idle")),
        (w.sample_done(0.0), ("no sample is pending",)),
        (w.pause(0.0), ("nothing to pause",)),
        (w.tick(math.nan), ("not a finite number",)),
    ]:
        assert_refused(w, out, *words)
    assert w.snapshot() == before
    w.start(10.0)
    mid = w.snapshot()
    assert_refused(w, w.start(11.0), "already started")
    assert_refused(w, w.tick(9.0), "before the last accepted call")
    assert_refused(w, w.sample_done(11.0), "no sample is pending")
    w.arrived(12.0)
    assert_refused(w, w.sample_done(13.0), "the sampler has not been triggered")
    w.pause(13.0)
    assert_refused(w, w.pause(14.0), "already paused")
    assert w.snapshot()["revision"] == mid["revision"] + 2


# --------------------------------------------------------------------------- persistence


def scripts() -> list[list[tuple[str, float, Any]]]:
    """Input sequences that pass through every phase (and a pause in each timed phase)."""
    a0 = 43.0
    return [
        [("start", 0.0, None), ("arrived", 12.0, None), ("tick", 30.0, None),
         ("pause", 31.0, None), ("resume", 35.0, None), ("tick", 46.0, None),
         ("sample_done", 47.0, None), ("tick", 50.0, None), ("pause", 55.0, None),
         ("tick", 100.0, None), ("resume", 120.0, None), ("arrived", 125.0, None),
         ("tick", 155.0, None), ("sample_done", 156.0, None), ("tick", 160.0, None),
         ("arrived", 170.0, None), ("tick", 171.0, None)],
        [("start", 0.0, None), ("arrived", 12.0, None), ("tick", 42.0, None),
         ("sample_done", a0, None), ("tick", a0 + LIMIT0, None), ("arrived", 100.0, None),
         ("tick", 110.0, None), ("abort", 111.0, [3.0, 4.0]), ("tick", 112.0, None),
         ("arrived", 130.0, None), ("tick", 131.0, None)],
        [("start", 0.0, None), ("skip", 1.0, 2), ("arrived", 12.0, None),
         ("tick", 42.0, None), ("sample_done", a0, None), ("force", 44.0, "T"),
         ("tick", 544.0, None), ("arrived", 600.0, None), ("arrived", 610.0, None)],
    ]  # fmt: skip


def apply(w: Walker, cmd: str, t: float, arg: Any) -> list[Output]:
    if cmd in ("start", "arrived", "tick", "sample_done", "resume"):
        return getattr(w, cmd)(t)
    if cmd in ("pause", "abort"):
        return getattr(w, cmd)(t, arg)
    return getattr(w, cmd)(t, arg)


def test_resume_from_a_snapshot_taken_in_every_phase() -> None:
    seen: set[str] = set()
    for script in scripts():
        for k in range(len(script) + 1):
            w = walker()
            t = 0.0
            for cmd, t, arg in script[:k]:
                assert "refused" not in kinds(apply(w, cmd, t, arg)), (k, cmd)
            seen.add(w.phase + ("/paused" if w.paused else ""))
            snap = json.loads(json.dumps(w.snapshot()))  # what the state file holds
            r = Walker.restore(policy(), snap, t)
            assert plain(r.state_view(t)) == plain(w.state_view(t))
            assert norm([r.current_command()]) == norm([w.current_command()])
            for cmd, t2, arg in script[k:]:
                a, b = apply(w, cmd, t2, arg), apply(r, cmd, t2, arg)
                assert norm(a) == norm(b), (k, cmd, t2)
                assert "refused" not in kinds(a), (k, cmd, a)
                assert plain(r.state_view(t2)) == plain(w.state_view(t2))
            a, b = w.snapshot(), r.snapshot()
            for s in (a, b):  # the same elapsed time, from a different start and pause total
                if s["timer"]:
                    del s["timer"]["start_t"], s["timer"]["paused_s"]
            assert plain(a) == plain(b)
    assert {"idle", "moving", "attempting", "sampling", "returning", "done", "aborted",
            "attempting/paused", "sampling/paused"} <= seen  # fmt: skip


def test_an_interrupted_attempt_keeps_its_elapsed_time() -> None:
    w = walker()
    t0 = to_first_attempt(w)
    w.tick(t0 + 10.0)
    snap = json.loads(json.dumps(w.snapshot()))
    assert snap["timer"]["start_t"] == t0 and snap["timer"]["elapsed_s"] == pytest.approx(10.0)
    # Down for 20 s: the boat went on, the timer counts it (default) ...
    r = Walker.restore(policy(), snap, t0 + 30.0)
    assert r.timer_left_s(t0 + 30.0) == pytest.approx(LIMIT0 - 30.0)
    assert r.tick(t0 + LIMIT0 - 0.01) == []
    assert "edge_blocked" in kinds(r.tick(t0 + LIMIT0))
    # ... or keeps the elapsed time of the snapshot as it was.
    r = Walker.restore(policy(), snap, t0 + 30.0, WalkerParams(resume_counts_downtime=False))
    assert r.timer_left_s(t0 + 30.0) == pytest.approx(LIMIT0 - 10.0)
    assert r.tick(t0 + 20.0 + LIMIT0 - 0.01) == []
    assert "edge_blocked" in kinds(r.tick(t0 + 20.0 + LIMIT0))
    # A clock that went back (new epoch): the snapshot's elapsed time is kept.
    r = Walker.restore(policy(), snap, 5.0)
    assert r.timer_left_s(5.0) == pytest.approx(LIMIT0 - 10.0)
    # A timer already out when restored fires on the first tick.
    r = Walker.restore(policy(), snap, t0 + 1000.0)
    assert r.timer_left_s(t0 + 1000.0) == 0.0
    assert "edge_blocked" in kinds(r.tick(t0 + 1000.0))
    # Paused at the snapshot: frozen whatever the downtime.
    w.pause(t0 + 25.0)
    r = Walker.restore(policy(), json.loads(json.dumps(w.snapshot())), t0 + 900.0)
    assert r.paused and r.timer_left_s(t0 + 900.0) == pytest.approx(LIMIT0 - 25.0)
    assert r.tick(t0 + 5000.0) == []
    out = r.resume(t0 + 5000.0)
    assert only_path(out).edge_id == 0
    assert r.timer_left_s(t0 + 5000.0) == pytest.approx(LIMIT0 - 25.0)


def test_a_target_is_never_sampled_twice_across_a_restore() -> None:
    w = walker()
    w.start(0.0)
    w.arrived(12.0)
    w.tick(42.0)  # triggered
    r = Walker.restore(policy(), json.loads(json.dumps(w.snapshot())), 50.0)
    assert r.phase == "sampling" and r.visited == [1]
    assert of(r.tick(51.0), TriggerSampler) == []
    out = r.sample_done(52.0)
    assert r.phase == "attempting" and only_path(out).edge_id == 0
    # A restore mid-hold (not triggered) triggers once, after the rest of the hold.
    w = walker()
    w.start(0.0)
    w.arrived(12.0)
    w.tick(22.0)
    r = Walker.restore(policy(), json.loads(json.dumps(w.snapshot())), 22.0)
    assert r.tick(41.9) == [] and of(r.tick(42.0), TriggerSampler) == [TriggerSampler(9, 1900, 1)]


def test_restore_refuses_a_snapshot_that_does_not_fit() -> None:
    w = walker()
    to_first_attempt(w)
    good = w.snapshot()
    for change, match in [
        ({"version": 2}, "version"),
        ({"phase": "paused"}, "phase"),
        ({"node": 2}, "node 2 is not an OR node"),
        ({"node": 99}, "node 99"),
        ({"leg": 5}, "no leg 5"),
        ({"edges": "AAA"}, "edges"),
        ({"visited": [0], "sampled": [0]}, "non-target"),
        ({"visited": []}, "visited is not sampled plus skipped"),
        ({"node": 0, "leg": 0}, "no crossing"),
        ({"outcome": "X"}, "outcome"),
    ]:
        bad = copy.deepcopy(good)
        bad.update(change)
        with pytest.raises(ValueError, match=match):
            Walker.restore(policy(), bad, 100.0)
    bad = copy.deepcopy(good)
    del bad["timer"]
    with pytest.raises(ValueError, match="malformed"):
        Walker.restore(policy(), bad, 100.0)
