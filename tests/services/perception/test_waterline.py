"""Waterline extraction (the s = 5 rule), RANSAC spatial filter and per-column Kalman filter."""

from __future__ import annotations

import numpy as np
import pytest

from common.messages import Waterline
from services.perception.waterline import (
    FREE,
    HIT,
    INVALID,
    WaterlineConfig,
    WaterlineFilter,
    WaterlineKalman,
    extract,
    ransac_filter,
)

H, W = 360, 640


def mask_below(line: np.ndarray) -> np.ndarray:
    """Water at rows >= line[c] in every column c."""
    return np.arange(H)[:, None] >= np.asarray(line)[None, :]


def test_states_match_the_message_constants() -> None:
    assert (HIT, FREE, INVALID) == (Waterline.HIT, Waterline.FREE, Waterline.INVALID)


def test_straight_line() -> None:
    rows, state = extract(mask_below(np.full(W, 200)))
    assert (state == HIT).all()
    assert (rows == 200).all()


def test_sloped_line() -> None:
    line = np.round(150 + 0.1 * np.arange(W)).astype(int)
    rows, state = extract(mask_below(line))
    assert (state == HIT).all()
    np.testing.assert_array_equal(rows, line)


def test_holes_in_the_water_and_blobs_above_the_line_are_ignored() -> None:
    m = mask_below(np.full(W, 200))
    m[250:254, 100:200] = False  # a 4-row hole (< s): stepped over
    m[230:231, :] = False  # a one-row line of foam across the image
    m[205:209, 300:310] = False  # a small island just below the line
    m[150:160, 400:450] = True  # water blob above the line (a reflection)
    m[190:195, 500:520] = True  # blob just 5 px above the line: the run is exactly s = 5
    rows, state = extract(m, s=5)
    assert (state == HIT).all()
    assert (rows == 200).all()


def test_a_run_of_s_non_water_pixels_ends_the_scan() -> None:
    m = mask_below(np.full(W, 200))
    m[250:255, 10] = False  # exactly 5 non-water rows: the waterline is the pixel below
    m[250:254, 11] = False  # 4 rows: stepped over
    rows, state = extract(m, s=5)
    assert rows[10] == 255 and rows[11] == 200 and state[10] == HIT
    rows3, _ = extract(m, s=3)
    assert rows3[11] == 254  # with s = 3 the 4-row hole ends the water


def test_free_and_invalid_columns() -> None:
    m = mask_below(np.full(W, 200))
    m[:, 0:30] = True  # water to the top
    m[0:3, 20:30] = False  # water reaches row 3: the non-water cap is shorter than s
    m[:, 600:] = True
    m[350:, 600:] = False  # the bottom is not water (the bow, a close obstacle)
    rows, state = extract(m)
    assert (state[0:30] == FREE).all() and np.isnan(rows[0:30]).all()
    assert (state[600:] == INVALID).all() and np.isnan(rows[600:]).all()
    assert (state[30:600] == HIT).all() and (rows[30:600] == 200).all()


def test_all_land_is_invalid() -> None:
    _, state = extract(np.zeros((H, W), bool))
    assert (state == INVALID).all()


def smooth_line(rng: np.random.Generator) -> np.ndarray:
    c = np.arange(W)
    return 200 + 20 * np.sin(c / 120.0) + rng.normal(0, 0.5, W)


def test_ransac_flags_spikes_and_leaves_the_rest() -> None:
    rng = np.random.default_rng(1)
    line = smooth_line(rng)
    spikes = rng.choice(W, 30, replace=False)
    rows = line.copy()
    rows[spikes] += rng.choice([-1, 1], 30) * rng.uniform(30, 120, 30)
    valid = np.ones(W, bool)
    inlier, model = ransac_filter(rows, valid, 32, 100, 10.0, np.random.default_rng(0))
    assert not inlier[spikes].any()
    rest = np.setdiff1d(np.arange(W), spikes)
    assert inlier[rest].all()
    assert np.abs(model[spikes] - line[spikes]).max() < 10.0


