"""Stereo calibration of the forward camera: read, scale, save, and rectify with it.

A :class:`StereoCalibration` is what a stereo pair's calibration says: per-eye image size
(pixels), the two camera matrices ``K1``, ``K2`` (pixels) and distortion vectors ``D1``,
``D2`` (OpenCV's ``k1 k2 p1 p2 [k3 ...]``), and the right camera's pose relative to the
left one, ``R`` and ``T`` (metres), in OpenCV's ``stereoCalibrate`` convention: a point
``X1`` in left-camera coordinates is ``X2 = R X1 + T`` in the right camera's. Optical
frames are x right, y down, z forward (DESIGN "Frames"), so the right camera 0.12 m to
starboard of the left one has ``T = (-0.12, 0, 0)``; a calibration whose ``T`` does not
point mainly along -x (left and right swapped, or a vertical rig) is refused.

Where one comes from (:func:`load`, by suffix):

- ``.yaml`` / ``.yml`` / ``.xml``: an OpenCV ``FileStorage`` file with nodes
  ``image_width``, ``image_height``, ``K1``, ``D1``, ``K2``, ``D2``, ``R``, ``T`` (metres)
  and optionally ``rms_px`` -- what ``asv camera calibrate`` writes (:func:`save_yaml`).
- ``.conf``: the Stereolabs ZED factory file ``SN<serial>.conf`` (INI). One section per eye
  and resolution, ``[LEFT_CAM_<RES>]`` / ``[RIGHT_CAM_<RES>]`` with ``fx fy cx cy`` (pixels)
  and ``k1 k2 p1 p2 k3`` (``p1 p2 k3`` are absent from older files: 0), and ``[STEREO]``
  with ``Baseline`` (mm, positive: the right eye to the right), ``TY``, ``TZ`` (mm; a
  per-resolution ``TY_<RES>`` / ``TZ_<RES>`` wins; absent = 0) and the rotation as a
  Rodrigues vector (radians) split into ``RX_<RES>``, ``CV_<RES>``, ``RZ_<RES>`` (the
  components about x, y and z). ``<RES>`` is ``2K`` (2208 x 1242 per eye), ``FHD``
  (1920 x 1080), ``HD`` (1280 x 720) or ``VGA`` (672 x 376): the resolutions are sensor
  modes (crops and binnings) with their own intrinsics, so the section for the capture
  size is picked, never scaled from another. The conversion to OpenCV is the one of
  Stereolabs' ``zed-opencv-native`` and RTAB-Map's ZED Open Capture driver:
  ``R = Rodrigues((RX, CV, RZ))`` and ``T = -(Baseline, TY, TZ) / 1000``.

:meth:`StereoCalibration.rectifier` turns a calibration into a :class:`Rectifier`
(``cv2.stereoRectify`` with ``CALIB_ZERO_DISPARITY``, ``cv2.initUndistortRectifyMap``
with fixed-point ``CV_16SC2`` maps, ``cv2.remap`` bilinear): after it both images are
pinhole, undistorted, row-aligned, with the same ``fx fy cx cy``, and the right camera
``baseline_m`` along +x -- what the ``camera/*`` messages carry and what SGBM needs. The
ideal calibration of a vehicle description (:meth:`StereoCalibration.ideal`: the
simulator's pinhole, no distortion, parallel cameras) rectifies to an identity at its
own size, so the simulator's frames pass unchanged.

Errors: :class:`CalibrationError` (a ``ValueError``) naming the file and the key.

Source: OpenCV calib3d documentation, ``stereoCalibrate``, ``stereoRectify``,
``initUndistortRectifyMap`` (docs.opencv.org/4.x/d9/d0c/group__calib3d.html); Bouguet's
rectification (J.-Y. Bouguet, Camera Calibration Toolbox for Matlab); Stereolabs, "Camera
Calibration" (stereolabs.com/docs/video/camera-calibration) and the ``SN<serial>.conf``
files from calib.stereolabs.com, read as in github.com/stereolabs/zed-opencv-native and
github.com/introlab/rtabmap (CameraStereoZedOC).
"""

