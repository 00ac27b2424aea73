"""Waterline projection: flat-water ray geometry, depth when valid, frames and range."""

from __future__ import annotations

import numpy as np
import pytest

from services.perception.projection import (
    CameraExtrinsics,
    ProjectionConfig,
    far_to_free,
    project,
    project_cfg,
)
from services.perception.waterline import FREE, HIT, INVALID

H, W = 360, 640
FX = FY = 224.0
CX, CY = 319.5, 179.5
K = (FX, FY, CX, CY)
CAM_H, CAM_F = 0.5, 0.2


def test_ray_matches_flat_water_geometry() -> None:
    rows = np.linspace(185, 359, W)
    state = np.full(W, HIT, np.uint8)
    pts = project(rows, state, None, K, CAM_H, CAM_F, max_range_m=1e9)
    cols = np.arange(W)
    r = rows - 0.5  # the water edge: the top edge of the waterline pixel
    Z = FY * CAM_H / (r - CY)
    np.testing.assert_allclose(pts[:, 0], Z + CAM_F, rtol=1e-5)
    np.testing.assert_allclose(pts[:, 1], -(cols - CX) * Z / FX, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(pts[:, 2], 0.0, atol=1e-5)  # on the water plane
    assert pts.dtype == np.float32


def test_without_row_offset_the_formula_is_exactly_fy_h_over_dr() -> None:
    rows = np.full(W, 200.0)
    pts = project(rows, np.zeros(W, np.uint8), None, K, 0.7, 0.3, row_offset_px=0.0)
    assert pts[0, 0] == pytest.approx(FY * 0.7 / (200 - CY) + 0.3, rel=1e-6)
    left = pts[0, 1]  # column 0 is left of the optical axis: +y (FLU)
    assert left > 0 and left == pytest.approx((CX - 0) * (pts[0, 0] - 0.3) / FX, rel=1e-5)


def test_valid_depth_is_used_and_nan_depth_falls_back_to_the_ray() -> None:
    rows = np.full(W, 230.0)
    state = np.full(W, HIT, np.uint8)
    depth = np.full((H, W), np.nan, np.float32)
    depth[224:231, :320] = 6.0  # shore just above the waterline, left half: depth 6 m
    used = np.zeros(W, bool)
    pts = project(rows, state, depth, K, CAM_H, CAM_F, used_depth=used)
    assert used[:318].all() and not used[323:].any()
    np.testing.assert_allclose(pts[:318, 0], 6.0 + CAM_F, rtol=1e-6)
    z_ray = FY * CAM_H / (230 - 0.5 - CY)
    np.testing.assert_allclose(pts[323:, 0], z_ray + CAM_F, rtol=1e-5)
    # The point's height follows from the depth: z = h - (r' - cy) Z / fy.
    np.testing.assert_allclose(pts[:318, 2], CAM_H - (229.5 - CY) * 6.0 / FY, rtol=1e-5)


def test_depth_window_median_is_robust_to_holes_and_outliers() -> None:
    rows = np.full(W, 230.0)
    state = np.full(W, HIT, np.uint8)
    depth = np.full((H, W), np.nan, np.float16)
    depth[226:231, :] = 8.0
    depth[228, ::3] = np.nan  # holes
    depth[227, ::4] = 30.0  # a few stray far matches
    depth[229, ::5] = 0.0  # zeros are no depth
    pts = project(rows, state, depth, K, CAM_H, CAM_F)
    np.testing.assert_allclose(pts[5:-5, 0], 8.0 + CAM_F, rtol=1e-3)


def test_too_few_valid_depth_values_use_the_ray() -> None:
    rows = np.full(W, 230.0)
    depth = np.full((H, W), np.nan, np.float32)
    depth[230, ::5] = 6.0  # at most one valid value per 5-column window
    used = np.zeros(W, bool)
    project(rows, np.zeros(W, np.uint8), depth, K, CAM_H, CAM_F, min_valid=3, used_depth=used)
    assert not used.any()


def test_not_hit_and_far_columns_are_nan() -> None:
    rows = np.full(W, 250.0)
    rows[:10] = 180.0  # at the horizon (the edge is above cy): no intersection
    rows[10:20] = 183.0  # ~37 m: beyond 35 m
    state = np.full(W, HIT, np.uint8)
    state[20:30], state[30:40] = FREE, INVALID
    pts = project(rows, state, None, K, CAM_H, CAM_F, max_range_m=35.0)
    assert np.isnan(pts[:40]).all() and np.isfinite(pts[40:]).all()
    st = far_to_free(state, pts)
    assert (st[:30] == FREE).all() and (st[30:40] == INVALID).all() and (st[40:] == HIT).all()


def test_offsets_come_from_the_config() -> None:
    rows = np.full(W, 250.0)
    state = np.zeros(W, np.uint8)
    cam = CameraExtrinsics(height_m=1.0, forward_m=-0.5, lateral_m=0.3)
    cfg = ProjectionConfig(max_range_m=100.0, row_offset_px=0.0)
    pts = project_cfg(rows, state, None, K, cam, cfg)
    Z = FY * 1.0 / (250 - CY)
    c = 100
    assert pts[c, 0] == pytest.approx(Z - 0.5, rel=1e-6)
    assert pts[c, 1] == pytest.approx(0.3 - (c - CX) * Z / FX, rel=1e-5)
    assert pts[c, 2] == pytest.approx(0.0, abs=1e-5)
