"""Where stereo frames come from: a ZED through its SDK, a UVC / V4L2 camera, or files.

DESIGN "Device interfaces": "Camera: ZED SDK when present, else left/right frames plus
OpenCV SGBM depth". A source is named by a string (the camera config's ``source``, the
``--source`` flag):

=====================  ===============================================================
``auto``               ``zed`` when the ZED SDK (``pyzed``) imports, else ``uvc:0``
``zed`` / ``zed:SN``   the ZED SDK (the camera with serial ``SN``): frames rectified by
                       the SDK, depth from the SDK (metres, left-aligned), intrinsics
                       and baseline from the camera's own calibration
``uvc:N`` / ``/dev/videoN``
                       one side-by-side UVC device (a ZED without its SDK: left half |
                       right half), read with OpenCV's V4L2 backend
``v4l2:L,R``           two V4L2 devices (indices or paths), left then right
a folder               an image sequence: side-by-side images (sorted by name), or
                       ``left_*`` / ``right_*`` pairs (``asv sim render``'s folders)
a video file           a side-by-side video (``asv sim stereo -o FILE.mkv``, field
                       recordings); any container OpenCV's FFmpeg reads
=====================  ===============================================================

Every source gives :class:`StereoFrame` objects (BGR uint8 left and right, full capture
size; ``depth`` and ``intrinsics`` only from the SDK); a device and a file go through
the same :class:`SideBySide` splitting and, after it, the same node code (rectification,
SGBM, encoding: :mod:`services.camera.node`). ``live`` sources are devices: each
:meth:`FrameSource.read` returns the newest frame (OpenCV's buffer is one frame deep);
file sources give the next frame per read and None at their end (or start over, when
``loop``). Failures are :class:`SourceError` with the reason (device missing, read
failed, unreadable file); the node decides what a failure means (``common.device_link``).
"""

from __future__ import annotations

import importlib.util
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


class SourceError(RuntimeError):
    """A source cannot be opened or read (the message says which and why)."""


@dataclass(frozen=True)
class SourceIntrinsics:
    """Rectified intrinsics a source knows itself (the ZED SDK): pixels at the frame's
    size, baseline in metres."""

    fx: float
    fy: float
    cx: float
    cy: float
    baseline_m: float


@dataclass
class StereoFrame:
    """One stereo pair as captured: BGR uint8 (H, W, 3) each; ``depth`` float32 metres
    aligned to ``left`` (NaN = none) when the source measured it (the SDK), else None;
    ``intrinsics`` when the frames are already rectified (the SDK), else None."""

    left: np.ndarray
    right: np.ndarray
    depth: np.ndarray | None = None
    intrinsics: SourceIntrinsics | None = None


class FrameSource(Protocol):
    """What the camera node reads from (module docstring)."""

    url: str
    live: bool

    def open(self) -> None: ...

    def read(self) -> StereoFrame | None: ...

    def close(self) -> None: ...

    @property
    def is_open(self) -> bool: ...