from __future__ import annotations

import configparser
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from common.fileio import atomic_target
from common.messages import intrinsics_of

if TYPE_CHECKING:
    from common.vehicle import Camera

YAML_SUFFIXES = (".yaml", ".yml")
STORAGE_SUFFIXES = (*YAML_SUFFIXES, ".xml")
ZED_SUFFIX = ".conf"

ZED_RESOLUTIONS: dict[str, tuple[int, int]] = {
    "2K": (2208, 1242),
    "FHD": (1920, 1080),
    "HD": (1280, 720),
    "VGA": (672, 376),
}
"""ZED sensor modes: section suffix -> per-eye (width, height) in pixels."""

DIST_LENGTHS = (4, 5, 8, 12, 14)
"""Distortion vector lengths OpenCV accepts."""

_REQUIRED_NODES = ("image_width", "image_height", "K1", "D1", "K2", "D2", "R", "T")
_NODE_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


class CalibrationError(ValueError):
    """A calibration file (or calibration) that is broken or unsupported; the message
    names the file and the reason."""


# --------------------------------------------------------------------------- calibration


def _matrix(name: str, value: Any, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """``value`` as a read-only float64 array (a vector is flattened when ``shape`` is one
    dimensional); CalibrationError naming ``name`` for a wrong shape or a non-finite entry."""
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(f"{name} is not a numeric matrix") from None
    if shape is not None and len(shape) == 1 and a.ndim == 2 and 1 in a.shape:
        a = a.reshape(-1)
    if shape is not None and a.shape != shape:
        want = "x".join(map(str, shape)) if len(shape) > 1 else f"{shape[0]} values"
        got = "x".join(map(str, a.shape)) if a.ndim != 1 else f"{a.shape[0]} values"
        raise CalibrationError(f"{name} must be {want}, got {got or 'a scalar'}")
    if not np.all(np.isfinite(a)):
        raise CalibrationError(f"{name} has a non-finite value")
    a.setflags(write=False)
    return a


def _camera_matrix(name: str, value: Any) -> np.ndarray:
    k = _matrix(name, value, (3, 3))
    if k[0, 0] <= 0 or k[1, 1] <= 0:
        raise CalibrationError(f"{name} focal lengths must be > 0, got {k[0, 0]}, {k[1, 1]}")
    if k[1, 0] != 0 or k[2, 0] != 0 or k[2, 1] != 0 or k[2, 2] != 1:
        raise CalibrationError(f"{name} is not a camera matrix [[fx s cx] [0 fy cy] [0 0 1]]")
    return k


def _distortion(name: str, value: Any) -> np.ndarray:
    try:
        d = np.array(value, dtype=np.float64) if value is not None else np.zeros(5)
    except (TypeError, ValueError):
        raise CalibrationError(f"{name} is not a numeric vector") from None
    n = d.size
    if d.ndim > 2 or (d.ndim == 2 and 1 not in d.shape) or n not in DIST_LENGTHS:
        raise CalibrationError(
            f"{name} must be a vector of {', '.join(map(str, DIST_LENGTHS))} values, "
            f"got shape {'x'.join(map(str, d.shape)) or 'scalar'}"
        )
    return _matrix(name, d.reshape(-1), (n,))


@dataclass(frozen=True, eq=False)
class StereoCalibration:
    """A stereo pair's calibration (module docstring for the conventions). Arrays are
    float64 and read-only; construction validates them (CalibrationError)."""

    width: int
    """Per-eye image width (px) the calibration is for."""
    height: int
    K1: np.ndarray
    """Left camera matrix (3x3, px)."""
    D1: np.ndarray
    """Left distortion (k1 k2 p1 p2 [k3 ...])."""
    K2: np.ndarray
    D2: np.ndarray
    R: np.ndarray
    """Rotation left camera -> right camera coordinates (3x3)."""
    T: np.ndarray
    """Translation (3,), metres: X2 = R X1 + T; (-baseline, 0, 0) for a level rig."""
    source: str = ""
    """Where it came from (a file and section, the vehicle description, a calibration run)."""
    rms_px: float | None = None
    """RMS reprojection error (px) of the calibration run, None if unknown."""
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise CalibrationError(f"{name} must be a positive integer, got {v!r}")
            object.__setattr__(self, name, int(v))
        object.__setattr__(self, "K1", _camera_matrix("K1", self.K1))
        object.__setattr__(self, "K2", _camera_matrix("K2", self.K2))
        object.__setattr__(self, "D1", _distortion("D1", self.D1))
        object.__setattr__(self, "D2", _distortion("D2", self.D2))
        r = _matrix("R", self.R, (3, 3))
        if not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
            raise CalibrationError("R is not a rotation matrix (R R^T != I or det < 0)")
        object.__setattr__(self, "R", r)
        t = _matrix("T", self.T, (3,))
        if not (t[0] < 0 and -t[0] > abs(t[1]) and -t[0] > abs(t[2])):
            raise CalibrationError(
                f"T = ({t[0]:.4g}, {t[1]:.4g}, {t[2]:.4g}) m does not put the right camera "
                "to the right of the left one (OpenCV convention X2 = R X1 + T: T[0] = "
                "-baseline; left and right swapped, or not a horizontal rig?)"
            )
        object.__setattr__(self, "T", t)
        if self.rms_px is not None:
            rms = float(self.rms_px)
            if not (math.isfinite(rms) and rms >= 0):
                raise CalibrationError(f"rms_px must be a finite number >= 0, got {rms}")
            object.__setattr__(self, "rms_px", rms)

    @classmethod
    def ideal(cls, cam: Camera) -> StereoCalibration:
        """The pinhole pair of a vehicle description (what the simulator renders): both
        eyes ``fx = fy = (width / 2) / tan(hfov / 2)``, principal point at the image
        centre, no distortion, parallel, the right one ``baseline_m`` to the right."""
        k = np.array([[cam.fx, 0.0, cam.cx], [0.0, cam.fy, cam.cy], [0.0, 0.0, 1.0]])
        return cls(
            width=cam.width,
            height=cam.height,
            K1=k,
            D1=np.zeros(5),
            K2=k,
            D2=np.zeros(5),
            R=np.eye(3),
            T=np.array([-cam.baseline_m, 0.0, 0.0]),
            source="ideal pinhole of the vehicle description",
        )

    @property
    def baseline_m(self) -> float:
        """Distance between the two optical centres (m), |T|."""
        return float(np.linalg.norm(self.T))

    @property
    def is_ideal(self) -> bool:
        """No distortion, parallel cameras (R = I) displaced along x only, same K."""
        return (
            not self.D1.any()
            and not self.D2.any()
            and np.array_equal(self.R, np.eye(3))
            and self.T[1] == 0
            and self.T[2] == 0
            and np.array_equal(self.K1, self.K2)
        )

    def scaled(self, width: int, height: int) -> StereoCalibration:
        """The calibration for frames resized to ``width`` x ``height`` (the same aspect
        ratio up to one pixel's rounding, else CalibrationError): focal lengths scale with
        the size; principal points as pixel centres do, ``c' = (c + 0.5) s - 0.5`` (so
        the image centre stays the centre, as ``cv2.resize`` maps pixels); distortion and
        the pose are unchanged."""
        if width < 1 or height < 1:
            raise CalibrationError(f"cannot scale to {width}x{height}")
        sx, sy = width / self.width, height / self.height
        if abs(sx - sy) * max(self.width, self.height) > 1.0 + 1e-9:
            raise CalibrationError(
                f"cannot scale the {self.width}x{self.height} calibration to {width}x{height}: "
                "not the same aspect ratio"
            )
        if (width, height) == (self.width, self.height):
            return self
        s = np.diag([sx, sy, 1.0])
        off = np.array([[0.0, 0.0, 0.5 * (sx - 1)], [0.0, 0.0, 0.5 * (sy - 1)], [0, 0, 0]])
        return StereoCalibration(
            width=width,
            height=height,
            K1=s @ self.K1 + off,
            D1=self.D1,
            K2=s @ self.K2 + off,
            D2=self.D2,
            R=self.R,
            T=self.T,
            source=f"{self.source} scaled to {width}x{height}",
            rms_px=None if self.rms_px is None else self.rms_px * 0.5 * (sx + sy),
        )

    def rectifier(self, out_width: int, out_height: int, alpha: float = 0.0) -> Rectifier:
        """The rectification of this pair to ``out_width`` x ``out_height`` pixels.

        ``alpha`` as ``cv2.stereoRectify``'s: 0 zooms so that every output pixel is valid,
        1 keeps every input pixel (black borders). An ideal calibration (:attr:`is_ideal`)
        at its own size gives the identity (no remap). Rectifiers are cached per
        (size, alpha)."""
        key = (int(out_width), int(out_height), float(alpha))
        if key not in self._cache:
            self._cache[key] = self._rectifier(*key)
        return self._cache[key]

    def _rectifier(self, ow: int, oh: int, alpha: float) -> Rectifier:
        if ow < 1 or oh < 1:
            raise CalibrationError(f"rectified size must be positive, got {ow}x{oh}")
        if not 0.0 <= alpha <= 1.0:
            raise CalibrationError(f"alpha must be in [0, 1], got {alpha}")
        if self.is_ideal and (ow, oh) == (self.width, self.height):
            k = self.K1
            p1 = np.hstack([k, np.zeros((3, 1))])
            p2 = p1.copy()
            p2[0, 3] = k[0, 0] * self.T[0]
            return Rectifier(
                self.width, self.height, ow, oh, np.eye(3), np.eye(3), p1, p2, maps=None
            )
        size = (self.width, self.height)
        r1, r2, p1, p2, _q, _roi1, _roi2 = cv2.stereoRectify(
            self.K1,
            self.D1,
            self.K2,
            self.D2,
            size,
            self.R,
            self.T.reshape(3, 1),
            flags=cv2.CALIB_ZERO_DISPARITY,
            alpha=alpha,
            newImageSize=(ow, oh),
        )
        maps = (
            cv2.initUndistortRectifyMap(self.K1, self.D1, r1, p1, (ow, oh), cv2.CV_16SC2),
            cv2.initUndistortRectifyMap(self.K2, self.D2, r2, p2, (ow, oh), cv2.CV_16SC2),
        )
        return Rectifier(self.width, self.height, ow, oh, r1, r2, p1, p2, maps=maps)


class Rectifier:
    """Undistorts and row-aligns a stereo pair (see :meth:`StereoCalibration.rectifier`).

    ``fx fy cx cy`` (px) are the rectified left camera's (``P1``; the right one has the
    same), ``baseline_m`` the right camera's offset along +x (``-P2[0, 3] / P2[0, 0]``).
    ``R1``, ``R2`` (3x3) rotate each raw camera into its rectified frame and ``P1``, ``P2``
    (3x4) project rectified-left-frame points, as ``cv2.stereoRectify`` returns them
    (``cv2.undistortPoints(p, K, D, R=R1, P=P1)`` rectifies single points)."""

    def __init__(
        self,
        in_width: int,
        in_height: int,
        width: int,
        height: int,
        R1: np.ndarray,
        R2: np.ndarray,
        P1: np.ndarray,
        P2: np.ndarray,
        maps: tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]] | None,
    ) -> None:
        self.in_width, self.in_height = int(in_width), int(in_height)
        self.width, self.height = int(width), int(height)
        self.R1, self.R2 = np.asarray(R1, np.float64), np.asarray(R2, np.float64)
        self.P1, self.P2 = np.asarray(P1, np.float64), np.asarray(P2, np.float64)
        self.fx = float(self.P1[0, 0])
        self.fy = float(self.P1[1, 1])
        self.cx = float(self.P1[0, 2])
        self.cy = float(self.P1[1, 2])
        self.baseline_m = float(-self.P2[0, 3] / self.P2[0, 0])
        self._maps = maps

    @property
    def is_identity(self) -> bool:
        """True when :meth:`rectify` returns its inputs unchanged."""
        return self._maps is None

    def rectify(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The rectified pair (same dtype and channels, ``height`` x ``width``) of a raw
        pair of the calibration's size; ValueError naming the sizes otherwise."""
        want = (self.in_height, self.in_width)
        for name, img in (("left", left), ("right", right)):
            if img.ndim not in (2, 3) or img.shape[:2] != want:
                got = "x".join(map(str, img.shape[1::-1])) if img.ndim >= 2 else str(img.shape)
                raise ValueError(
                    f"{name} image is {got}, the calibration is for "
                    f"{self.in_width}x{self.in_height}"
                )
        if self._maps is None:
            return left, right
        (l1, l2), (r1, r2) = self._maps
        return (
            cv2.remap(left, l1, l2, cv2.INTER_LINEAR),
            cv2.remap(right, r1, r2, cv2.INTER_LINEAR),
        )

    def intrinsics(self) -> dict[str, float | int]:
        """The intrinsics fields of a ``CameraImage`` message (pixels; baseline m)."""
        return intrinsics_of(self)

    def __repr__(self) -> str:
        kind = "identity" if self.is_identity else "remap"
        return (
            f"Rectifier({self.in_width}x{self.in_height} -> {self.width}x{self.height} "
            f"{kind}, fx={self.fx:.2f}, baseline={self.baseline_m:.4f} m)"
        )


# --------------------------------------------------------------------------- files


def load(
    path: str | Path, width: int | None = None, height: int | None = None
) -> StereoCalibration:
    """Read a calibration file (module docstring for the formats, chosen by suffix).

    ``width`` x ``height`` is the per-eye capture size: for a ZED ``.conf`` it picks the
    section (required: the file holds several); an OpenCV file at another size of the same
    aspect ratio is :meth:`~StereoCalibration.scaled` to it. CalibrationError naming the
    file and the key for anything missing, malformed or unsupported."""
    p = Path(path)
    if (width is None) != (height is None):
        raise CalibrationError(f"{p}: give both width and height, or neither")
    if not p.exists():
        raise CalibrationError(f"{p}: no such calibration file")
    if not p.is_file():
        raise CalibrationError(f"{p}: not a calibration file (a folder?)")
    if p.stat().st_size == 0:
        raise CalibrationError(f"{p}: the calibration file is empty")
    suffix = p.suffix.lower()
    try:
        if suffix in STORAGE_SUFFIXES:
            cal = _load_storage(p)
            if width is not None and height is not None:
                cal = cal.scaled(int(width), int(height))
            return cal
        if suffix == ZED_SUFFIX:
            return _load_zed(p, width, height)
    except CalibrationError as e:
        msg = str(e)
        raise CalibrationError(msg if msg.startswith(f"{p}:") else f"{p}: {msg}") from None
    raise CalibrationError(
        f"{p}: unsupported calibration file type {p.suffix!r} (OpenCV .yaml/.yml/.xml, "
        "or a ZED SN<serial>.conf)"
    )


def _load_storage(p: Path) -> StereoCalibration:
    try:
        fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as e:
        reason = str(e.__cause__ or e).strip().splitlines()[-1]
        m = re.search(r"error: \(-?\d+:[^)]*\) (.*)", reason)
        raise CalibrationError(
            f"not an OpenCV FileStorage file ({m.group(1) if m else reason})"
        ) from None
    try:
        if not fs.isOpened():
            raise CalibrationError("cannot be opened as an OpenCV FileStorage file")
        root = fs.root()
        if not root.isMap():
            raise CalibrationError("not an OpenCV FileStorage map of named nodes")
        missing = [k for k in _REQUIRED_NODES if fs.getNode(k).empty()]
        if missing:
            raise CalibrationError(f"missing {', '.join(missing)}")
        size = {k: _int_node(fs, k) for k in ("image_width", "image_height")}
        mats = {k: _mat_node(fs, k) for k in ("K1", "D1", "K2", "D2", "R", "T")}
        rms = None
        node = fs.getNode("rms_px")
        if not node.empty():
            if not node.isReal() and not node.isInt():
                raise CalibrationError("rms_px is not a number")
            rms = node.real()
        src_node = fs.getNode("source")
        origin = src_node.string() if not src_node.empty() and src_node.isString() else ""
    finally:
        fs.release()
    cal = StereoCalibration(
        width=size["image_width"],
        height=size["image_height"],
        source=f"{p}" + (f" ({origin})" if origin else ""),
        rms_px=rms,
        **mats,
    )
    return cal


def _int_node(fs: cv2.FileStorage, key: str) -> int:
    node = fs.getNode(key)
    if not (node.isInt() or node.isReal()):
        raise CalibrationError(f"{key} is not a number")
    v = node.real()
    if not math.isfinite(v) or v != int(v) or v < 1:
        raise CalibrationError(f"{key} must be a positive integer, got {v}")
    return int(v)


def _mat_node(fs: cv2.FileStorage, key: str) -> np.ndarray:
    node = fs.getNode(key)
    m = None
    if node.isMap():
        try:
            m = node.mat()
        except cv2.error:
            m = None
    if m is None:
        raise CalibrationError(f"{key} is not an !!opencv-matrix")
    return np.asarray(m, dtype=np.float64)


def _zed_sections(cp: configparser.ConfigParser) -> dict[str, str]:
    return {s.upper(): s for s in cp.sections()}


def _load_zed(p: Path, width: int | None, height: int | None) -> StereoCalibration:
    cp = configparser.ConfigParser(interpolation=None, strict=False)
    try:
        text = p.read_text(encoding="utf-8", errors="replace")
        cp.read_string(text, source=str(p))
    except configparser.Error as e:
        first = str(e).strip().splitlines()[0]
        raise CalibrationError(f"not a ZED calibration file ({first})") from None
    sections = _zed_sections(cp)
    present = [
        res
        for res in ZED_RESOLUTIONS
        if f"LEFT_CAM_{res}" in sections and f"RIGHT_CAM_{res}" in sections
    ]
    if not present:
        raise CalibrationError(
            "no [LEFT_CAM_<RES>] + [RIGHT_CAM_<RES>] sections (RES one of "
            f"{', '.join(ZED_RESOLUTIONS)}): not a ZED calibration file"
        )
    listing = ", ".join(f"{r} {ZED_RESOLUTIONS[r][0]}x{ZED_RESOLUTIONS[r][1]}" for r in present)
    if width is None or height is None:
        raise CalibrationError(
            f"a ZED file holds one calibration per resolution ({listing}): give the "
            "per-eye capture width and height"
        )
    res = next((r for r in present if ZED_RESOLUTIONS[r] == (int(width), int(height))), None)
    if res is None:
        raise CalibrationError(
            f"no calibration for {width}x{height} per eye (the file has {listing}; "
            "capture at one of them, rectify to any size)"
        )
    if "STEREO" not in sections:
        raise CalibrationError("missing the [STEREO] section")
    stereo = cp[sections["STEREO"]]

    def num(sec: configparser.SectionProxy, key: str, default: float | None = None) -> float:
        raw = sec.get(key.lower())
        if raw is None:
            if default is None:
                raise CalibrationError(f"missing [{sec.name}] {key}")
            return default
        try:
            v = float(raw.strip())
        except ValueError:
            raise CalibrationError(f"[{sec.name}] {key} = {raw!r} is not a number") from None
        if not math.isfinite(v):
            raise CalibrationError(f"[{sec.name}] {key} = {raw!r} is not finite")
        return v

    def eye(side: str) -> tuple[np.ndarray, np.ndarray]:
        sec = cp[sections[f"{side}_CAM_{res}"]]
        fx, fy, cx, cy = (num(sec, k) for k in ("fx", "fy", "cx", "cy"))
        if fx <= 0 or fy <= 0:
            raise CalibrationError(f"[{sec.name}] fx, fy must be > 0, got {fx}, {fy}")
        d = [num(sec, "k1"), num(sec, "k2"), num(sec, "p1", 0.0), num(sec, "p2", 0.0)]
        d.append(num(sec, "k3", 0.0))
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]), np.array(d)

    k1, d1 = eye("LEFT")
    k2, d2 = eye("RIGHT")
    baseline = num(stereo, "Baseline")
    if baseline <= 0:
        raise CalibrationError(f"[{stereo.name}] Baseline = {baseline} mm must be > 0")
    ty = num(stereo, f"TY_{res}", num(stereo, "TY", 0.0))
    tz = num(stereo, f"TZ_{res}", num(stereo, "TZ", 0.0))
    rvec = np.array([num(stereo, f"{axis}_{res}") for axis in ("RX", "CV", "RZ")])
    rot, _ = cv2.Rodrigues(rvec)
    w, h = ZED_RESOLUTIONS[res]
    return StereoCalibration(
        width=w,
        height=h,
        K1=k1,
        D1=d1,
        K2=k2,
        D2=d2,
        R=rot,
        T=-np.array([baseline, ty, tz]) / 1000.0,
        source=f"ZED factory calibration {p} [{res}]",
    )


