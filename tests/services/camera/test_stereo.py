"""services.camera.stereo: SGBM depth, its checks and the sub-pixel refinement.

Synthetic pairs with a known disparity (a textured plane shifted by a fraction of a
pixel, a foreground block occluding it) and rendered shore frames whose exact depth the
renderer knows (its stereo-noise model switched off)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy import ndimage

from services.camera.stereo import StereoConfig, StereoMatcher

FX, B = 224.0, 0.12


def texture(h: int, w: int, seed: int = 0) -> np.ndarray:
    """Band-limited random texture, uint8 grey (blurred noise: sub-pixel shifts of it are
    well defined)."""
    rng = np.random.default_rng(seed)
    t = ndimage.gaussian_filter(rng.standard_normal((h, w)), 1.2)
    t = (t - t.min()) / (t.max() - t.min())
    return (40 + 180 * t).astype(np.uint8)


def shifted(img: np.ndarray, d: np.ndarray | float) -> np.ndarray:
    """The right image of a left image at disparity ``d`` (px): R(x) = L(x + d)."""
    h, w = img.shape
    xs, ys = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    mx = (xs + np.asarray(d, np.float32)).astype(np.float32)
    return cv2.remap(img, mx, ys, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)


@pytest.mark.parametrize("true_d", [1.3, 2.37, 7.62])
def test_a_fronto_parallel_plane_at_a_fractional_disparity(true_d: float) -> None:
    left = texture(200, 320)
    right = shifted(left, true_d)
    m = StereoMatcher(FX, B)
    inner = (slice(20, -20), slice(40, -40))
    raw = m.sgbm_disparity(left, right)[inner]
    ref = m.disparity(left, right)[inner]
    assert np.isfinite(ref).mean() > 0.95
    err_raw = np.nanmedian(np.abs(raw - true_d))
    err_ref = np.nanmedian(np.abs(ref - true_d))
    print(f"d={true_d}: SGBM median |error| {err_raw:.3f} px, refined {err_ref:.3f} px")
    # SGBM's parabola locks to integers (~0.2 px); the refinement's residual is the
    # bilinear interpolation's (~0.05 px).
    assert err_ref < 0.08 and err_ref < 0.5 * err_raw
    z = m.to_depth(ref)
    assert abs(np.nanmedian(z) - FX * B / true_d) / (FX * B / true_d) < 0.08 / true_d


def test_the_left_right_check_drops_the_occluded_strip() -> None:
    # Background at 4 px, a foreground block at 20 px: the 16 columns left of the block
    # in the left image are seen by the left camera only.
    h, w = 200, 320
    bg, fg = texture(h, w, 1), texture(h, w, 2)
    d = np.full((h, w), 4.0, np.float32)
    x0, x1 = 150, 230
    left = bg.copy()
    left[60:140, x0:x1] = fg[60:140, x0:x1]
    d[60:140, x0:x1] = 20.0
    # The right image: each scene point moves left by its disparity, the nearer wins.
    right = shifted(bg, 4.0)
    xs = np.arange(x0, x1)
    right[60:140, xs - 20] = fg[60:140, xs]
    m = StereoMatcher(FX, B)
    out = m.disparity(left, right)
    occluded = out[70:130, x0 - 14 : x0 - 2]
    visible_bg = out[70:130, 60:120]
    visible_fg = out[70:130, x0 + 10 : x1 - 10]
    print(
        f"valid: occluded {np.isfinite(occluded).mean():.2f}, background "
        f"{np.isfinite(visible_bg).mean():.2f}, block {np.isfinite(visible_fg).mean():.2f}"
    )
    assert np.isfinite(visible_bg).mean() > 0.9 and np.isfinite(visible_fg).mean() > 0.9
    assert np.nanmedian(np.abs(visible_fg - 20.0)) < 0.1
    # Occluded pixels are refused.
    assert np.isfinite(occluded).mean() < 0.05


def test_texture_less_areas_have_no_depth() -> None:
    left = np.full((120, 200), 128, np.uint8)
    m = StereoMatcher(FX, B)
    assert np.isfinite(m.depth(left, left.copy())).mean() < 0.01


def test_depth_beyond_the_range_is_nan() -> None:
    left = texture(150, 240, 3)
    m = StereoMatcher(FX, B, StereoConfig(max_depth_m=10.0))  # fx B / 2 px = 13.4 m
    assert np.isfinite(m.depth(left, shifted(left, 2.0))[20:-20, 40:-40]).mean() < 0.05
    assert np.isfinite(m.depth(left, shifted(left, 4.0))[20:-20, 40:-40]).mean() > 0.9


@pytest.mark.parametrize(
    "kw",
    [{"num_disparities": 40}, {"block_size": 4}, {"refine_window": 0}, {"max_depth_m": 0}],
)
def test_bad_settings_are_refused(kw: dict) -> None:
    with pytest.raises(ValueError):
        StereoConfig(**kw)


def test_mismatched_pair_is_refused() -> None:
    with pytest.raises(ValueError, match="differ"):
        StereoMatcher(FX, B).depth(texture(100, 200), texture(100, 210))


def test_rendered_shore_depth_within_ten_percent_at_10_to_25_m() -> None:
    # The figure on the renderer's own frames (noise-free reference depth).
    from sim.camera import CameraConfig, StereoCamera, poses_near_shore
    from sim.scenario import load_scenario
    from sim.world import build_world

    world = build_world(load_scenario(None))
    cam = StereoCamera(world, CameraConfig(disparity_sigma_px=0.0))
    m = StereoMatcher(cam.cfg.fx, cam.cfg.baseline_m)
    rel, rel_raw = [], []
    for pose in poses_near_shore(world, 8, 5):
        f = cam.render(*pose)
        shore = ~f.water & (f.depth >= 10) & (f.depth <= 25)
        raw = m.to_depth(m.sgbm_disparity(f.left, f.right))
        z = m.depth(f.left, f.right)
        ok = shore & np.isfinite(z) & np.isfinite(raw)
        rel.append(z[ok] / f.depth[ok] - 1)
        rel_raw.append(raw[ok] / f.depth[ok] - 1)
    r, r0 = np.concatenate(rel), np.concatenate(rel_raw)
    print(
        f"{r.size} shore pixels at 10-25 m: median |rel error| refined {np.median(np.abs(r)):.3f}"
        f" (SGBM alone {np.median(np.abs(r0)):.3f}), median error {np.median(r):+.3f}"
    )
    assert r.size > 20_000
    assert np.median(np.abs(r)) <= 0.10 and abs(np.median(r)) <= 0.03
    assert np.median(np.abs(r)) < np.median(np.abs(r0))  # the refinement earns its place