def test_ransac_ignores_invalid_columns_and_small_inputs() -> None:
    rows = np.full(W, 200.0)
    valid = np.zeros(W, bool)
    inl, model = ransac_filter(rows, valid, 32, 50, 10.0)
    assert not inl.any() and np.isnan(model).all()
    valid[:10] = True
    inl, model = ransac_filter(rows, valid, 32, 50, 10.0)
    assert inl[:10].all() and not inl[10:].any() and (model == 200).all()


@pytest.mark.parametrize("replace", [False, True])
def test_filter_marks_or_replaces_outliers(replace: bool) -> None:
    rng = np.random.default_rng(2)
    line = np.round(smooth_line(rng)).astype(int)
    m = mask_below(line)
    for c in (100, 101, 350, 500):
        m[line[c] : line[c] + 60, c] = False  # a spike: the column's water ends 60 px lower
    cfg = WaterlineConfig(kalman=False, ransac_replace=replace)
    rows, state = WaterlineFilter(cfg).update(m)
    spikes = [100, 101, 350, 500]
    others = np.setdiff1d(np.arange(W), spikes)
    assert (rows[others] == line[others]).all() and (state[others] == HIT).all()
    if replace:
        assert (state[spikes] == HIT).all() and np.abs(rows[spikes] - line[spikes]).max() < 5
    else:
        assert (state[spikes] == INVALID).all() and np.isnan(rows[spikes]).all()


def test_kalman_gate_rejects_a_one_frame_jump() -> None:
    kf = WaterlineKalman(W, q=4.0, r=4.0, gate=3.84, n_reset=3)
    hit = np.full(W, HIT, np.uint8)
    for _ in range(5):
        rows, state = kf.update(np.full(W, 200.0), hit)
    z = np.full(W, 200.0)
    z[10:20] = 240.0  # one frame of a 40 px jump
    rows, state = kf.update(z, hit)
    assert kf.rejected[10:20].all() and not kf.rejected[20:].any()
    assert np.abs(rows[10:20] - 200).max() < 1.0 and (state == HIT).all()
    rows, _ = kf.update(np.full(W, 200.0), hit)  # back to normal: accepted
    assert not kf.rejected.any() and np.abs(rows - 200).max() < 1.0


def test_kalman_follows_a_persistent_step_after_n_reset_frames() -> None:
    n_reset = 3
    kf = WaterlineKalman(W, q=4.0, r=4.0, gate=3.84, n_reset=n_reset)
    hit = np.full(W, HIT, np.uint8)
    for _ in range(5):
        kf.update(np.full(W, 200.0), hit)
    outs = [kf.update(np.full(W, 260.0), hit)[0] for _ in range(n_reset)]
    assert all(np.abs(o - 200).max() < 1.0 for o in outs[:-1])  # still rejected
    assert (outs[-1] == 260.0).all() and kf.reinit.all()
    rows, _ = kf.update(np.full(W, 261.0), hit)  # tracking the new level
    assert not kf.rejected.any() and np.abs(rows - 260.5).max() < 1.0


def test_kalman_smooths_noise_and_passes_free_and_invalid() -> None:
    rng = np.random.default_rng(3)
    kf = WaterlineKalman(W, q=0.5, r=4.0)
    hit = np.full(W, HIT, np.uint8)
    errs = []
    for _ in range(30):
        rows, _ = kf.update(200 + rng.normal(0, 2.0, W), hit)
        errs.append(rows - 200)
    assert np.std(errs[-10:]) < 1.5  # below the measurement noise (2 px)
    st = hit.copy()
    st[:5], st[5:10] = FREE, INVALID
    z = np.full(W, 200.0)
    z[:10] = np.nan
    rows, state = kf.update(z, st)
    assert (state[:5] == FREE).all() and (state[5:10] == INVALID).all()
    assert np.isnan(rows[:10]).all() and (state[10:] == HIT).all()


def test_kalman_forgets_a_track_after_max_coast_frames() -> None:
    kf = WaterlineKalman(4, max_coast=2)
    hit = np.full(4, HIT, np.uint8)
    kf.update(np.full(4, 200.0), hit)
    for _ in range(3):
        kf.update(np.full(4, np.nan), np.full(4, FREE, np.uint8))
    rows, _ = kf.update(np.full(4, 300.0), hit)  # a new track, not a gated jump
    assert (rows == 300).all() and not kf.rejected.any()
