"""GPS-robust action completion (services/executor/completion.py): each rule, the filter,
the outage / dead-reckoning bound, attempt vs move, and a seeded simulation harness (a boat
driving a path at 0.8 m/s with GPS noise sigma 3 m x HDOP, fixes at 1-5 Hz, outages at the
edge's end) over 200 seeds: no missed and no false completion."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from common.config import ConfigError
from services.executor.completion import (
    ALONG_TRACK,
    END_GATE,
    WITHIN_TOLERANCE,
    Completion,
    CompletionDetector,
    CompletionParams,
)

STRAIGHT = np.array([[0.0, 0.0], [50.0, 0.0]])  # 50 m east


def park(
    det: CompletionDetector,
    x: float,
    y: float,
    n: int,
    t0: float = 0.0,
    hz: float = 1.0,
    hdop: float = 1.0,
) -> float:
    """Feed ``n`` exact fixes of a boat parked at (x, y) with zero odometry; returns the
    time of the last one."""
    t = t0
    for k in range(n):
        t = t0 + k / hz
        det.on_odom(t, 0.0, 0.0)
        det.on_fix(t, x, y, hdop)
    return t


def drive(
    det: CompletionDetector,
    start: tuple[float, float],
    yaw: float,
    speed: float,
    t0: float,
    t1: float,
    fixes: bool = True,
    fix_hz: float = 2.0,
    offset: tuple[float, float] = (0.0, 0.0),
) -> list[tuple[float, float, float]]:
    """Drive straight from ``start`` at ``speed`` (m/s) along ``yaw`` (rad, ENU) from ``t0``
    to ``t1`` with odometry at 10 Hz and (when ``fixes``) exact fixes at ``fix_hz``, the fix
    displaced by ``offset``; the status is asked at every odometry sample. Returns the truth
    (t, x, y) per odometry sample."""
    truth = []
    n = round((t1 - t0) * 10)
    every = max(round(10 / fix_hz), 1)
    for k in range(n + 1):
        t = t0 + k / 10
        x = start[0] + speed * (t - t0) * math.cos(yaw)
        y = start[1] + speed * (t - t0) * math.sin(yaw)
        det.on_odom(t, speed, yaw)
        if fixes and k % every == 0:
            det.on_fix(t, x + offset[0], y + offset[1], 1.0)
        det.status(t)
        truth.append((t, x, y))
    return truth


# -- parameters, inputs -----------------------------------------------------------------


@pytest.mark.parametrize(
    "kw",
    [
        {"window_s": 0.0},
        {"min_fixes": 0},
        {"confirm_fixes": 0},
        {"max_window_s": 1.0, "window_s": 2.0},
        {"max_hdop": 0.4},
        {"dr_max_distance_m": -1.0},
        {"cross_track_max_m": 0.0},
    ],
)
def test_params_refuse_bad_values(kw: dict) -> None:
    with pytest.raises(ConfigError):
        CompletionParams(**kw)


@pytest.mark.parametrize(
    "path", [np.zeros((0, 2)), np.zeros((3,)), np.zeros((2, 3)), np.array([[0, 0], [np.nan, 1]])]
)
def test_reset_refuses_bad_paths(path: np.ndarray) -> None:
    with pytest.raises(ValueError):
        CompletionDetector().reset(path, 3.0, attempt=False)


def test_reset_refuses_bad_tolerance() -> None:
    with pytest.raises(ValueError):
        CompletionDetector().reset(STRAIGHT, 0.0, attempt=False)


def test_bad_fixes_are_counted_and_ignored() -> None:
    det = CompletionDetector()
    det.on_fix(1.0, 0.0, 0.0, 1.0)
    det.on_fix(2.0, math.nan, 0.0, 1.0)
    det.on_fix(3.0, 0.0, 0.0, 0.0)  # HDOP 0
    det.on_fix(4.0, 0.0, 0.0, 99.0)  # above max_hdop
    det.on_fix(0.5, 0.0, 0.0, 1.0)  # out of order
    assert det.rejected_fixes == 4


def test_no_fixes_means_unknown_position() -> None:
    det = CompletionDetector()
    det.reset(STRAIGHT, 3.0, attempt=False)
    st = det.status(10.0)
    assert isinstance(st, Completion)
    assert not st.done and st.reason == "" and st.position is None
    assert math.isnan(st.progress_m) and math.isinf(st.fix_age_s)


# -- the filter -------------------------------------------------------------------------


def test_filter_weights_fixes_by_inverse_hdop_squared() -> None:
    det = CompletionDetector(CompletionParams(min_fixes=2, window_s=5.0))
    det.on_fix(0.0, 0.0, 0.0, 1.0)
    det.on_fix(1.0, 3.0, 6.0, 2.0)
    pos = det.status(1.0).position
    assert pos is not None
    w1, w2 = 1.0, 1.0 / 4.0
    assert pos[0] == pytest.approx((w1 * 0.0 + w2 * 3.0) / (w1 + w2))
    assert pos[1] == pytest.approx((w1 * 0.0 + w2 * 6.0) / (w1 + w2))


def test_filter_propagates_fixes_by_odometry_to_the_query_time() -> None:
    det = CompletionDetector()
    det.reset(STRAIGHT, 3.0, attempt=False)
    truth = drive(det, (0.0, 0.0), 0.0, 1.0, 0.0, 10.0)
    t, x, y = truth[-1]
    st = det.status(t)
    assert st.position == pytest.approx((x, y), abs=1e-9)  # no lag behind the boat
    assert st.progress_m == pytest.approx(x) and st.cross_track_m == pytest.approx(0.0, abs=1e-9)
    # between fixes it is propagated too (fixes at 2 Hz, asked 0.3 s after one)
    det.on_odom(t + 0.1, 1.0, 0.0)
    det.on_odom(t + 0.2, 1.0, 0.0)
    pos = det.status(t + 0.3).position
    assert pos == pytest.approx((x + 0.3, y), abs=1e-9)


def test_window_needs_min_fixes() -> None:
    p = CompletionParams()
    det = CompletionDetector(p)
    park(det, 5.0, 5.0, p.min_fixes - 1)
    assert det.status(float(p.min_fixes - 2)).position is None
    det.on_fix(float(p.min_fixes - 1), 5.0, 5.0, 1.0)
    assert det.status(float(p.min_fixes - 1)).position == pytest.approx((5.0, 5.0))


# -- the rules --------------------------------------------------------------------------


def test_within_tolerance_fires_after_confirm_fixes() -> None:
    p = CompletionParams()
    det = CompletionDetector(p)
    det.reset(STRAIGHT, 3.0, attempt=True)
    # parked 2 m short of the end (within the 3 m tolerance): the first filtered position
    # exists at fix min_fixes; it must hold for confirm_fixes consecutive fixes
    first_done = None
    for k in range(p.min_fixes + p.confirm_fixes + 3):
        det.on_odom(float(k), 0.0, 0.0)
        det.on_fix(float(k), 48.0, 0.0, 1.0)
        if det.status(float(k)).done and first_done is None:
            first_done = k + 1  # fixes fed so far
    assert first_done == p.min_fixes + p.confirm_fixes - 1
    st = det.status(100.0)
    assert st.done and st.reason == WITHIN_TOLERANCE and st.t_done == first_done - 1
    assert not st.done_on_dead_reckoning


def test_end_gate_fires_beyond_the_end_with_a_lateral_offset() -> None:
    det = CompletionDetector()
    det.reset(STRAIGHT, 3.0, attempt=True)
    # 8 m left of the path: outside the tolerance and the along-track cross-track bound
    truth = drive(det, (0.0, 8.0), 0.0, 1.0, 0.0, 60.0)
    st = det.status(60.0)
    assert st.done and st.reason == END_GATE
    x_done = next(x for t, x, _ in truth if t >= st.t_done)
    assert x_done >= 50.0  # only once it really was beyond the end


def test_end_gate_has_a_half_width() -> None:
    det = CompletionDetector()
    det.reset(STRAIGHT, 3.0, attempt=False)
    drive(det, (0.0, 12.0), 0.0, 1.0, 0.0, 60.0)  # 12 m off: outside the 10 m half-width
    assert not det.status(60.0).done


def test_end_gate_needs_the_approach_along_the_path() -> None:
    # a hairpin: the start lies beyond the end gate's line, 8 m from the end along it
    hairpin = np.array([[0.0, -5.0], [0.0, 30.0], [-8.0, 30.0], [-8.0, 0.0]])
    det = CompletionDetector()
    det.reset(hairpin, 3.0, attempt=True)
    park(det, 0.0, -5.0, 30)
    assert not det.status(29.0).done
    # drive it: up, across, down to the end
    t = 30.0
    drive(det, (0.0, -5.0), math.pi / 2, 1.0, t, t + 35.0)
    drive(det, (0.0, 30.0), math.pi, 1.0, t + 35.0, t + 43.0)
    drive(det, (-8.0, 30.0), -math.pi / 2, 1.0, t + 43.0, t + 75.0)
    st = det.status(t + 75.0)
    assert st.done and st.progress_m > 35.0 + 8.0 + 25.0


def test_along_track_fires_short_of_the_end_with_bounded_cross_track() -> None:
    det = CompletionDetector()
    det.reset(STRAIGHT, 3.0, attempt=True)
    # 2 m short (along-track within the tolerance), 4 m to the side: 4.5 m from the end
    park(det, 48.0, -4.0, 20)
    st = det.status(19.0)
    assert st.done and st.reason == ALONG_TRACK
    assert st.cross_track_m == pytest.approx(-4.0)  # right of the path is negative


def test_along_track_cross_track_bound() -> None:
    det = CompletionDetector()
    det.reset(STRAIGHT, 3.0, attempt=True)
    park(det, 48.0, -7.0, 20)  # 7 m > cross_track_max_m
    assert not det.status(19.0).done


def test_one_spike_does_not_complete() -> None:
    # even with a one-fix "filter", confirmation stops a single fix at the end point
    for p in (CompletionParams(), CompletionParams(min_fixes=1, window_s=0.5)):
        det = CompletionDetector(p)
        det.reset(STRAIGHT, 3.0, attempt=True)
        t = park(det, 40.0, 0.0, 10)
        det.on_fix(t + 1, 50.0, 0.0, 0.7)  # one fix exactly at the end, low HDOP
        park(det, 40.0, 0.0, 10, t0=t + 2)
        assert not det.status(t + 12).done


def test_one_point_path_is_within_tolerance_only() -> None:
    det = CompletionDetector()
    det.reset(np.array([[10.0, 10.0]]), 2.0, attempt=False)
    park(det, 13.0, 10.0, 10)
    st = det.status(9.0)
    assert not st.done and st.distance_to_end_m == pytest.approx(3.0)
    park(det, 11.0, 10.5, 10, t0=10.0)
    st = det.status(19.0)
    assert st.done and st.reason == WITHIN_TOLERANCE


def test_reset_clears_completion_but_keeps_the_history() -> None:
    det = CompletionDetector()
    det.reset(STRAIGHT, 3.0, attempt=False)
    park(det, 50.0, 0.0, 10)
    assert det.status(9.0).done
    det.reset(np.array([[50.0, 0.0], [50.0, 40.0]]), 3.0, attempt=False)
    st = det.status(9.0)
    assert not st.done and st.position == pytest.approx((50.0, 0.0))  # known at once


# -- outage, dead reckoning -------------------------------------------------------------


def test_dead_reckoning_follows_odometry_north_and_is_bounded() -> None:
    p = CompletionParams()
    det = CompletionDetector(p)
    north = np.array([[0.0, 0.0], [0.0, 100.0]])
    det.reset(north, 3.0, attempt=False)
    yaw = math.pi / 2  # ENU: north is +90 deg counter-clockwise from east
    drive(det, (0.0, 0.0), yaw, 1.0, 0.0, 10.0)  # fixes to y = 10
    truth = drive(det, (0.0, 10.0), yaw, 1.0, 10.0, 40.0, fixes=False)
    for t, x, y in truth:
        st = det.status(t)
        if t - 10.0 > p.fix_max_age_s and y - 10.0 < p.dr_max_distance_m - 0.2:
            assert st.dead_reckoning and st.position == pytest.approx((x, y), abs=1e-6)
            assert st.dr_distance_m == pytest.approx(y - 10.0, abs=1e-6)
        if y - 10.0 > p.dr_max_distance_m + 0.2:
            assert not st.dead_reckoning and st.position is None
            assert math.isnan(st.progress_m)


def test_dead_reckoning_needs_odometry() -> None:
    p = CompletionParams()
    det = CompletionDetector(p)
    det.reset(STRAIGHT, 3.0, attempt=False)
    drive(det, (0.0, 0.0), 0.0, 1.0, 0.0, 10.0)
    t = 10.0 + p.fix_max_age_s + 0.5  # fixes and odometry both gone
    st = det.status(t)
    assert not st.dead_reckoning and st.position is None
    # odometry comes back after a gap: the motion in the gap is unknown
    det.on_odom(t, 1.0, 0.0)
    assert det.status(t + 0.1).position is None


def run_outage_at_end(attempt: bool, outage_from_x: float) -> tuple[Completion, list, float]:
    """Drive east along STRAIGHT at 1 m/s, fixes lost from ``outage_from_x`` for 30 s,
    through the end to x = 56 where the boat stops; fixes return afterwards."""
    det = CompletionDetector()
    det.reset(STRAIGHT, 3.0, attempt=attempt)
    t_out = outage_from_x
    truth = drive(det, (0.0, 0.0), 0.0, 1.0, 0.0, t_out)
    truth += drive(det, (t_out, 0.0), 0.0, 1.0, t_out, 56.0, fixes=False)
    t_back = t_out + 30.0
    truth += drive(det, (56.0, 0.0), 0.0, 0.0, 56.0, t_back, fixes=False)
    truth += drive(det, (56.0, 0.0), 0.0, 0.0, t_back, t_back + 20.0)
    return det.status(t_back + 20.0), truth, t_back


def test_move_may_complete_on_dead_reckoning() -> None:
    st, truth, t_back = run_outage_at_end(attempt=False, outage_from_x=42.0)
    assert st.done and st.done_on_dead_reckoning and st.t_done < t_back
    x_done = next(x for t, x, _ in truth if t >= st.t_done)
    assert abs(x_done - 50.0) <= 3.0  # it really was within the tolerance then


def test_attempt_never_completes_on_dead_reckoning() -> None:
    st, truth, t_back = run_outage_at_end(attempt=True, outage_from_x=42.0)
    assert st.done and not st.done_on_dead_reckoning
    assert st.t_done > t_back  # only once fixes returned


def test_move_does_not_complete_beyond_the_dead_reckoning_bound() -> None:
    p = CompletionParams()
    start = 50.0 - p.dr_max_distance_m - 3.0 - 2.0  # the bound runs out before the end
    st, truth, t_back = run_outage_at_end(attempt=False, outage_from_x=start)
    assert st.done and not st.done_on_dead_reckoning and st.t_done > t_back


# -- the seeded simulation harness ------------------------------------------------------

TOL = 3.0
SPEED = 0.8
SIGMA = 3.0  # GPS noise per axis (m) at HDOP 1, scaled by the fix's HDOP
DT = 0.1  # odometry period (s)
N_RUNS = 200
STOP_SHORT_M = 10.0
EARLY_M = STOP_SHORT_M - TOL
"""A boat still driving may be declared done a little before it reaches the end (the
filter's error is a couple of metres), but never where a stopped boat must not be: farther
than the stop-short distance less the tolerance."""


@dataclass
class Run:
    done: bool
    t_done: float | None
    s_done: float | None  # the boat's true progress at the completion
    length: float
    on_dr: bool
    attempt: bool


def random_path(rng: np.random.Generator) -> np.ndarray:
    """1-3 segments, 25-45 m in all, turns of up to 60 deg, densified to <= 2 m."""
    n = int(rng.integers(1, 4))
    lengths = rng.dirichlet(np.ones(n)) * rng.uniform(25.0, 45.0)
    head = rng.uniform(-math.pi, math.pi) + np.concatenate(
        [[0.0], np.cumsum(rng.uniform(-math.pi / 3, math.pi / 3, n - 1))]
    )
    pts = [np.zeros(2)]
    for length, h in zip(lengths, head, strict=True):
        k = int(math.ceil(length / 2.0))
        step = np.array([math.cos(h), math.sin(h)]) * length / k
        pts += [pts[-1] + step * (i + 1) for i in range(k)]
    return np.array(pts)


def along(path: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points at arc lengths ``s`` on ``path``, the last segment extended past the end."""
    seg = np.diff(path, axis=0)
    ls = np.hypot(*seg.T)
    s0 = np.concatenate([[0.0], np.cumsum(ls)])[:-1]
    k = np.clip(np.searchsorted(s0, s, side="right") - 1, 0, len(ls) - 1)
    a = s - s0[k]
    return path[k] + seg[k] * (a / ls[k])[:, None]


def simulate(seed: int, reach: bool) -> Run:
    """One run: the boat drives the path at 0.8 m/s and stops 5 m beyond its end
    (``reach``) or 10 m short of it, with sideways wander of up to 1 m; odometry at 10 Hz
    (speed noise 0.02 m/s, yaw noise 0.02 rad), fixes at 1-5 Hz with HDOP 0.7-1.5 and
    noise SIGMA x HDOP per axis; in half the runs the fixes are lost from 3-15 m before the
    end for 10-40 s. Attempt or move by seed. The same seed gives the same path, noise and
    outage in both cases."""
    rng = np.random.default_rng(seed)
    path = random_path(rng)
    length = float(np.hypot(*np.diff(path, axis=0).T).sum())
    attempt = bool(rng.random() < 0.5)
    rate = rng.uniform(1.0, 5.0)
    outage = rng.random() < 0.5
    t_out0 = (length - rng.uniform(3.0, 15.0)) / SPEED
    t_out1 = t_out0 + rng.uniform(10.0, 40.0)
    wander_a, wander_p = rng.uniform(0.0, 1.0), rng.uniform(20.0, 40.0)
    t_end = max((length + 5.0) / SPEED + 5.0, t_out1 if outage else 0.0) + 30.0
    n = int(t_end / DT) + 1
    t = np.arange(n) * DT
    # truth: speed profile to the stop point (decelerating at 0.3 m/s^2), then wander
    stop = length + 5.0 if reach else length - STOP_SHORT_M
    s = np.zeros(n)
    for k in range(1, n):
        v = min(SPEED, math.sqrt(2 * 0.3 * max(stop - s[k - 1], 0.0)) + 0.02)
        s[k] = min(s[k - 1] + v * DT, stop)
    xy = along(path, s)
    seg = np.gradient(xy, axis=0)
    nrm = np.stack([-seg[:, 1], seg[:, 0]], axis=1)
    nrm /= np.maximum(np.hypot(*nrm.T), 1e-12)[:, None]
    wander = wander_a * np.sin(2 * math.pi * t / wander_p) * np.minimum(s / 5.0, 1.0)
    xy = xy + nrm * wander[:, None]
    d = np.diff(xy, axis=0, prepend=xy[:1])
    speed = np.hypot(*d.T) / DT + rng.normal(0.0, 0.02, n)
    yaw = np.arctan2(d[:, 1], d[:, 0])
    for k in range(1, n):  # hold the heading while stopped
        if np.hypot(*d[k]) < 1e-6:
            yaw[k] = yaw[k - 1]
    yaw = yaw + rng.normal(0.0, 0.02, n)
    # fixes
    ft = np.arange(0.0, t_end, 1.0 / rate)
    ft = ft + rng.uniform(0.0, 0.05, len(ft))  # receiver and transport jitter
    hd = rng.uniform(0.7, 1.5, len(ft))
    fxy = np.stack([np.interp(ft, t, xy[:, 0]), np.interp(ft, t, xy[:, 1])], axis=1)
    fxy += rng.normal(0.0, 1.0, fxy.shape) * (SIGMA * hd)[:, None]
    if outage:
        keep = (ft < t_out0) | (ft > t_out1)
        ft, hd, fxy = ft[keep], hd[keep], fxy[keep]

    det = CompletionDetector()
    det.reset(path, TOL, attempt=attempt)
    j = 0
    nf = len(ft)
    tl, sp, yw, fl = t.tolist(), speed.tolist(), yaw.tolist(), ft.tolist()
    fx, fy, hl = fxy[:, 0].tolist(), fxy[:, 1].tolist(), hd.tolist()
    for k in range(n):
        while j < nf and fl[j] <= tl[k]:
            det.on_fix(fl[j], fx[j], fy[j], hl[j])
            j += 1
        det.on_odom(tl[k], sp[k], yw[k])
        if k % 5 == 0:
            det.status(tl[k])
    st = det.status(t_end)
    s_done = float(np.interp(st.t_done, t, s)) if st.done else None
    return Run(st.done, st.t_done, s_done, length, st.done_on_dead_reckoning, attempt)


def test_harness_no_missed_and_no_false_completion() -> None:
    missed, false, early, attempt_on_dr = [], [], [], []
    for seed in range(N_RUNS):
        r = simulate(seed, reach=True)
        if r.attempt and r.on_dr:
            attempt_on_dr.append(seed)
        if not r.done:
            missed.append(seed)
        elif r.s_done is not None and r.s_done < r.length - EARLY_M:
            early.append((seed, r.length - r.s_done))  # completed far from the end
        r = simulate(seed, reach=False)
        if r.done:
            false.append((seed, r.length - r.s_done))
    assert not missed, f"missed completions (seeds): {missed}"
    assert not false, f"false completions (seed, m short): {false}"
    assert not early, f"early completions (seed, m short): {early}"
    assert not attempt_on_dr, f"attempts completed on dead reckoning (seeds): {attempt_on_dr}"


def test_harness_exercises_outages_attempts_and_dead_reckoning() -> None:
    # the harness is not vacuous: some reach runs complete on dead reckoning (moves)
    runs = [simulate(seed, reach=True) for seed in range(40)]
    assert any(r.on_dr for r in runs) and not all(r.on_dr for r in runs)
    assert any(r.attempt for r in runs) and not all(r.attempt for r in runs)
