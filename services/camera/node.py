"""``asv run camera``: the real stereo camera on the bus (DESIGN "camera/*").

Publishes ``camera/left`` and ``camera/right`` (:class:`~common.messages.CameraImage`:
JPEG + the *rectified* intrinsics and baseline) and ``camera/depth``
(:class:`~common.messages.DepthImage`: float16 metres aligned to the left image, NaN = no
depth) exactly as the simulator does: the three with one stamp (the time the frame was
read), depth first, at ``rate_hz`` (5), at the vehicle description's image size
(``[camera]`` width x height, 640 x 360 for the Heron).

The process only wires; the parts are pure modules:

* :mod:`services.camera.source` - where frames come from (``source``: ``auto`` = the ZED
  SDK when ``pyzed`` imports, else the side-by-side UVC device ``uvc:0``; ``v4l2:L,R``;
  an image folder or a side-by-side video for tests and field recordings, through the
  same code as a device);
* :mod:`services.camera.calibration` - the rig (``calibration``: an OpenCV stereo YAML from
  ``asv camera calibrate`` or a ZED factory ``SN<serial>.conf``; "" = the ideal pinhole
  rig of the vehicle description, e.g. the simulator's renders) and its rectification
  to the output size;
* :mod:`services.camera.stereo` - depth by StereoSGBM with the left-right check, speckle
  filter and sub-pixel refinement (the ZED SDK's own depth when the source is the SDK).

Each tick (:meth:`CameraNode.step`) reads one frame (a device: its newest; a file: the
next), rectifies it to the output size, computes depth, encodes JPEGs (``jpeg_quality``
85, as the simulator) and publishes. A file source ends (health degraded "source ended
after N frames") unless ``loop``.

Device loss (:class:`common.device_link.DeviceLink`): ``lost_after`` (3) failed reads in a
row, or a failed open, mark the camera lost: health "degraded" naming it ("camera uvc:0
lost: ...; retrying every 2 s"), the source closed and reopened every
``retry_interval_s`` until it gives frames again, then "ok". Health counters: ``frames``,
``read_failures``, ``open_failed``, ``reconnects``, ``depth_ms`` (last depth computation),
``depth_valid_pct`` (pixels with depth, last frame), ``source_ended``; ``latency_ms`` is
read → publish.
"""

from __future__ import annotations

import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from common import clock, vehicle
from common.bus import Bus
from common.config import ConfigError, require_positive
from common.device_link import DeviceLink
from common.messages import CameraImage, DepthImage
from common.service import Service, ServiceConfig, run_service, service_argparser
from services.camera.calibration import CalibrationError, Rectifier, StereoCalibration
from services.camera.calibration import load as load_calibration
from services.camera.source import FrameSource, SourceError, StereoFrame, open_source
from services.camera.stereo import StereoConfig, StereoMatcher

LEFT, RIGHT = "camera/left", "camera/right"


@dataclass
class CameraConfig(ServiceConfig):
    """The camera service's settings (TOML-overridable; section ``[stereo]``). The output
    size and the ideal rig are the vehicle description's ``[camera]``."""

    source: str = "auto"
    """auto, zed[:SN], uvc:N, /dev/videoN, v4l2:L,R, an image folder or a video file."""
    calibration: str = ""
    """Stereo calibration: an OpenCV YAML (``asv camera calibrate``) or a ZED factory
    ``SN<serial>.conf``; "" = the vehicle description's ideal pinhole rig."""
    vehicle_description: str = ""
    """Name or path; "" = ``ASV_VEHICLE_DESCRIPTION``, else heron (``common.vehicle``)."""
    rate_hz: float = 5.0
    """Frames published per clock second (each tick reads one frame)."""
    capture_width: int = 1280
    """Per-eye size and frame rate asked of a device (the ZED's HD720 mode)."""
    capture_height: int = 720
    capture_fps: float = 15.0
    loop: bool = False
    """A file source starts over at its end (else it ends: health degraded)."""
    jpeg_quality: int = 85
    lost_after: int = 3
    """Failed reads in a row that mark the camera lost."""
    retry_interval_s: float = 2.0
    """A lost camera is reopened this often (clock s)."""
    stereo: StereoConfig = field(default_factory=StereoConfig)

    def __post_init__(self) -> None:
        require_positive(self, ("rate_hz", "retry_interval_s"))
        if self.lost_after < 1:
            raise ConfigError(f"lost_after must be >= 1, got {self.lost_after}")
        if not 1 <= self.jpeg_quality <= 100:
            raise ConfigError(f"jpeg_quality must be in 1..100, got {self.jpeg_quality}")
        if self.capture_width < 1 or self.capture_height < 1 or not self.capture_fps > 0:
            raise ConfigError("capture_width, capture_height and capture_fps must be > 0")
        try:
            open_source(self.source, loop=self.loop)  # a spec naming nothing: refused now
        except ValueError as e:
            raise ConfigError(str(e)) from e
        rig(self)  # a broken description or calibration file: refused at load (exit 2)