def split_side_by_side(img: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(left, right) halves of a side-by-side BGR image; SourceError if it cannot be one."""
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    elif img.ndim != 3 or img.shape[2] not in (3, 4):
        raise SourceError(f"not a colour image: shape {img.shape}")
    elif img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    h, w = img.shape[:2]
    if w % 2 or w < 2:
        raise SourceError(f"a side-by-side frame needs an even width, got {w} x {h}")
    half = w // 2
    return np.ascontiguousarray(img[:, :half]), np.ascontiguousarray(img[:, half:])


class SideBySide:
    """A side-by-side stream read with ``cv2.VideoCapture``: a UVC device (``index`` an
    int, or a ``/dev/video*`` path) or a video file. ``size`` = (width, height) per eye
    asked of a device (0 = its default); ``fps`` likewise."""

    def __init__(
        self,
        target: int | str,
        live: bool,
        size: tuple[int, int] = (0, 0),
        fps: float = 0.0,
        loop: bool = False,
        url: str = "",
    ) -> None:
        self.target, self.live, self.size, self.fps, self.loop = target, live, size, fps, loop
        self.url = url or (f"uvc:{target}" if live else str(target))
        self.cap: cv2.VideoCapture | None = None
        self.frames = 0

    @property
    def is_open(self) -> bool:
        return self.cap is not None

    def open(self) -> None:
        self.close()
        if self.live:
            cap = cv2.VideoCapture(self.target, cv2.CAP_V4L2)
        else:
            if not Path(str(self.target)).is_file():
                raise SourceError(f"{self.target}: no such video file")
            cap = cv2.VideoCapture(str(self.target))
        if not cap.isOpened():
            cap.release()
            raise SourceError(f"{self.url}: cannot be opened")
        if self.live:
            cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)  # the newest frame, not a queue of old ones
            if self.size[0] > 0:
                cap.set(cv2.CAP_PROP_FRAME_WIDTH, 2 * self.size[0])
                cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.size[1])
            if self.fps > 0:
                cap.set(cv2.CAP_PROP_FPS, self.fps)
        self.cap = cap

    def read(self) -> StereoFrame | None:
        if self.cap is None:
            raise SourceError(f"{self.url}: not open")
        ok, img = self.cap.read()
        if not ok and not self.live and self.loop and self.frames > 0:
            self.cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            ok, img = self.cap.read()
        if not ok or img is None:
            if self.live:
                raise SourceError(f"{self.url}: no frame (device unplugged or stalled?)")
            return None  # the end of the file
        self.frames += 1
        left, right = split_side_by_side(img)
        return StereoFrame(left, right)

    def close(self) -> None:
        if self.cap is not None:
            self.cap.release()
            self.cap = None


class TwoDevices:
    """Two V4L2 cameras (indices or ``/dev/video*`` paths), left then right, read as
    close together as OpenCV allows (``grab`` both, then ``retrieve`` both)."""

    live = True

    def __init__(
        self, left: int | str, right: int | str, size: tuple[int, int] = (0, 0), fps: float = 0.0
    ) -> None:
        self.targets, self.size, self.fps = (left, right), size, fps
        self.url = f"v4l2:{left},{right}"
        self.caps: list[cv2.VideoCapture] = []

    @property
    def is_open(self) -> bool:
        return bool(self.caps)

    def open(self) -> None:
        self.close()
        for t in self.targets:
            cap = cv2.VideoCapture(t, cv2.CAP_V4L2)
            if not cap.isOpened():
                cap.release()
                self.close()
                raise SourceError(f"{self.url}: camera {t} cannot be opened")
            cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
            if self.size[0] > 0:
                cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.size[0])
                cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.size[1])
            if self.fps > 0:
                cap.set(cv2.CAP_PROP_FPS, self.fps)
            self.caps.append(cap)

    def read(self) -> StereoFrame | None:
        if not self.caps:
            raise SourceError(f"{self.url}: not open")
        if not all(c.grab() for c in self.caps):
            raise SourceError(f"{self.url}: no frame (a camera unplugged or stalled?)")
        got = [c.retrieve() for c in self.caps]
        if not all(ok for ok, _ in got):
            raise SourceError(f"{self.url}: a frame could not be decoded")
        (_, left), (_, right) = got
        if left.shape != right.shape:
            raise SourceError(f"{self.url}: left {left.shape} and right {right.shape} differ")
        return StereoFrame(left, right)

    def close(self) -> None:
        for c in self.caps:
            c.release()
        self.caps = []


class ImageFolder:
    """An image sequence: ``left_*`` / ``right_*`` pairs when the folder has them, else
    every image side by side, in name order."""

    live = False

    def __init__(self, folder: str | Path, loop: bool = False) -> None:
        self.folder, self.loop = Path(folder), loop
        self.url = str(folder)
        self.items: list[tuple[Path, Path | None]] | None = None
        self.i = 0

    @property
    def is_open(self) -> bool:
        return self.items is not None

    def open(self) -> None:
        if not self.folder.is_dir():
            raise SourceError(f"{self.folder}: no such folder")
        images = sorted(p for p in self.folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        lefts = [p for p in images if p.name.startswith("left_")]
        if lefts:
            items: list[tuple[Path, Path | None]] = []
            for p in lefts:
                r = p.with_name("right_" + p.name[len("left_") :])
                if not r.is_file():
                    raise SourceError(f"{p}: no {r.name} beside it")
                items.append((p, r))
        else:
            items = [(p, None) for p in images if not p.name.startswith(("right_", "mask_"))]
        if not items:
            raise SourceError(f"{self.folder}: no images ({', '.join(IMAGE_SUFFIXES)})")
        self.items, self.i = items, 0

    def _imread(self, p: Path) -> np.ndarray:
        img = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if img is None:
            raise SourceError(f"{p}: not a readable image")
        return img

    def read(self) -> StereoFrame | None:
        if self.items is None:
            raise SourceError(f"{self.url}: not open")
        if self.i >= len(self.items):
            if not self.loop:
                return None
            self.i = 0
        lp, rp = self.items[self.i]
        self.i += 1
        if rp is None:
            return StereoFrame(*split_side_by_side(self._imread(lp)))
        left, right = self._imread(lp), self._imread(rp)
        if left.shape != right.shape:
            raise SourceError(f"{lp}: left {left.shape} and right {right.shape} differ")
        return StereoFrame(left, right)

    def close(self) -> None:
        self.items = None


class ZedSdk:
    """A ZED through the Stereolabs SDK (``pyzed.sl``): rectified frames, the SDK's depth
    (metres) and the camera's own rectified calibration. Needs the SDK (not on PyPI; the
    ZED SDK installer provides ``pyzed`` on the Jetson). ``serial`` 0 = the first ZED;
    ``size`` per eye selects the SDK resolution (1280 x 720 = HD720 by default)."""

    live = True
    RESOLUTIONS = {(2208, 1242): "HD2K", (1920, 1080): "HD1080", (1280, 720): "HD720",
                   (672, 376): "VGA"}  # fmt: skip

    def __init__(
        self, serial: int = 0, size: tuple[int, int] = (1280, 720), fps: float = 15.0
    ) -> None:
        self.serial, self.size, self.fps = serial, size, fps
        self.url = f"zed:{serial}" if serial else "zed"
        self.cam = None
        self.sl = None

    @property
    def is_open(self) -> bool:
        return self.cam is not None

    def open(self) -> None:
        try:
            import pyzed.sl as sl  # type: ignore[import-not-found]
        except ImportError as e:
            raise SourceError(f"{self.url}: the ZED SDK (pyzed) is not installed: {e}") from e
        res = self.RESOLUTIONS.get(tuple(self.size), "HD720")  # type: ignore[arg-type]
        init = sl.InitParameters()
        init.camera_resolution = getattr(sl.RESOLUTION, res)
        init.camera_fps = int(self.fps) if self.fps > 0 else 15
        init.depth_mode = sl.DEPTH_MODE.ULTRA
        init.coordinate_units = sl.UNIT.METER
        if self.serial:
            init.set_from_serial_number(int(self.serial))
        cam = sl.Camera()
        err = cam.open(init)
        if err != sl.ERROR_CODE.SUCCESS:
            raise SourceError(f"{self.url}: the ZED SDK cannot open the camera: {err!r}")
        calib = cam.get_camera_information().camera_configuration.calibration_parameters
        lc = calib.left_cam
        self.intrinsics = SourceIntrinsics(
            float(lc.fx), float(lc.fy), float(lc.cx), float(lc.cy),
            abs(float(calib.get_camera_baseline())),
        )  # fmt: skip
        self.cam, self.sl = cam, sl
        self.mats = (sl.Mat(), sl.Mat(), sl.Mat())
        self.runtime = sl.RuntimeParameters()

    def read(self) -> StereoFrame | None:
        if self.cam is None or self.sl is None:
            raise SourceError(f"{self.url}: not open")
        sl, (ml, mr, md) = self.sl, self.mats
        err = self.cam.grab(self.runtime)
        if err != sl.ERROR_CODE.SUCCESS:
            raise SourceError(f"{self.url}: grab failed: {err!r}")
        self.cam.retrieve_image(ml, sl.VIEW.LEFT)
        self.cam.retrieve_image(mr, sl.VIEW.RIGHT)
        self.cam.retrieve_measure(md, sl.MEASURE.DEPTH)
        left = cv2.cvtColor(ml.get_data(), cv2.COLOR_BGRA2BGR)
        right = cv2.cvtColor(mr.get_data(), cv2.COLOR_BGRA2BGR)
        depth = np.array(md.get_data(), dtype=np.float32)
        depth[~np.isfinite(depth) | (depth <= 0)] = np.nan
        return StereoFrame(left, right, depth, self.intrinsics)

    def close(self) -> None:
        if self.cam is not None:
            self.cam.close()
            self.cam = None


def zed_sdk_available() -> bool:
    """True when the ZED SDK's Python module imports (without importing it)."""
    try:
        return importlib.util.find_spec("pyzed") is not None
    except (ImportError, ValueError):
        return False


