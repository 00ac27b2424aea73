"""The onboard replan's progress watch (services/executor/progress.py), driven directly with
clock times and positions: a detour the local planner leads the boat on is progress (the
rock line of rock-garden-01007: the way round by an opening 39 m to the side), holding
station, circling or a path changing under a still boat are not, a planner changing its
mind back and forth is caught by the backstop, and without a (fresh) local path the watch
is the global-path measure it was before."""

from __future__ import annotations

import math
import random
from collections.abc import Iterator

import numpy as np
import pytest

from services.executor.paths import polyline_length, project
from services.executor.progress import (
    ProgressParams,
    ProgressWatch,
    Stall,
    planner_way,
    remaining,
    remaining_by_planner,
)

GLOBAL = np.array([[0.0, 0.0], [100.0, 0.0]])
"""The leg: 100 m along x (ENU m)."""
LINE_X = 30.0
"""A line of rocks across the leg at x = 30 m, its wide opening 39 m to the side (y = 39)."""
DETOUR = np.array([[0.0, 0.0], [25.0, 0.0], [25.0, 39.0], [35.0, 39.0], [35.0, 0.0], [60.0, 0.0]])
"""The planner's way round the line: 39 m sideways, through the opening, back (138 m)."""
SPEED = 0.5
"""The boat's speed along the detour (m/s): slow, as at the line's end (a 39 m detour then
keeps the global measure still for well over 120 s)."""
KEY = ("leg", 0)


def at(points: np.ndarray, d: float) -> np.ndarray:
    """The point at arc length ``d`` (m) of a polyline (its end beyond it)."""
    pts = np.asarray(points, float)
    seg = np.hypot(*np.diff(pts, axis=0).T)
    for a, b, n in zip(pts[:-1], pts[1:], seg, strict=True):
        if d <= n:
            return a + (b - a) * (d / n)
        d -= n
    return pts[-1].copy()


def ticks(t0: float, t1: float, dt: float = 1.0) -> Iterator[float]:
    """Clock times t0, t0 + dt, … up to t1 (s)."""
    for i in range(int(round((t1 - t0) / dt)) + 1):
        yield t0 + i * dt


def watch(**kw: float) -> ProgressWatch:
    return ProgressWatch(ProgressParams(**kw))


def old_watch(after_s: float = 120.0, min_m: float = 2.0):  # noqa: ANN201
    """The watch before progress.py (node.py's): arc length minus the distance off the
    global path must grow by more than ``min_m`` within every ``after_s``."""
    state: dict[str, float] = {}

    def update(t: float, pos: np.ndarray) -> float | None:
        _, q, s = project(GLOBAL, pos)
        prog = s - math.hypot(pos[0] - q[0], pos[1] - q[1])
        if not state:
            state.update(best=prog, t=t)
            return None
        if prog > state["best"] + min_m:
            state.update(best=prog, t=t)
            return None
        if t - state["t"] < after_s:
            return None
        stalled = t - state["t"]
        state["t"] = t
        return stalled

    return update


# ----------------------------------------------------------------------------- measures


def test_remaining_by_a_way_and_by_the_planners_way() -> None:
    assert remaining(GLOBAL, np.array([40.0, 3.0])) == pytest.approx(3.0 + 60.0)
    assert remaining(GLOBAL, np.array([-5.0, 0.0])) == pytest.approx(105.0)
    # on the detour's way out: the rest of the detour, then the global path from x = 60
    b = np.array([25.0, 10.0])
    assert remaining_by_planner(GLOBAL, DETOUR, b) == pytest.approx(29.0 + 10 + 39 + 25 + 40)
    # a local path ending off the global path: the gap back to it counts
    off = np.array([[0.0, 0.0], [50.0, 4.0]])
    assert remaining_by_planner(GLOBAL, off, np.zeros(2)) == pytest.approx(
        polyline_length(off) + 4.0 + 50.0
    )


def test_a_local_path_is_the_planners_way_only_when_fresh_feasible_and_a_path() -> None:
    pts = DETOUR.copy()
    assert planner_way(pts, True, 100.0, 102.9, 3.0) is not None
    assert planner_way(pts, True, 100.0, 103.1, 3.0) is None  # stale
    assert planner_way(pts, True, 110.0, 100.0, 3.0) is None  # from the future
    assert planner_way(pts, False, 100.0, 100.0, 3.0) is None  # no path found
    assert planner_way(pts[:1], True, 100.0, 100.0, 3.0) is None  # the planner's hold
    assert planner_way(np.array([[0.0, 0.0], [np.nan, 1.0]]), True, 0.0, 0.0, 3.0) is None


