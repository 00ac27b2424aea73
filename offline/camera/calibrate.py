"""Stereo calibration from checkerboard pairs (``asv camera calibrate``'s algorithm).

Input: stereo pairs of one size (BGR or grey uint8) that show a planar checkerboard of
``cols`` x ``rows`` *inner* corners and ``square_m`` metre squares. Per pair, the corners
are found in each image (``cv2.findChessboardCorners``, then ``cv2.cornerSubPix`` with a
window scaled to the squares' size in pixels); a pair counts when both eyes see the whole
board. Each eye is calibrated alone (``cv2.calibrateCamera``, the 5-coefficient
k1 k2 p1 p2 k3 model) on every image in which that eye found the board, then
``cv2.stereoCalibrateExtended`` refines both cameras and the pose between them jointly on
the pairs (``CALIB_USE_INTRINSIC_GUESS``; measured on rendered pairs of the Heron's rig,
it recovers fx and the baseline a few times more accurately than fixing the per-eye
intrinsics, ``CALIB_FIX_INTRINSIC``: tests/offline/camera/test_calibrate.py prints the
figures). The result is a :class:`services.camera.calibration.StereoCalibration` whose
``rms_px`` is the stereo RMS reprojection error (px), with per-pair statistics.

Fewer than ``min_pairs`` usable pairs (default 10) is refused with a
:class:`~services.camera.calibration.CalibrationError` that says how many were found out
of how many. Units: pixels, metres.

Source: Z. Zhang, "A flexible new technique for camera calibration", IEEE TPAMI 22(11),
2000 (what ``calibrateCamera`` implements); OpenCV calib3d documentation
(``findChessboardCorners``, ``cornerSubPix``, ``calibrateCamera``, ``stereoCalibrate``).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np

from services.camera.calibration import CalibrationError, StereoCalibration

DEFAULT_MIN_PAIRS = 10
_FIND_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
_CALIB_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 200, 1e-10)


@dataclass(frozen=True)
class Board:
    """A checkerboard: ``cols`` x ``rows`` inner corners, ``square_m`` metre squares. A
    square grid (cols == rows) is refused: its corners' order is ambiguous by 90 degrees
    and the two eyes could number them differently."""

    cols: int
    rows: int
    square_m: float

    def __post_init__(self) -> None:
        if self.cols < 3 or self.rows < 3:
            raise ValueError(f"board {self.cols}x{self.rows}: needs at least 3x3 inner corners")
        if self.cols == self.rows:
            raise ValueError(
                f"board {self.cols}x{self.rows}: a square grid of corners is ambiguous; "
                "use one with different counts (e.g. 9x6)"
            )
        if not (self.square_m > 0 and np.isfinite(self.square_m)):
            raise ValueError(f"square size must be > 0 m, got {self.square_m}")

    @property
    def pattern(self) -> tuple[int, int]:
        """OpenCV's patternSize (cols, rows)."""
        return (self.cols, self.rows)

    def object_points(self) -> np.ndarray:
        """The corners in the board's frame (N x 3 float32, metres, z = 0), row by row, in
        the order ``findChessboardCorners`` returns them."""
        ys, xs = np.mgrid[0 : self.rows, 0 : self.cols]
        pts = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1) * self.square_m
        return pts.astype(np.float32)


@dataclass(frozen=True)
class PairStats:
    """One input pair: whether each eye found the board, and (when the pair was used) its
    RMS reprojection error (px) per eye after the stereo calibration."""

    name: str
    found_left: bool
    found_right: bool
    error_left_px: float | None = None
    error_right_px: float | None = None

    @property
    def used(self) -> bool:
        return self.found_left and self.found_right


@dataclass(frozen=True)
class CalibrationResult:
    calibration: StereoCalibration
    pairs: list[PairStats]
    rms_left_px: float
    """RMS reprojection error (px) of the left eye's own calibration."""
    rms_right_px: float

    @property
    def used(self) -> int:
        return sum(p.used for p in self.pairs)

    @property
    def total(self) -> int:
        return len(self.pairs)


def _grey(img: np.ndarray) -> np.ndarray:
    if img.ndim == 2:
        return img
    if img.ndim == 3 and img.shape[2] == 1:
        return img[:, :, 0]
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.ndim == 3 and img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY)
    raise ValueError(f"not an image: shape {img.shape}")


def _detect(grey: np.ndarray, board: Board) -> np.ndarray | None:
    """Coarse corners (N x 1 x 2 float32, px) or None: on the image, then (the board is
    often small in a wide-angle 640 x 360 frame, where the detector misses it) on the
    image upsampled 2x, its corners mapped back (pixel centres: x = (x2 + 0.5) / 2 - 0.5)."""
    found, corners = cv2.findChessboardCorners(grey, board.pattern, flags=_FIND_FLAGS)
    if found and corners is not None and len(corners) == board.cols * board.rows:
        return np.asarray(corners, dtype=np.float32).reshape(-1, 1, 2)
    if max(grey.shape) > 2000:
        return None
    big = cv2.resize(grey, None, fx=2, fy=2, interpolation=cv2.INTER_LINEAR)
    found, corners = cv2.findChessboardCorners(big, board.pattern, flags=_FIND_FLAGS)
    if found and corners is not None and len(corners) == board.cols * board.rows:
        c = np.asarray(corners, dtype=np.float32).reshape(-1, 1, 2)
        return (c + np.float32(0.5)) / np.float32(2.0) - np.float32(0.5)
    return None


