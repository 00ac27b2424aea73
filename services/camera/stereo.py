"""Stereo depth from a rectified pair: OpenCV semi-global matching, checked and refined.

Source: Hirschmüller, "Stereo Processing by Semiglobal Matching and Mutual Information",
IEEE TPAMI 30(2), 2008 (OpenCV's ``StereoSGBM``, here in its 3-way mode); the sub-pixel
refinement is a 1-D Lucas-Kanade step (Lucas and Kanade, "An Iterative Image Registration
Technique with an Application to Stereo Vision", IJCAI 1981).

Input: a rectified pair (BGR or grey uint8, same size; rows of the two images see the
same epipolar line), the rectified focal length ``fx`` (px) and the baseline ``B`` (m).
Output: depth ``Z = fx B / d`` (m, float32, aligned to the left image) with NaN where no
depth is known. The steps (:class:`StereoMatcher`):

1. **SGBM** on the grey images: ``num_disparities`` (32, so depth from ~0.85 m for the
   Heron's 224 px x 0.12 m) at ``block_size`` 5 with the usual smoothness penalties
   ``P1 = 8 b^2``, ``P2 = 32 b^2``; the uniqueness ratio (10 %) refuses ambiguous minima.
2. **Left-right consistency**: SGBM's own check (``disp12MaxDiff`` = 1 px): a pixel
   whose disparity does not match the right image's (computed from the same cost volume)
   within 1 px is invalid - occlusions and mismatches on texture-less water.
   Both images are padded on the left by ``num_disparities`` replicated columns for the
   match (SGBM gives no disparity where the search range leaves the image) and the
   padding cropped off after it.
3. **Speckle filtering**: SGBM's (``speckleWindowSize`` 100 px, ``speckleRange`` 2 px):
   connected blobs of similar disparity smaller than 100 px are invalid.
4. **Sub-pixel refinement**: SGBM's parabola fit locks disparities towards integers (the
   shore at 10-25 m lies at 1-2.7 px for the Heron: a 0.3 px lock is a 10-30 % depth
   error). ``refine_iters`` (3) Lucas-Kanade steps over a ``refine_window`` (9 px) box
   minimise the grey-level difference between the left image and the right one shifted
   by the disparity: ``delta = sum(g (R_d - L)) / sum(g^2)``, ``g`` the right image's
   horizontal gradient at the shift, each step clamped to 0.5 px; a pixel that moves
   more than ``max_refine_px`` (1 px) from SGBM's answer, or whose window has no
   gradient, keeps no depth. Measured on rendered shore frames (`bench/camera.py`):
   median |relative error| 5 % refined against 10 % raw, bias ~0 against -2 %.
   **The horizon band** is matched a second time, finer: the far shore's waterline
   (where perception reads its depth) lies within a few pixels of the horizon row
   (``cy`` for the level camera: the waterline of a shore ``Z`` away is ``fy h / Z``
   rows below it, 11 px at 10 m for the Heron), at 1-3 px of disparity where whole
   pixels are coarse. Rows ``horizon +- band_px`` (32, plus ``block_size`` + 4 rows of
   context each side) are stretched ``upsample`` (2) times horizontally (bicubic),
   matched with ``num_disparities`` at the stretched size (depth from ``k fx B / n``),
   refined, and brought back to the image's columns (the mean of each column pair);
   the band's pixels take the fine answer where it exists, the whole-image one
   elsewhere. For 15 % more time than one pass it halves the shore-placement error of
   the sensing chain (``tests/integration/test_sensing_stack.py``: p90 distance of the
   mapped shore to the true one 3.0 m against 4.7 m).
5. Depth beyond ``max_depth_m`` (35 m, as the simulator's camera) or at a disparity under
   ``min_disparity_px`` is NaN.

Everything is vectorised (OpenCV calls over the whole image); ``sgbm_ms_p50`` in
``bench/camera.py`` measures it at 640 x 360 on one core.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass
class StereoConfig:
    """Semi-global matching and refinement settings (the camera config's ``[stereo]``);
    pixels unless named otherwise."""

    num_disparities: int = 32
    """Disparity search range (px; a multiple of 16): depth from ``fx B / n`` metres."""
    block_size: int = 5
    """Matched block side (px, odd)."""
    uniqueness_ratio: int = 10
    """The best cost must beat the second best by this (%)."""
    disp12_max_diff: int = 1
    """Left-right consistency tolerance (px); < 0 switches the check off."""
    speckle_window: int = 100
    """Blobs of consistent disparity smaller than this (px) are invalid; 0 = off."""
    speckle_range: int = 2
    """Disparity variation (px) within one blob."""
    refine_iters: int = 3
    """Lucas-Kanade sub-pixel steps; 0 = SGBM's own sub-pixel estimate."""
    refine_window: int = 9
    """Side (px, odd) of the refinement's box."""
    max_refine_px: float = 1.0
    """A refined disparity this far from SGBM's is dropped."""
    upsample: int = 2
    """The horizon band is matched stretched this many times horizontally (1 = no
    second pass)."""
    band_px: int = 32
    """Half-height (rows) of the band about the horizon matched finely; 0 = none."""
    min_disparity_px: float = 0.3
    """Smaller disparities (px) are no depth."""
    max_depth_m: float = 35.0
    """Depth beyond this (m) is NaN."""

    def __post_init__(self) -> None:
        if self.num_disparities < 16 or self.num_disparities % 16:
            raise ValueError(
                f"num_disparities must be a positive multiple of 16, got {self.num_disparities}"
            )
        for name in ("block_size", "refine_window"):
            v = getattr(self, name)
            if v < 1 or v % 2 == 0:
                raise ValueError(f"{name} must be odd and >= 1, got {v}")
        if self.upsample not in (1, 2, 3, 4) or self.band_px < 0:
            raise ValueError(f"upsample must be 1..4 and band_px >= 0, got "
                             f"{self.upsample}, {self.band_px}")  # fmt: skip
        if self.refine_iters < 0 or self.speckle_window < 0 or self.uniqueness_ratio < 0:
            raise ValueError("refine_iters, speckle_window and uniqueness_ratio must be >= 0")
        if not (self.max_depth_m > 0 and self.min_disparity_px > 0 and self.max_refine_px > 0):
            raise ValueError("max_depth_m, min_disparity_px and max_refine_px must be > 0")


def _grey(img: np.ndarray) -> np.ndarray:
    if img.dtype != np.uint8 or img.ndim not in (2, 3):
        raise ValueError(f"expected a uint8 grey or BGR image, got {img.dtype} {img.shape}")
    return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img


class StereoMatcher:
    """Depth of rectified pairs (module docstring); one per camera (it keeps its grids)."""

    def __init__(self, fx: float, baseline_m: float, cfg: StereoConfig | None = None) -> None:
        if not (fx > 0 and baseline_m > 0):
            raise ValueError(f"fx ({fx}) and baseline_m ({baseline_m}) must be > 0")
        self.cfg = cfg or StereoConfig()
        self.fx, self.baseline_m = float(fx), float(baseline_m)
        b = self.cfg.block_size
        self.sgbm = cv2.StereoSGBM_create(
            minDisparity=0,
            numDisparities=self.cfg.num_disparities,
            blockSize=b,
            P1=8 * b * b,
            P2=32 * b * b,
            disp12MaxDiff=self.cfg.disp12_max_diff,
            uniquenessRatio=self.cfg.uniqueness_ratio,
            speckleWindowSize=self.cfg.speckle_window,
            speckleRange=self.cfg.speckle_range,
            preFilterCap=31,
            mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY,
        )
        self._grid: tuple[np.ndarray, np.ndarray] | None = None

    def _pixel_grid(self, h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
        if self._grid is None or self._grid[0].shape != (h, w):
            xs, ys = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
            self._grid = (xs, ys)
        return self._grid

    def sgbm_disparity(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """SGBM's disparity (px, float32) with the consistency check and the speckle
        filter applied; NaN where invalid. ``left``, ``right``: uint8 grey or BGR."""
        gl, gr = _grey(left), _grey(right)
        if gl.shape != gr.shape:
            raise ValueError(f"left {gl.shape} and right {gr.shape} differ in size")
        # SGBM leaves the left num_disparities columns without depth (no full search range
        # there): pad both images on the left, match, crop the padding off again.
        pad = self.cfg.num_disparities
        gl = cv2.copyMakeBorder(gl, 0, 0, pad, 0, cv2.BORDER_REPLICATE)
        gr = cv2.copyMakeBorder(gr, 0, 0, pad, 0, cv2.BORDER_REPLICATE)
        raw = self.sgbm.compute(gl, gr)[:, pad:]  # int16, 1/16 px; invalid < 0
        d = raw.astype(np.float32) * np.float32(1.0 / 16.0)
        d[raw <= 0] = np.nan
        return d

    def refine(self, left: np.ndarray, right: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Lucas-Kanade sub-pixel refinement of disparity ``d`` (px, NaN = none; module
        docstring step 4); NaN where the refinement is not trusted."""
        c = self.cfg
        if c.refine_iters == 0:
            return d
        gl = _grey(left).astype(np.float32)
        gr = _grey(right).astype(np.float32)
        xs, ys = self._pixel_grid(*gl.shape)
        gx = cv2.Sobel(gr, cv2.CV_32F, 1, 0, ksize=3) * np.float32(1.0 / 8.0)
        valid = np.isfinite(d)
        d0 = np.where(valid, d, 0.0).astype(np.float32)
        out = d0.copy()
        win = (c.refine_window, c.refine_window)
        den = np.ones_like(out)
        for _ in range(c.refine_iters):
            mx = xs - out
            rs = cv2.remap(gr, mx, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            g = cv2.remap(gx, mx, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            num = cv2.boxFilter(g * (rs - gl), -1, win, normalize=False)
            den = cv2.boxFilter(g * g, -1, win, normalize=False)
            out += np.clip(num / np.maximum(den, 1e-3), -0.5, 0.5)
        ok = valid & (np.abs(out - d0) <= c.max_refine_px) & (den > 1e-3)
        return np.where(ok, out, np.nan).astype(np.float32)

    def disparity(
        self, left: np.ndarray, right: np.ndarray, horizon_row: float | None = None
    ) -> np.ndarray:
        """Checked, filtered and refined disparity (px at the images' size, float32, NaN =
        none); the band about ``horizon_row`` (default: the middle row) matched finely
        (module docstring)."""
        d = self.refine(left, right, self.sgbm_disparity(left, right))
        k, band = self.cfg.upsample, self.cfg.band_px
        if k == 1 or band == 0:
            return d
        h, w = d.shape
        centre = h / 2.0 if horizon_row is None else float(horizon_row)
        ctx = self.cfg.block_size + 4
        r0, r1 = int(max(0, centre - band)), int(min(h, centre + band + 1))
        s0, s1 = max(0, r0 - ctx), min(h, r1 + ctx)
        if r1 <= r0:
            return d
        lu, ru = (
            cv2.resize(im[s0:s1], (k * w, s1 - s0), interpolation=cv2.INTER_CUBIC)
            for im in (left, right)
        )
        fine = self.refine(lu, ru, self.sgbm_disparity(lu, ru))
        fine = fine.reshape(s1 - s0, w, k).mean(axis=2) / k  # NaN if any of the k is
        fine = fine[r0 - s0 : r1 - s0]
        # Nearer than the fine search reaches (a rock in the band): the coarse answer.
        reach = (self.cfg.num_disparities - self.cfg.block_size) / k
        coarse = d[r0:r1]
        use = np.isfinite(fine) & ~(coarse > reach)
        d[r0:r1] = np.where(use, fine, coarse)
        return d

    def depth(
        self, left: np.ndarray, right: np.ndarray, horizon_row: float | None = None
    ) -> np.ndarray:
        """Depth (m, float32, H x W aligned to ``left``, NaN = none) of a rectified pair;
        ``horizon_row``: the rectified image's horizon (``cy`` for a level camera)."""
        return self.to_depth(self.disparity(left, right, horizon_row))

    def to_depth(self, d: np.ndarray) -> np.ndarray:
        """Depth (m, float32) of disparity ``d`` (px); NaN where none or out of range."""
        c = self.cfg
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.float32(self.fx * self.baseline_m) / d
        z[~(d >= c.min_disparity_px) | ~(z <= c.max_depth_m)] = np.nan
        return z.astype(np.float32)