def test_params_are_checked() -> None:
    with pytest.raises(ValueError, match="after_s"):
        ProgressParams(after_s=0.0)
    with pytest.raises(ValueError, match="detour_max_s"):
        ProgressParams(detour_max_s=-1.0)
    ProgressParams(after_s=math.inf)  # a clock turned off


# ------------------------------------------------------------------------------- detours


def test_following_the_planners_detour_for_200_s_is_progress() -> None:
    w, old = watch(), old_watch()
    stalls, old_stalls = [], []
    for t in ticks(0.0, 200.0):
        pos = at(DETOUR, SPEED * t)
        if (s := w.update(KEY, t, GLOBAL, pos, DETOUR)) is not None:
            stalls.append(t)
        if old(t, pos) is not None:
            old_stalls.append(t)
    assert pos[1] > 0 and pos[0] == pytest.approx(35.0)  # still on the way back
    assert stalls == [] and s is None
    assert w.progress_m == pytest.approx(SPEED * 200.0)
    # measured on the global path alone the same detour is a stall (the campaign's bug)
    assert old_stalls and old_stalls[0] <= 200.0


def test_a_detour_found_mid_leg_is_progress_from_where_it_starts() -> None:
    # rock-garden-01007: 40 s along the leg (the planner's path the global one), then the
    # line is seen and the planner leads the boat round it from where it is
    w = watch()
    straight = GLOBAL.copy()
    for t in ticks(0.0, 40.0):
        assert w.update(KEY, t, GLOBAL, np.array([SPEED * t, 0.0]), straight) is None
    start = np.array([SPEED * 40.0, 0.0])
    detour = np.vstack([start, DETOUR[1:]])
    for t in ticks(41.0, 250.0):
        pos = at(detour, SPEED * (t - 40.0))
        assert w.update(KEY, t, GLOBAL, pos, detour) is None, t
    assert pos[0] > LINE_X and pos[1] == 0.0  # through the opening and back on the leg
    # all of it but the tick the new path came (a new path is no progress by itself)
    assert w.progress_m == pytest.approx(SPEED * (250.0 - 1.0))


def test_holding_station_on_the_detour_is_a_stall_after_replan_after_s() -> None:
    w = watch()
    stop = 60.0
    for t in ticks(0.0, stop):
        assert w.update(KEY, t, GLOBAL, at(DETOUR, SPEED * t), DETOUR) is None
    held = at(DETOUR, SPEED * stop)  # 5 m out on the way sideways
    assert held.tolist() == [25.0, 5.0]
    stalls = []
    for t in ticks(stop + 1.0, stop + 130.0):  # the planner still leads the way round
        s = w.update(KEY, t, GLOBAL, held, DETOUR)
        if s is not None:
            stalls.append((t, s))
    # the last gain of > 2 m was the tick it stopped at (0.5 m a tick: every 5th)
    assert stalls == [(stop + 120.0, Stall(120.0))]


def test_a_path_changing_under_a_boat_holding_station_is_no_progress() -> None:
    # GPS noise and a planner replanning from each noisy position: every path is new
    rng = random.Random(7)
    w = watch()
    held = np.array([25.0, 5.0])
    first = None
    for t in ticks(0.0, 200.0):
        pos = held + np.array([rng.gauss(0, 0.7), rng.gauss(0, 0.7)])
        path = np.vstack([pos, DETOUR[2:]])  # from the boat, up the way round
        if w.update(KEY, t, GLOBAL, pos, path) is not None and first is None:
            first = t
    assert first == 120.0


def test_circling_beside_the_planners_path_is_a_stall() -> None:
    w = watch()
    centre, r = np.array([25.0, 15.0]), 5.0
    stalls = []
    for t in ticks(0.0, 300.0):
        a = SPEED * t / r
        pos = centre + r * np.array([math.cos(a), math.sin(a)])
        if w.update(KEY, t, GLOBAL, pos, DETOUR) is not None:
            stalls.append(t)
    assert stalls and stalls[0] <= 120.0 + 2 * math.pi * r / SPEED  # at most a lap's gain