def save_yaml(
    cal: StereoCalibration, path: str | Path, extra: dict[str, Any] | None = None
) -> Path:
    """Write ``cal`` as an OpenCV FileStorage YAML file that :func:`load` reads, atomically
    (temporary file beside it, fsync, rename: :func:`common.fileio.atomic_target`).

    ``extra`` adds nodes (names of letters, digits and ``_``, not one of the calibration's
    own): numbers, strings, numeric arrays, lists of strings. ValueError for a path that
    is not ``.yaml`` / ``.yml`` or a bad extra; ``NotRegularFileError`` (an OSError) for a
    path that is a folder or anything but a regular file."""
    p = Path(path)
    if p.suffix.lower() not in YAML_SUFFIXES:
        raise ValueError(f"{p}: a calibration is saved as .yaml or .yml, not {p.suffix!r}")
    items = _check_extra(extra or {})
    with atomic_target(p, suffix=p.suffix) as tmp:
        fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
        try:
            fs.writeComment(
                "asv-nav stereo calibration (services/camera/calibration.py): per-eye size "
                "in px; K1, K2 camera matrices (px); D1, D2 OpenCV distortion; R, T the "
                "right camera's pose, X_right = R X_left + T, T in metres."
            )
            fs.write("image_width", cal.width)
            fs.write("image_height", cal.height)
            fs.write("K1", cal.K1)
            fs.write("D1", cal.D1.reshape(1, -1))
            fs.write("K2", cal.K2)
            fs.write("D2", cal.D2.reshape(1, -1))
            fs.write("R", cal.R)
            fs.write("T", cal.T.reshape(3, 1))
            fs.write("baseline_m", cal.baseline_m)
            if cal.rms_px is not None:
                fs.write("rms_px", cal.rms_px)
            if cal.source:
                fs.write("source", cal.source)
            for key, value in items:
                if isinstance(value, list):
                    fs.startWriteStruct(key, cv2.FileNode_SEQ)
                    for s in value:
                        fs.write("", s)
                    fs.endWriteStruct()
                else:
                    fs.write(key, value)
        finally:
            fs.release()
    return p


_OWN_NODES = frozenset((*_REQUIRED_NODES, "rms_px", "source", "baseline_m"))


def _check_extra(extra: dict[str, Any]) -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = []
    for key, value in extra.items():
        if not isinstance(key, str) or not _NODE_NAME.match(key) or key in _OWN_NODES:
            raise ValueError(f"extra node name {key!r} is not allowed")
        if isinstance(value, bool):
            value = int(value)
        if isinstance(value, (int, np.integer)):
            value = int(value)
        elif isinstance(value, (float, np.floating)):
            value = float(value)
        elif isinstance(value, str):
            pass
        elif isinstance(value, (list, tuple)) and all(isinstance(v, str) for v in value):
            value = list(value)
        else:
            try:
                arr = np.asarray(value, dtype=np.float64)
            except (TypeError, ValueError):
                raise ValueError(f"extra {key!r}: cannot write a {type(value).__name__}") from None
            if arr.ndim > 2 or arr.size == 0:
                raise ValueError(f"extra {key!r}: only 1- or 2-dimensional arrays")
            value = arr.reshape(1, -1) if arr.ndim == 1 else arr
        out.append((key, value))
    return out
