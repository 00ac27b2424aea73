"""Exact renders of a checkerboard seen by a known stereo rig (for the calibration tests).

Every output pixel is ``ss`` x ``ss`` sub-samples; each sub-sample's ray (the pixel
through the inverse lens distortion, ``cv2.undistortPoints``) is intersected with the
board's plane (the inverse of the plane-to-image homography ``[r1 r2 t]``) and the checker
colour is evaluated analytically there; the sub-samples are averaged (box-filter
anti-aliasing), then a little sensor noise is added. So the image is the pinhole model
plus the rig's distortion, with no texture resampling in between: what a calibration must
recover is exactly the rig below.

Board frame: x along the ``cols`` inner corners, y along the ``rows``, z away from the
camera; corner (i, j) at (i, j, 0) * square; the squares extend one square past the outer
corners and a white margin of one more square surrounds them (findChessboardCorners needs
a quiet zone).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np


@dataclass(frozen=True, eq=False)
class Rig:
    """A stereo rig: per-eye size (px), K/D per eye, X_right = R X_left + T (m)."""

    width: int
    height: int
    K1: np.ndarray
    D1: np.ndarray
    K2: np.ndarray
    D2: np.ndarray
    R: np.ndarray
    T: np.ndarray
    _rays: dict = field(default_factory=dict, init=False, repr=False)

    @classmethod
    def heron(cls, distortion: bool = True) -> Rig:
        """The Heron's camera (640 x 360, hfov 110 deg: fx = 224.07 px, baseline 0.12 m) with,
        by default, a little barrel distortion, a slightly different right eye and a
        small rotation between the eyes."""
        f = 320.0 / math.tan(math.radians(55.0))
        k1 = np.array([[f, 0, 319.5], [0, f, 179.5], [0, 0, 1.0]])
        k2 = np.array([[f * 1.004, 0, 322.0], [0, f * 1.004, 177.8], [0, 0, 1.0]])
        if distortion:
            d1 = np.array([-0.06, 0.012, 0.0005, -0.0003, 0.0])
            d2 = np.array([-0.055, 0.010, -0.0004, 0.0002, 0.0])
        else:
            d1 = d2 = np.zeros(5)
        rot, _ = cv2.Rodrigues(np.array([0.004, -0.006, 0.003]))
        return cls(640, 360, k1, d1, k2, d2, rot, np.array([-0.12, 0.0008, -0.0005]))

    @property
    def fx(self) -> float:
        return float(self.K1[0, 0])

    @property
    def baseline_m(self) -> float:
        return float(np.linalg.norm(self.T))

    def eye(self, right: bool) -> tuple[np.ndarray, np.ndarray]:
        return (self.K2, self.D2) if right else (self.K1, self.D1)

    def rays(self, right: bool, ss: int) -> np.ndarray:
        """Undistorted normalised ray (x, y) of every sub-sample: (H*ss, W*ss, 2) float32."""
        key = (right, ss)
        if key not in self._rays:
            k, d = self.eye(right)
            off = (np.arange(ss) + 0.5) / ss - 0.5
            u = (np.arange(self.width)[:, None] + off[None, :]).ravel()
            v = (np.arange(self.height)[:, None] + off[None, :]).ravel()
            uu, vv = np.meshgrid(u, v)
            pts = np.stack([uu.ravel(), vv.ravel()], axis=1).reshape(-1, 1, 2)
            crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
            if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4
                und = cv2.undistortPointsIter(pts, k, d, None, None, crit)
            else:  # OpenCV 5: undistortPoints takes the criteria
                und = cv2.undistortPoints(pts, k, d, R=None, P=None, criteria=crit)
            self._rays[key] = und.reshape(uu.shape[0], uu.shape[1], 2).astype(np.float32)
        return self._rays[key]


@dataclass(frozen=True)
class BoardSpec:
    cols: int = 9
    rows: int = 6
    square_m: float = 0.1

    def outline(self) -> np.ndarray:
        """The board's outer corners, margin included (4 x 3, board frame, m)."""
        s = self.square_m
        x0, y0, x1, y1 = -2 * s, -2 * s, (self.cols + 1) * s, (self.rows + 1) * s
        return np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]], float)

    def centre(self) -> np.ndarray:
        return np.array([(self.cols - 1) / 2, (self.rows - 1) / 2, 0.0]) * self.square_m