def test_a_planner_changing_its_mind_back_and_forth_is_caught_by_the_backstop() -> None:
    # round the line by the left (y = +39), then the right (y = -39), … each for 40 s,
    # the boat following each path from where it is: it gains on each, never on the leg
    w = watch(detour_max_s=600.0)
    pos, t, side, stall = np.array([25.0, 0.0]), 0.0, 1.0, None
    w.update(KEY, t, GLOBAL, pos, None)
    while stall is None and t < 2000.0:
        path = np.array([pos, [25.0, 39.0 * side], [35.0, 39.0 * side], [35.0, 0.0], [60.0, 0]])
        d0 = t
        for t in ticks(d0 + 1.0, d0 + 40.0):
            pos = at(path, SPEED * (t - d0))
            stall = w.update(KEY, t, GLOBAL, pos, path)
            if stall is not None:
                break
        side = -side
    assert stall is not None and stall.detour and stall.stalled_s >= 600.0
    assert t <= 600.0 + 1.0
    assert w.progress_m > 200.0  # the planner's way alone would never have stalled


def test_the_way_round_back_onto_the_leg_keeps_the_backstop_quiet() -> None:
    # the backstop at its default does not cut the 39 m detour short, at any speed the
    # planner's way is followed at (down to 0.15 m/s)
    for speed in (0.15, 0.5, 1.0):
        w = watch()
        for t in ticks(0.0, polyline_length(DETOUR) / speed + 100.0):
            pos = at(DETOUR, speed * t)
            if pos[0] >= 60.0:
                pos = np.array([60.0 + speed * t - polyline_length(DETOUR), 0.0])
            assert w.update(KEY, t, GLOBAL, pos, DETOUR if pos[0] < 60 else None) is None


# ------------------------------------------------------------------ without a planner


def trajectory(seed: int, n: int = 900) -> list[np.ndarray]:
    """A deterministic wander on and off the leg: runs, stops, reversals, side steps."""
    rng = random.Random(seed)
    pos, out = np.array([-10.0, 0.0]), []
    v = np.zeros(2)
    for i in range(n):
        if i % 30 == 0:
            mode = rng.choice(["run", "stop", "back", "side", "run"])
            v = {
                "run": np.array([0.6, 0.0]),
                "stop": np.zeros(2),
                "back": np.array([-0.4, 0.0]),
                "side": np.array([0.0, rng.choice([-0.7, 0.7])]),
            }[mode]
        pos = pos + v + np.array([rng.gauss(0, 0.05), rng.gauss(0, 0.05)])
        out.append(pos)
    return out


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_without_a_local_path_the_watch_is_the_global_measure_it_was(seed: int) -> None:
    w, old = watch(after_s=30.0, detour_max_s=math.inf), old_watch(after_s=30.0)
    got, want = [], []
    for i, pos in enumerate(trajectory(seed)):
        t = float(i)
        if (s := w.update(KEY, t, GLOBAL, pos, None)) is not None:
            got.append((t, round(s.stalled_s, 6)))
        if (o := old(t, pos)) is not None:
            want.append((t, round(o, 6)))
    assert got == want and want  # the same stalls at the same times


def test_a_stale_local_path_falls_back_to_the_global_measure() -> None:
    # the planner published the detour once and stopped: the boat on it stalls as before
    w, old = watch(), old_watch()
    got, want = [], []
    for t in ticks(0.0, 200.0):
        pos = at(DETOUR, 0.47 * t)  # (not 0.5 m a tick: no gain of exactly 2 m)
        local = planner_way(DETOUR, True, 0.0, t, 3.0)
        if w.update(KEY, t, GLOBAL, pos, local) is not None:
            got.append(t)
        if old(t, pos) is not None:
            want.append(t)
    assert got == want and want


def test_a_new_leg_or_a_reset_starts_the_watch_again() -> None:
    w = watch(after_s=30.0)
    held = np.array([5.0, 0.0])
    for t in ticks(0.0, 29.0):
        assert w.update(KEY, t, GLOBAL, held) is None
    assert w.update(("leg", 1), 29.5, GLOBAL, held) is None  # another leg: from now
    for t in ticks(30.0, 59.0):
        assert w.update(("leg", 1), t, GLOBAL, held) is None
    w.reset()
    assert not w.watching
    assert w.update(("leg", 1), 60.0, GLOBAL, held) is None and w.watching
    assert w.update(("leg", 1), 89.0, GLOBAL, held) is None
    s = w.update(("leg", 1), 90.0, GLOBAL, held)
    assert s is not None and s.stalled_s == 30.0
    # a refused replan is tried again after another period
    assert w.update(("leg", 1), 119.0, GLOBAL, held) is None
    assert w.update(("leg", 1), 120.0, GLOBAL, held) is not None
