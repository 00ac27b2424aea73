"""The wind-aware crossing timer (services/executor/underway.py, ``Walker.speed``), from
campaign mission gusts-01000: a 6.3 m/s wind from 21 deg gusting 2.3 m/s; the open pinch
4-5 (87.17 m, due east) was decided blocked by the paper's timer, 194 s of its 193 s, the
boat 60 m along it (0.31 m/s made good, under way all the time: its track in the report)."""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
import pytest
from support.executor_policies import TINY

from mission.graph import MissionGraph
from mission.policy import Policy, expected_value
from services.executor.underway import UnderwaySpeed, timer_speed
from services.executor.walker import Event, Output, Walker, WalkerParams

EDGE_M = 87.17
"""gusts-01000's stochastic edge 0 (lake.graph.json)."""
MADE_GOOD_MPS = 60.0 / 193.6
"""gusts-01000: the boat's way along the edge when the timer ran out (m / s)."""
NOMINAL_LIMIT = EDGE_M / 0.8 * 1.5 + 30.0
"""The paper's timer as the issue states it (length / 0.8 m/s x 1.5 + 30 s): 193.4 s."""
MOST_LIMIT = EDGE_M / 0.4 * 1.5 + 30.0
"""The crossing time at most doubled (timer_max_stretch 2): 356.9 s."""


def gusts_policy() -> Policy:
    """support.executor_policies' TINY with its pinch (edge 0, T1 → T2) as long as
    gusts-01000's, and the home route over it costed to match."""
    doc: dict[str, Any] = copy.deepcopy(TINY)
    doc["graph"]["stochastic_edges"][0]["length"] = EDGE_M
    doc["nodes"][3]["action"]["cost"] = EDGE_M + 10.0
    graph = MissionGraph.from_dict(doc["graph"])
    doc["expected_cost"] = expected_value(graph, {n["id"]: n for n in doc["nodes"]}, 0)
    return Policy.from_dict(doc)


def to_crossing(w: Walker) -> float:
    """Start, reach T1, sample it: the crossing of edge 0 starts; returns its clock time."""
    w.start(0.0)
    w.arrived(12.0)
    w.tick(42.0)
    w.sample_done(43.0)
    assert w.phase == "attempting"
    return 43.0


def drive(w: Walker, t0: float, t1: float, speed: Any, dt: float = 0.2) -> list[Output]:
    """Odometry every ``dt`` s from ``t0`` to ``t1`` at ``speed(t - t0)`` m/s, the timers
    ticked after each sample; stops at the decision. Returns every output."""
    out: list[Output] = []
    for t in np.arange(t0, t1, dt):
        out += w.speed(float(t), float(speed(t - t0)))
        out += w.tick(float(t))
        if w.phase != "attempting":
            break
    return out


def gusty(s: float) -> float:
    """A forward speed that swings with gusts round the run's mean made good (m/s)."""
    return MADE_GOOD_MPS + 0.12 * math.sin(s / 7.4)


def events(out: list[Output], kind: str) -> list[Event]:
    return [o for o in out if isinstance(o, Event) and o.kind == kind]


# ----------------------------------------------------------------------------- pure parts


def test_only_samples_under_way_count_and_gaps_are_capped() -> None:
    u = UnderwaySpeed(0.15)
    u.add(0.0, 0.5)
    u.add(1.0, 0.5)  # 1 s at 0.5
    u.add(2.0, 0.05)  # held: not under way
    u.add(12.0, 0.3)  # a 10 s gap in the odometry counts 1 s
    u.add(11.0, 9.9)  # back in time: ignored
    u.add(13.0, math.nan)  # not a number: ignored
    assert u.seconds == pytest.approx(2.0) and u.metres == pytest.approx(0.8)
    assert u.mean_mps(2.0) == pytest.approx(0.4) and u.mean_mps(2.5) is None
    assert UnderwaySpeed.from_dict(u.to_dict(), 0.15) == u
    with pytest.raises(ValueError, match="negative"):
        UnderwaySpeed.from_dict({"seconds": -1.0, "metres": 0.0, "last_t": None}, 0.15)


def test_the_timer_speed_is_clamped_to_the_nominal_and_the_stretch() -> None:
    assert timer_speed(0.8, None, 2.0) == 0.8
    assert timer_speed(0.8, 1.1, 2.0) == 0.8  # faster than nominal: the paper's limit
    assert timer_speed(0.8, 0.5, 2.0) == 0.5
    assert timer_speed(0.8, 0.1, 2.0) == 0.4
    assert timer_speed(0.8, 0.5, 1.0) == 0.8  # no stretch
    with pytest.raises(ValueError, match="timer_max_stretch"):
        WalkerParams(timer_max_stretch=0.5)
    with pytest.raises(ValueError, match="timer_underway_mps"):
        WalkerParams(timer_underway_mps=-0.1)