def right_pose(rig: Rig, rvec: np.ndarray, tvec: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The board's pose in the right camera from its pose in the left one."""
    rb, _ = cv2.Rodrigues(rvec)
    r2 = rig.R @ rb
    t2 = rig.R @ np.asarray(tvec, float).reshape(3) + rig.T
    return cv2.Rodrigues(r2)[0].reshape(3), t2


def _visible(rig: Rig, board: BoardSpec, rvec, tvec, margin: float) -> bool:
    for right in (False, True):
        rv, tv = right_pose(rig, rvec, tvec) if right else (rvec, tvec)
        rb, _ = cv2.Rodrigues(rv)
        pts = board.outline() @ rb.T + tv
        if (pts[:, 2] < 0.3).any():
            return False
        k, d = rig.eye(right)
        px, _ = cv2.projectPoints(board.outline(), rv, tv, k, d)
        px = px.reshape(-1, 2)
        if (px[:, 0] < margin).any() or (px[:, 0] > rig.width - 1 - margin).any():
            return False
        if (px[:, 1] < margin).any() or (px[:, 1] > rig.height - 1 - margin).any():
            return False
    return True


def random_poses(
    rig: Rig,
    board: BoardSpec,
    n: int,
    seed: int = 0,
    distance_m: tuple[float, float] = (0.9, 2.5),
    tilt_deg: float = 35.0,
    margin_px: float = 4.0,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` board poses (rvec, tvec in the left camera) whose whole board (margin
    included) is in both images: centre 1-3 m away anywhere in the view, tilted up to
    ``tilt_deg`` about x and y and turned up to 30 deg about the optical axis."""
    rng = np.random.default_rng(seed)
    k_inv = np.linalg.inv(rig.K1)
    out: list[tuple[np.ndarray, np.ndarray]] = []
    tries = 0
    while len(out) < n:
        tries += 1
        if tries > 200 * n:
            raise RuntimeError("no visible board poses: widen the ranges")
        z = rng.uniform(*distance_m)
        u = rng.uniform(0.12, 0.88) * rig.width
        v = rng.uniform(0.15, 0.85) * rig.height
        ray = k_inv @ np.array([u, v, 1.0])
        centre = ray / np.linalg.norm(ray) * z
        ang = np.radians([rng.uniform(-tilt_deg, tilt_deg), rng.uniform(-tilt_deg, tilt_deg), 0])
        ang[2] = math.radians(rng.uniform(-30, 30))
        rb = (
            cv2.Rodrigues(np.array([ang[0], 0, 0]))[0]
            @ cv2.Rodrigues(np.array([0, ang[1], 0]))[0]
            @ cv2.Rodrigues(np.array([0, 0, ang[2]]))[0]
        )
        tvec = centre - rb @ board.centre()
        rvec = cv2.Rodrigues(rb)[0].reshape(3)
        if _visible(rig, board, rvec, tvec, margin_px):
            out.append((rvec, tvec))
    return out


def render(
    rig: Rig,
    board: BoardSpec,
    rvec: np.ndarray,
    tvec: np.ndarray,
    right: bool = False,
    ss: int = 4,
    noise: float = 1.0,
    seed: int = 0,
) -> np.ndarray:
    """The grey uint8 image (H x W) of ``board`` at pose (rvec, tvec) in the *left* camera,
    seen by the left or right eye (module docstring)."""
    rv, tv = right_pose(rig, rvec, tvec) if right else (rvec, np.asarray(tvec, float))
    rb, _ = cv2.Rodrigues(np.asarray(rv, float))
    h = np.column_stack([rb[:, 0], rb[:, 1], np.asarray(tv, float).reshape(3)])
    hi = np.linalg.inv(h).astype(np.float32)
    r = rig.rays(right, ss)
    x, y = r[..., 0], r[..., 1]
    a = hi[0, 0] * x + hi[0, 1] * y + hi[0, 2]
    b = hi[1, 0] * x + hi[1, 1] * y + hi[1, 2]
    c = hi[2, 0] * x + hi[2, 1] * y + hi[2, 2]
    front = c > 1e-6  # the plane point is in front of the camera (depth 1 / c > 0)
    c = np.where(front, c, np.float32(1.0))
    bx, by = a / c / np.float32(board.square_m), b / c / np.float32(board.square_m)
    # Squares: -1 <= bx < cols, -1 <= by < rows (corner (i, j) at integer (i, j)); the
    # margin one square further out is white; beyond it, a grey background.
    ix, iy = np.floor(bx), np.floor(by)
    squares = front & (ix >= -1) & (ix < board.cols) & (iy >= -1) & (iy < board.rows)
    on_board = front & (bx >= -2) & (bx < board.cols + 1) & (by >= -2) & (by < board.rows + 1)
    black = squares & (((ix + iy).astype(np.int64) & 1) == 0)
    img = np.full(bx.shape, 110.0, np.float32)
    img[on_board] = 215.0
    img[black] = 35.0
    hh, ww = rig.height, rig.width
    img = img.reshape(hh, ss, ww, ss).mean(axis=(1, 3))
    if noise > 0:
        rng = np.random.default_rng(seed + (7919 if right else 0))
        img = img + rng.normal(0.0, noise, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def render_pairs(
    rig: Rig, board: BoardSpec, n: int, seed: int = 0, ss: int = 4
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` (left, right) grey pairs of random visible poses (:func:`random_poses`)."""
    poses = random_poses(rig, board, n, seed)
    return [
        (
            render(rig, board, rv, tv, right=False, ss=ss, seed=seed * 1000 + i),
            render(rig, board, rv, tv, right=True, ss=ss, seed=seed * 1000 + i),
        )
        for i, (rv, tv) in enumerate(poses)
    ]
