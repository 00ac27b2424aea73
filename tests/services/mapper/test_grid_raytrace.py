"""Rolling grid, ray tracing and fusion primitives, against hand-computed cells."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from services.mapper.fusion import DilationConfig, dilation_radius_m, disk, encode, fuse
from services.mapper.grid import RollingGrid
from services.mapper.poses import PoseBuffer
from services.mapper.raytrace import apply_scan, hit_cells, ray_cells


def test_grid_size_and_snapped_origin() -> None:
    g = RollingGrid(0.5, 40.0)
    assert g.n == 80 and g.layers.shape == (2, 80, 80)
    g.recenter(10.3, -4.9)
    # floor(10.3 / 0.5) = 20, floor(-9.8) = -10; boat cell 40 → origin cells -20, -50.
    assert g.origin == (-10.0, -25.0)
    row, col = g.cell_of(np.array([10.3]), np.array([-4.9]))
    assert (row[0], col[0]) == (40, 40)
    with pytest.raises(ValueError):
        RollingGrid(0.3, 40.0)


def test_shift_keeps_cells_that_stay_inside_exactly() -> None:
    g = RollingGrid(0.5, 40.0)
    rng = np.random.default_rng(3)
    g.layers[:] = rng.normal(size=g.layers.shape).astype(np.float32)
    before = g.layers.copy()
    ix0, iy0 = g.ix0, g.iy0
    # Boat moves 1.6 m east and 0.9 m south: from cell (40, 40) of the old window.
    g.recenter(1.6, -0.9)
    dcol, drow = g.ix0 - ix0, g.iy0 - iy0
    assert (dcol, drow) == (math.floor(1.6 / 0.5), math.floor(-0.9 / 0.5))  # (3, -2)
    assert g.origin == ((ix0 + 3) * 0.5, (iy0 - 2) * 0.5)
    # Every global cell present in both windows keeps its exact value.
    n = g.n
    kept = 0
    for r in range(n):
        for c in range(n):
            gr, gc = r + g.iy0, c + g.ix0  # global cell of new (r, c)
            orow, ocol = gr - iy0, gc - ix0
            if 0 <= orow < n and 0 <= ocol < n:
                assert np.array_equal(g.layers[:, r, c], before[:, orow, ocol])
                kept += 1
            else:
                assert not g.layers[:, r, c].any()  # entered: unknown
    assert kept == (n - 3) * (n - 2)
    g.shift(200, 0)
    assert not g.layers.any()


def test_ray_cells_axis_aligned_and_diagonal() -> None:
    n, res, ox, oy = 20, 1.0, 0.0, 0.0
    # Along row 5 from x = 2.5 to x = 9.5: cells 2..9 (samples up to x = 9.25 < 9.5).
    idx = np.unique(ray_cells((2.5, 5.5), np.array([[9.5, 5.5]]), ox, oy, res, n, 0.25))
    assert idx.tolist() == [5 * n + c for c in range(2, 10)]
    # Diagonal from (0.5, 0.5) to (6.5, 6.5): the diagonal cells (and possibly corner
    # neighbours), never a cell farther than one from the diagonal.
    idx = np.unique(ray_cells((0.5, 0.5), np.array([[6.5, 6.5]]), ox, oy, res, n, 0.25))
    rows, cols = idx // n, idx % n
    assert {(k, k) for k in range(7)} <= set(zip(rows.tolist(), cols.tolist(), strict=True))
    assert np.all(np.abs(rows - cols) <= 1)
    # Clipped at the grid edge; a ray from outside enters it.
    idx = ray_cells((10.5, 10.5), np.array([[60.5, 10.5]]), ox, oy, res, n, 0.25)
    assert np.unique(idx % n).tolist() == list(range(10, 20))
    idx = ray_cells((-5.5, 3.5), np.array([[2.5, 3.5]]), ox, oy, res, n, 0.25)
    assert np.unique(idx).tolist() == [3 * n + 0, 3 * n + 1, 3 * n + 2]


def test_ray_cells_dedupe_keeps_nearly_all_cells() -> None:
    b = np.linspace(-0.96, 0.96, 640)
    r = 12 + 6 * np.sin(5 * b)
    ends = np.column_stack((r * np.cos(b), r * np.sin(b)))
    full = set(np.unique(ray_cells((0, 0), ends, -20, -20, 0.5, 80, 0.25, dedupe=False)))
    dd = set(np.unique(ray_cells((0, 0), ends, -20, -20, 0.5, 80, 0.25, dedupe=True)))
    assert dd <= full and len(dd) >= 0.95 * len(full)


def test_hit_cells_halo_and_apply_scan() -> None:
    n = 10
    idx = hit_cells(np.array([[3.2, 4.7], [0.1, 0.1]]), 0.0, 0.0, 1.0, n, halo=1)
    cells = {(int(i) // n, int(i) % n) for i in idx}
    block = {(4 + dr, 3 + dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1)}
    corner = {(0, 0), (0, 1), (1, 0), (1, 1)}  # clipped to the grid
    assert cells == block | corner
    layer = np.zeros((n, n), np.float32)
    free = np.array([0, 1, 2, 2, 2, 55])
    occ = np.array([2, 7])
    assert apply_scan(layer, free, occ, 0.85, -0.4, -2.0, 3.5) == (3, 2)
    flat = layer.ravel()
    assert flat[0] == flat[1] == flat[55] == np.float32(-0.4)  # once per scan
    assert flat[2] == flat[7] == np.float32(0.85)  # occupied wins
    for _ in range(10):
        apply_scan(layer, free, occ, 0.85, -0.4, -2.0, 3.5)
    assert flat[0] == -2.0 and flat[7] == 3.5


def test_encode_contract_values() -> None:
    v = encode(np.array([-50.0, 0.0, 50.0, math.log(0.65 / 0.35)], np.float32))
    assert v.dtype == np.uint8
    assert v[:3].tolist() == [0, 128, 255]
    assert v[3] == round(128 + 127 * 0.3)
    assert np.all(np.diff(encode(np.linspace(-8, 8, 200))) >= 0)


def test_fuse_matches_scipy_median_and_grey_dilation() -> None:
    rng = np.random.default_rng(5)
    layers = rng.normal(0, 2, (2, 80, 80)).astype(np.float32)
    prob = encode(layers.sum(axis=0))
    for size in (3, 5):
        med = ndimage.median_filter(prob, size=size, mode="nearest")
        assert np.array_equal(fuse(layers, size, 256, 0), med)
        occ = med >= 200
        grown = ndimage.grey_dilation(np.where(occ, med, 0).astype(np.uint8), footprint=disk(2))
        assert np.array_equal(fuse(layers, size, 200, 2), np.maximum(med, grown))


def test_dilation_radius_formula() -> None:
    c = DilationConfig()  # r = min(2, 0.5 + 1.0 max(0, 2 - d))
    assert dilation_radius_m(None, c) == 0.5
    assert dilation_radius_m(5.0, c) == 0.5
    assert dilation_radius_m(1.5, c) == pytest.approx(1.0)
    assert dilation_radius_m(1.0, c) == pytest.approx(1.5)
    assert dilation_radius_m(0.2, c) == 2.0
    assert disk(1).sum() == 5 and disk(2).sum() == 13


def test_pose_buffer_interpolates_and_refuses_outside() -> None:
    b = PoseBuffer(horizon_s=3.0, max_extrapolation_s=0.25)
    b.add(10.0, 0.0, 0.0, 3.0)
    b.add(11.0, 2.0, -4.0, -3.0, v=1.0, omega=0.2)  # yaw crosses ±pi
    p = b.at(10.5)
    assert (p.x, p.y) == pytest.approx((1.0, -2.0))
    assert abs(math.remainder(p.yaw - math.pi, 2 * math.pi)) < 1e-9  # the short way round
    q = b.at(11.2)  # extrapolated 0.2 s along yaw -3 (+omega)
    yaw_mid = -3.0 + 0.5 * 0.2 * 0.2
    assert (q.x, q.y) == pytest.approx(
        (2.0 + 0.2 * math.cos(yaw_mid), -4.0 + 0.2 * math.sin(yaw_mid))
    )
    assert b.at(11.3) is None and b.at(9.0) is None
    b.add(15.0, 0, 0, 0)
    assert len(b) == 1  # horizon 3 s