# ------------------------------------------------------------------------ gusts-01000


def test_gusts_01000_the_open_edge_is_reached_on_the_stretched_timer() -> None:
    w = Walker(gusts_policy())
    t0 = to_crossing(w)
    arrival = t0 + EDGE_M / MADE_GOOD_MPS  # 281 s on the crossing at the run's pace
    out = drive(w, t0, arrival, gusty)
    assert w.phase == "attempting" and w.timer_left_s(arrival) > 0
    stretched = events(out, "timer")
    limits = [e.data["limit_s"] for e in stretched]
    assert limits and all(b >= a + 10.0 for a, b in zip(limits, limits[1:], strict=False))
    assert NOMINAL_LIMIT + 10.0 <= stretched[-1].data["limit_s"] <= MOST_LIMIT + 1e-6
    out = w.arrived(arrival)
    assert w.edges[0] == "T" and events(out, "edge_open")


def test_gusts_01000_with_the_papers_fixed_timer_the_open_edge_is_decided_blocked() -> None:
    w = Walker(gusts_policy(), WalkerParams(timer_max_stretch=1.0))
    t0 = to_crossing(w)
    out = drive(w, t0, t0 + 400.0, gusty)
    (blocked,) = events(out, "edge_blocked")
    assert w.edges[0] == "U" and not events(out, "timer")
    assert blocked.data["elapsed_s"] == pytest.approx(NOMINAL_LIMIT, abs=0.25)


@pytest.mark.parametrize(
    "what, speed",
    [
        ("held by a planner without a way", lambda s: 0.05),
        ("circling or detouring at cruise", lambda s: 0.8),
        ("faster than nominal", lambda s: 1.1),
    ],
)
def test_a_blocked_edge_is_decided_on_the_papers_limit(what: str, speed: Any) -> None:
    w = Walker(gusts_policy())
    t0 = to_crossing(w)
    out = drive(w, t0, t0 + 400.0, speed)
    (blocked,) = events(out, "edge_blocked")
    assert w.edges[0] == "U", what
    assert blocked.data["elapsed_s"] == pytest.approx(NOMINAL_LIMIT, abs=0.25), what


def test_the_stretch_waits_for_time_under_way_and_never_exceeds_its_cap() -> None:
    w = Walker(gusts_policy())
    t0 = to_crossing(w)
    drive(w, t0, t0 + 19.0, lambda s: 0.1 if s < 5.0 else 0.2)  # 14 s under way
    assert w.timer_left_s(t0 + 19.0) == pytest.approx(NOMINAL_LIMIT - 19.0, abs=0.25)
    drive(w, t0 + 19.0, t0 + 60.0, lambda s: 0.2)  # slower than half the nominal
    assert w.timer_left_s(t0 + 60.0) == pytest.approx(MOST_LIMIT - 60.0, abs=0.25)


def test_pause_stops_the_measure_and_a_restore_keeps_it() -> None:
    w = Walker(gusts_policy())
    t0 = to_crossing(w)
    drive(w, t0, t0 + 30.0, lambda s: 0.3)
    limit = w.timer_left_s(t0 + 30.0) + 30.0
    assert limit > NOMINAL_LIMIT
    w.pause(t0 + 30.0)
    drive(w, t0 + 30.0, t0 + 60.0, lambda s: 0.16)  # paused: nothing counts
    snap = w.snapshot(t0 + 60.0)
    w.resume(t0 + 60.0)
    assert snap["underway"]["seconds"] == pytest.approx(30.0, abs=0.3)
    r = Walker.restore(gusts_policy(), snap, t0 + 60.0, WalkerParams())
    assert r._underway == w._underway  # noqa: SLF001
    r.resume(t0 + 60.0)
    assert r.timer_left_s(t0 + 60.0) == pytest.approx(w.timer_left_s(t0 + 60.0))
    # a snapshot from before the wind-aware timer (no underway key) still restores
    old = {k: v for k, v in snap.items() if k not in ("underway", "announced_s")}
    assert Walker.restore(gusts_policy(), old, t0 + 60.0)._underway is None  # noqa: SLF001
    bad = {**snap, "underway": {"seconds": "x", "metres": 0.0, "last_t": None}}
    with pytest.raises(ValueError, match="snapshot"):
        Walker.restore(gusts_policy(), bad, t0 + 60.0)