def rig(cfg: CameraConfig) -> tuple[vehicle.Camera, StereoCalibration]:
    """The vehicle description's camera and the calibration the config names (ideal when
    none); ConfigError naming the file when either is unusable."""
    v = vehicle.load(cfg.vehicle_description)
    try:
        if not cfg.calibration:
            return v.camera, StereoCalibration.ideal(v.camera)
        if cfg.calibration.lower().endswith(".conf"):  # a ZED file: the capture size's section
            size = {"width": cfg.capture_width, "height": cfg.capture_height}
            return v.camera, load_calibration(cfg.calibration, **size)
        return v.camera, load_calibration(cfg.calibration)
    except (CalibrationError, OSError, ValueError) as e:
        raise ConfigError(f"calibration: {e}") from e


@dataclass
class Published:
    """What one step published (for tests and benches): the messages and their stamp."""

    stamp: float
    left: CameraImage
    right: CameraImage
    depth: DepthImage


class CameraNode(Service):
    """Stereo camera: frames → camera/left, camera/right, camera/depth (module docstring)."""

    name = "camera"
    Config = CameraConfig
    outputs = {LEFT: CameraImage, RIGHT: CameraImage, DepthImage.TOPIC: DepthImage}

    def __init__(
        self, bus: Bus, config: CameraConfig | None = None, source: FrameSource | None = None
    ) -> None:
        self._source_arg = source
        super().__init__(bus, config)

    def setup(self) -> None:
        cfg: CameraConfig = self.config  # type: ignore[assignment]
        self.cfg = cfg
        self.camera, self.calibration = rig(cfg)
        self.out_size = (self.camera.width, self.camera.height)
        self.source: FrameSource = self._source_arg or open_source(
            cfg.source, (cfg.capture_width, cfg.capture_height), cfg.capture_fps, cfg.loop
        )
        self.link = DeviceLink(f"camera {self.source.url}", cfg.lost_after, cfg.retry_interval_s)
        self._rectifiers: dict[tuple[int, int], Rectifier] = {}
        self._matchers: dict[tuple[float, float], StereoMatcher] = {}
        self._lock = threading.Lock()
        self.ended = False
        for k in ("frames", "read_failures", "open_failed", "reconnects", "source_ended"):
            self.counters[k] = 0
        self.timer(cfg.rate_hz, self._tick, name="frame", main=True)
        self.set_status("ok", f"opening {self.source.url}")

    def teardown(self) -> None:
        self.source.close()

    # -- rig -------------------------------------------------------------------------------
    def rectifier(self, width: int, height: int) -> Rectifier:
        """The rectification of captures of ``width`` x ``height`` (per eye) to the output
        size (cached per capture size)."""
        key = (width, height)
        if key not in self._rectifiers:
            cal = self.calibration
            if (cal.width, cal.height) != key:  # a file's own size section, else scaled
                path = self.cfg.calibration
                cal = load_calibration(path, width, height) if path else cal.scaled(width, height)
            self._rectifiers[key] = cal.rectifier(*self.out_size)
        return self._rectifiers[key]

    def matcher(self, fx: float, baseline_m: float) -> StereoMatcher:
        key = (round(fx, 6), round(baseline_m, 9))
        if key not in self._matchers:
            self._matchers[key] = StereoMatcher(fx, baseline_m, self.cfg.stereo)
        return self._matchers[key]

    # -- the frame -------------------------------------------------------------------------
    def _tick(self) -> None:
        if self.step() is None and not self.source.is_open and not self._stopped.is_set():
            # Waiting to reopen: sleep (interruptible by stop), not spin.
            self._stopped.wait(min(clock.to_wall(self.link.retry_in(clock.monotonic())), 0.1))

    def _refresh_status(self) -> None:
        if self.link.is_lost:
            self.set_status("degraded", self.link.status_text)
        elif self.ended:
            self.set_status("degraded", f"source ended after {self.counters['frames']} frames")
        elif self.link.is_up:
            self.set_status("ok", "")

    def _open(self) -> bool:
        if self.source.is_open:
            return True
        if self.ended or not self.link.should_retry(clock.monotonic()):
            return False
        if self.link.opens:
            self.count("reconnects")
        try:
            self.source.open()
        except SourceError as e:
            self.count("open_failed")
            self.link.on_open_failed(clock.monotonic(), str(e))
            self._refresh_status()
            return False
        self.link.on_open(clock.monotonic())
        self.log.info("%s opened", self.source.url)
        return True

    def _read(self) -> StereoFrame | None:
        try:
            frame = self.source.read()
        except SourceError as e:
            self.count("read_failures")
            event = self.link.on_failure(clock.monotonic(), str(e))
            if event is not None:
                self.source.close()
                if event == "lost":
                    self.log.warning("%s lost: %s", self.source.url, e)
            self._refresh_status()
            return None
        if frame is None:  # a file source's end
            self.ended = True
            self.count("source_ended")
            self.log.info("%s ended after %d frames", self.source.url, self.counters["frames"])
            self.source.close()
            self._refresh_status()
            return None
        if self.link.on_success(clock.monotonic()) == "back":
            self.log.info("%s back", self.source.url)
        self._refresh_status()
        return frame

    def process(self, frame: StereoFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
        """Rectified left, right (BGR at the output size), depth (float32 m, NaN = none)
        and the intrinsics fields of ``frame``."""
        w, h = self.out_size
        if frame.intrinsics is not None:  # the SDK: rectified, with its own depth
            fi = frame.intrinsics
            sx, sy = w / frame.left.shape[1], h / frame.left.shape[0]
            left = cv2.resize(frame.left, (w, h), interpolation=cv2.INTER_AREA)
            right = cv2.resize(frame.right, (w, h), interpolation=cv2.INTER_AREA)
            intr = {"width": w, "height": h, "fx": fi.fx * sx, "fy": fi.fy * sy,
                    "cx": (fi.cx + 0.5) * sx - 0.5, "cy": (fi.cy + 0.5) * sy - 0.5,
                    "baseline_m": fi.baseline_m}  # fmt: skip
            if frame.depth is not None:
                depth = cv2.resize(frame.depth, (w, h), interpolation=cv2.INTER_NEAREST)
                return left, right, depth, intr
            m = self.matcher(intr["fx"], fi.baseline_m)
            return left, right, m.depth(left, right, intr["cy"]), intr
        if frame.left.shape != frame.right.shape:
            raise SourceError(f"left {frame.left.shape} and right {frame.right.shape} differ")
        rect = self.rectifier(frame.left.shape[1], frame.left.shape[0])
        left, right = rect.rectify(frame.left, frame.right)
        intr = rect.intrinsics()
        t0 = time.perf_counter()
        # The horizon of the level camera is the principal point's row (DESIGN "Frames").
        depth = self.matcher(intr["fx"], intr["baseline_m"]).depth(left, right, intr["cy"])
        self.counters["depth_ms"] = int(round((time.perf_counter() - t0) * 1e3))
        return left, right, depth, intr

    def encode(self, img: np.ndarray) -> bytes:
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, self.cfg.jpeg_quality])
        if not ok:
            raise RuntimeError("JPEG encoding failed")
        return buf.tobytes()

    def step(self) -> Published | None:
        """Read, process and publish one frame; what was published, or None (no source
        open, a failed read, the end of a file)."""
        with self._lock:
            if self._stopped.is_set() or not self._open():
                return None
            frame = self._read()
            if frame is None:
                return None
            stamp = clock.now()
            try:
                left, right, depth, intr = self.process(frame)
            except (SourceError, ValueError, cv2.error) as e:  # CalibrationError is a ValueError
                self.count("bad_frames")
                self.log.warning("frame refused: %s", e)
                return None
            self.counters["depth_valid_pct"] = int(round(100 * np.isfinite(depth).mean()))
            out = Published(
                stamp,
                CameraImage(jpeg=self.encode(left), **intr, stamp=stamp),
                CameraImage(jpeg=self.encode(right), **intr, stamp=stamp),
                DepthImage(depth=depth.astype(np.float16), stamp=stamp),
            )
            self.publish(DepthImage.TOPIC, out.depth)
            self.publish(LEFT, out.left)
            self.publish(RIGHT, out.right)
            self.count("frames")
            self.report_latency((clock.now() - stamp) * 1e3)
            return out


def main(argv: list[str] | None = None) -> int:
    ap = service_argparser("camera", "the stereo camera: camera/left, camera/right, camera/depth")
    ap.add_argument(
        "--source", default=None, help="auto, zed[:SN], uvc:N, v4l2:L,R, an image folder, a video"
    )
    ap.add_argument("--calibration", default=None, help="stereo YAML or ZED SN<serial>.conf")
    ap.add_argument("--loop", action="store_true", help="restart a file source at its end")

    def overrides(args: Any) -> dict[str, Any]:
        ov: dict[str, Any] = {}
        if args.source:
            ov["source"] = args.source
        if args.calibration:
            ov["calibration"] = args.calibration
        if args.loop:
            ov["loop"] = True
        return ov

    return run_service(CameraNode, argv, ap, overrides)


if __name__ == "__main__":
    sys.exit(main())