def _device(t: str) -> int | str:
    """A V4L2 device as OpenCV's V4L2 backend opens it: by index (``/dev/video3`` → 3;
    the backend does not open devices by name)."""
    m = re.fullmatch(r"(?:/dev/video)?(\d+)", t)
    return int(m.group(1)) if m else t


def open_source(
    spec: str, size: tuple[int, int] = (1280, 720), fps: float = 15.0, loop: bool = False
) -> FrameSource:
    """The source named ``spec`` (module docstring; not opened yet). ``size`` per eye and
    ``fps`` are asked of devices; ``loop`` restarts file sources at their end.
    ValueError for a spec that names nothing (a missing path, a bad form)."""
    s = spec.strip()
    if s == "auto":
        s = "zed" if zed_sdk_available() else "uvc:0"
    if s == "zed" or s.startswith("zed:"):
        serial = s[4:] if s.startswith("zed:") else "0"
        if not serial.isdigit():
            raise ValueError(f"source {spec!r}: zed:SERIAL needs a number")
        return ZedSdk(int(serial), size, fps)
    if m := re.fullmatch(r"uvc:(\S+)", s):
        return SideBySide(_device(m.group(1)), live=True, size=size, fps=fps)
    if re.fullmatch(r"/dev/video\d+", s):
        return SideBySide(_device(s), live=True, size=size, fps=fps, url=s)
    if m := re.fullmatch(r"v4l2:([^,\s]+),([^,\s]+)", s):
        return TwoDevices(_device(m.group(1)), _device(m.group(2)), size, fps)
    p = Path(s).expanduser()
    if p.is_dir():
        return ImageFolder(p, loop)
    if p.is_file():
        return SideBySide(str(p), live=False, loop=loop)
    raise ValueError(
        f"source {spec!r}: not auto, zed[:SN], uvc:N, /dev/videoN, v4l2:L,R, "
        "an image folder or a video file"
    )