def find_corners(image: np.ndarray, board: Board) -> np.ndarray | None:
    """The board's inner corners in ``image`` (N x 1 x 2 float32, px, refined to sub-pixel
    precision by ``cornerSubPix``), or None if the whole board is not found."""
    grey = _grey(image)
    if grey.dtype != np.uint8:
        raise ValueError(f"images must be 8-bit, got {grey.dtype}")
    corners = _detect(grey, board)
    if corners is None:
        return None
    # The refinement window: 45 % of the smallest corner spacing each side (a fixed
    # 11 x 11 window reaches the next corners of a small board: 1 px RMS error on rendered
    # boards instead of 0.07 px), 2..10 px.
    grid = corners.reshape(board.rows, board.cols, 2)
    spacing = min(
        float(np.linalg.norm(np.diff(grid, axis=1), axis=2).min()),
        float(np.linalg.norm(np.diff(grid, axis=0), axis=2).min()),
    )
    half = int(np.clip(round(0.45 * spacing), 2, 10))
    refined = cv2.cornerSubPix(grey, corners, (half, half), (-1, -1), _SUBPIX_CRITERIA)
    return np.asarray(refined, dtype=np.float32).reshape(-1, 1, 2)


def _same_order(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """``right``'s corners numbered as ``left``'s: findChessboardCorners may start from
    the opposite end in the other eye (a 180 degree turn of the numbering)."""
    dl = left[-1, 0] - left[0, 0]
    dr = right[-1, 0] - right[0, 0]
    return right[::-1].copy() if float(dl @ dr) < 0 else right


def calibrate(
    pairs: Iterable[tuple[str, np.ndarray, np.ndarray]],
    board: Board,
    min_pairs: int = DEFAULT_MIN_PAIRS,
    intrinsic_guess: bool = True,
    source: str = "",
) -> CalibrationResult:
    """Calibrate a stereo pair from ``(name, left, right)`` image pairs (module docstring).

    ``intrinsic_guess`` False fixes each eye's own intrinsics in the stereo step
    (``CALIB_FIX_INTRINSIC``) instead of refining them. CalibrationError when fewer than
    ``min_pairs`` pairs show the board to both eyes, or the images differ in size."""
    obj = board.object_points()
    size: tuple[int, int] | None = None
    stats: list[PairStats] = []
    left_views: list[np.ndarray] = []
    right_views: list[np.ndarray] = []
    stereo: list[tuple[int, np.ndarray, np.ndarray]] = []  # (stats index, left, right)
    for name, left, right in pairs:
        for eye, img in (("left", left), ("right", right)):
            s = (img.shape[1], img.shape[0])
            if size is None:
                size = s
            elif s != size:
                raise CalibrationError(
                    f"{name}: the {eye} image is {s[0]}x{s[1]}, the first pair's are "
                    f"{size[0]}x{size[1]} (one calibration is for one image size)"
                )
        cl, cr = find_corners(left, board), find_corners(right, board)
        if cl is not None:
            left_views.append(cl)
        if cr is not None:
            right_views.append(cr)
        if cl is not None and cr is not None:
            stereo.append((len(stats), cl, _same_order(cl, cr)))
        stats.append(PairStats(name, cl is not None, cr is not None))
    if len(stereo) < max(min_pairs, 1) or size is None:
        raise CalibrationError(
            f"the {board.cols}x{board.rows} board was found in both images of "
            f"{len(stereo)} of {len(stats)} pairs; at least {min_pairs} are needed"
        )
    try:
        rms_l, k1, d1, _, _ = cv2.calibrateCamera(
            [obj] * len(left_views), left_views, size, None, None, criteria=_CALIB_CRITERIA
        )
        rms_r, k2, d2, _, _ = cv2.calibrateCamera(
            [obj] * len(right_views), right_views, size, None, None, criteria=_CALIB_CRITERIA
        )
        flags = cv2.CALIB_USE_INTRINSIC_GUESS if intrinsic_guess else cv2.CALIB_FIX_INTRINSIC
        out = cv2.stereoCalibrateExtended(
            [obj] * len(stereo),
            [s[1] for s in stereo],
            [s[2] for s in stereo],
            k1,
            d1,
            k2,
            d2,
            size,
            np.eye(3),
            np.zeros((3, 1)),
            flags=flags,
            criteria=_CALIB_CRITERIA,
        )
    except cv2.error as e:
        reason = str(e).strip().splitlines()[-1]
        raise CalibrationError(f"OpenCV could not calibrate from these pairs: {reason}") from None
    rms, k1, d1, k2, d2, rot, t = out[:7]
    per_view = np.asarray(out[11], dtype=np.float64).reshape(-1, 2)
    for (i, _, _), (el, er) in zip(stereo, per_view, strict=True):
        p = stats[i]
        stats[i] = PairStats(p.name, True, True, float(el), float(er))
    n = len(stereo)
    cal = StereoCalibration(
        width=size[0],
        height=size[1],
        K1=k1,
        D1=d1,
        K2=k2,
        D2=d2,
        R=rot,
        T=np.asarray(t).reshape(3),
        source=source
        or f"checkerboard calibration, {n} pairs, {board.cols}x{board.rows} x {board.square_m} m",
        rms_px=float(rms),
    )
    return CalibrationResult(cal, stats, float(rms_l), float(rms_r))
