"""``asv run perception``: water segmentation → waterline → 3D points (DESIGN "perception").

The process only wires; the work is in pure modules, each unit-tested without Zenoh:
:mod:`services.perception.pairing` (which frame, with which depth, or dropped as stale) and
:mod:`services.perception.pipeline` (JPEG decode, segmentation, waterline filter, projection).

Segmentation backend (``backend``, flag ``--backend``): ``"torch"`` (default,
:class:`~services.perception.segment.Segmenter`, ``model_path`` a ``.pt`` weights file) or
``"onnx"`` (:class:`~services.perception.onnx_backend.OnnxSegmenter`: onnxruntime on
TensorRT's, CUDA's or the CPU's execution provider, whichever is installed first in that
order; ``model_path`` an ``.onnx`` export); ``model_path = ""`` is the committed weights
(for onnx: exported on first use into ``$XDG_CACHE_HOME/asv-nav/onnx``, keyed by their
sha256). Another backend name is refused at config load (exit 2); a missing or mismatched
model file, or onnx without onnxruntime, when the node starts (exit 1), naming the file.
Either runs on ``threads`` (1) intra-op threads; the Jetson's and the simulator's stacks
run onnx (``common/stacks/jetson.toml``, ``sim.toml``).

Subscribes ``camera/left`` (JPEG + intrinsics) and ``camera/depth`` (float16 m aligned to
the left image, NaN = none), both sensor QoS / latest-only. At ``rate_hz`` (5) the step
(:meth:`PerceptionNode.step`, which takes the time explicitly so tests can drive it) takes
the newest left frame not yet processed (:class:`~services.perception.pairing.FramePairer`):

* none new: nothing is published (status degraded when the last one is older than
  ``stale_s`` or none ever came);
* older than ``stale_s`` (s, by its stamp): dropped (counter ``stale``, status degraded);
* none of the new frames has its depth yet while ``camera/depth`` is live and the newest
  is younger than ``depth_wait_s``: nothing is done this step (counter ``depth_wait``);
  the frame is taken when its depth has come (the newest new frame with its depth wins;
  older new ones are consumed unprocessed, counter ``skipped``);
* else it goes through :class:`~services.perception.pipeline.FramePipeline` with the depth
  frame whose stamp is within ``pair_tol_s`` of its own (else — no depth stream, or none
  came within ``depth_wait_s`` — the flat-water ray only, counter ``no_depth``; a depth
  frame of another size counts ``depth_shape_mismatch`` too), with the camera's pose
  from the vehicle description ``vehicle_description`` (``""``:
  ``ASV_VEHICLE_DESCRIPTION``, else ``heron``; ``common.vehicle``), and
  ``perception/waterline`` is published stamped with the *frame's* stamp (the time of
  the observation). An undecodable JPEG, or one not of the stated size, counts
  ``bad_jpeg``.

Health: while ok, the message names the backend and, for onnx, the execution providers in
use (``onnx on CPUExecutionProvider``; after the depth note when the frame had none); the
counter ``backend_torch`` or ``backend_onnx`` is 1. ``latency_ms`` is the mean (EMA)
latency from the frame's stamp to the publish of its waterline (not the base class's loop
time, which is the counter ``loop_ms``);
counters ``frames``, ``latency_ms_last``, ``stale``, ``no_depth``, ``depth_wait``,
``bad_jpeg``, ``ransac_outliers``, ``kalman_rejected``, ``hit_columns``, ``free_columns``,
``depth_columns``, and the subscriptions' ``camera/left.received`` etc.
"""

from __future__ import annotations

import argparse
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from common import clock, vehicle
from common.bus import Bus
from common.config import ConfigError, require_positive
from common.messages import CameraImage, DepthImage, Waterline
from common.service import Service, ServiceConfig, run_service, service_argparser
from services.perception.pairing import FRESH, NOTHING, SEEN, WAIT, FramePairer
from services.perception.pipeline import FramePipeline, Intrinsics, SegmenterLike
from services.perception.projection import CameraExtrinsics, ProjectionConfig
from services.perception.waterline import FREE, HIT, WaterlineConfig

LEFT = "camera/left"
BACKENDS = ("torch", "onnx")


def camera_pose(description: str = "") -> CameraExtrinsics:
    """The left camera's pose from vehicle description ``description`` (``common.vehicle``
    resolution); ConfigError naming the file when it is missing, broken or unsupported."""
    v = vehicle.load(description)
    try:
        return CameraExtrinsics.from_vehicle(v.camera)
    except ValueError as e:
        raise ConfigError(f"vehicle description {v.path}: {e}") from e


@dataclass
class PerceptionConfig(ServiceConfig):
    """The perception service's settings (TOML-overridable). The camera's pose is not
    here: it is the vehicle description's (DESIGN "Files")."""

    vehicle_description: str = ""
    """Vehicle description name or path; "" = ``ASV_VEHICLE_DESCRIPTION``, else heron."""
    rate_hz: float = 5.0
    """Processing rate (clock-Hz); each step handles at most the newest frame."""
    stale_s: float = 1.0
    """A left frame older than this (s, by its stamp) is dropped."""
    pair_tol_s: float = 0.1
    """Depth is used when its stamp is within this (s) of the left frame's."""
    depth_wait_s: float = 0.5
    """While camera/depth is live, a left frame waits for its depth until this old (s, by
    its stamp) before it is projected with the flat-water ray only (which puts far shore
    metres too far and calls it free); < stale_s."""
    track_reset_s: float = 2.0
    """Kalman tracks are reset after this gap (s) between processed frames."""
    backend: str = "torch"
    """Segmentation backend: "torch" (Segmenter) or "onnx" (OnnxSegmenter, onnxruntime)."""
    model_path: str = ""
    """The model: a .pt weights file (torch) or an .onnx export (onnx); "" = the default
    (weights/ewasr-heron.pt; for onnx its export, cached on first use)."""
    threads: int = 1
    """The segmentation's intra-op threads. 1 costs the least CPU a frame, what a 2-core
    computer running the whole stack is short of (onnx on the CPU: 19 ms of CPU a frame
    at 1 thread, 21 ms at 2 for 10 ms of latency; torch 29 ms at either:
    ``python bench/perception_seg.py``); more for less latency on a bigger computer."""
    waterline: WaterlineConfig = field(default_factory=WaterlineConfig)
    projection: ProjectionConfig = field(default_factory=ProjectionConfig)

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ConfigError(
                f"backend must be one of {', '.join(map(repr, BACKENDS))}, got {self.backend!r}"
            )
        require_positive(self, ("threads",))
        camera_pose(self.vehicle_description)  # refuse a bad description at load (exit 2)
        if not 0 <= self.depth_wait_s < self.stale_s:
            raise ConfigError(
                f"depth_wait_s ({self.depth_wait_s}) must be >= 0 and < stale_s ({self.stale_s})"
            )


def load_segmenter(path: str = "", backend: str = "torch", threads: int = 1) -> SegmenterLike:
    """The real model of ``backend`` ("torch": ``Segmenter.load``; "onnx":
    ``OnnxSegmenter.load``) from ``path`` ("" = the default) on ``threads`` intra-op
    threads; ConfigError naming the backend and the file when it is unavailable or
    unusable."""
    try:
        if backend == "onnx":
            from services.perception.onnx_backend import OnnxSegmenter as Seg
        else:
            from services.perception.segment import Segmenter as Seg  # type: ignore[assignment]
    except ImportError as e:
        raise ConfigError(f"segmentation backend {backend} unavailable: {e}") from e
    try:
        return Seg.load(path, threads=threads) if path else Seg.load(threads=threads)
    except (OSError, RuntimeError, ValueError) as e:  # WeightsError is a RuntimeError
        raise ConfigError(f"segmentation model unusable ({backend} backend): {e}") from e


def describe_backend(backend: str, segmenter: object) -> str:
    """``"torch"``, or ``"onnx on P1, P2"`` with the execution providers the model runs on."""
    providers = getattr(segmenter, "providers", None)
    return f"{backend} on {', '.join(providers)}" if providers else backend


class PerceptionNode(Service):
    """Water segmentation and waterline: camera/left + camera/depth → perception/waterline."""

    name = "perception"
    Config = PerceptionConfig
    inputs = {LEFT: CameraImage, DepthImage.TOPIC: DepthImage}
    outputs = {Waterline.TOPIC: Waterline}

    def __init__(
        self,
        bus: Bus,
        config: PerceptionConfig | None = None,
        segmenter: SegmenterLike | None = None,
    ) -> None:
        self._segmenter_arg = segmenter
        super().__init__(bus, config)

    def setup(self) -> None:
        cfg: PerceptionConfig = self.config  # type: ignore[assignment]
        self.cfg = cfg
        segmenter = (
            self._segmenter_arg
            if self._segmenter_arg is not None
            else load_segmenter(cfg.model_path, cfg.backend, cfg.threads)
        )
        self.backend_text = describe_backend(cfg.backend, segmenter)
        self.counters[f"backend_{cfg.backend}"] = 1
        path = getattr(segmenter, "path", None)
        self.log.info("segmentation: %s%s", self.backend_text, f" ({path})" if path else "")
        self.camera = camera_pose(cfg.vehicle_description)
        self.pipeline = FramePipeline(
            segmenter, self.camera, cfg.waterline, cfg.projection, cfg.track_reset_s
        )
        self.pairer: FramePairer[CameraImage, DepthImage] = FramePairer(
            cfg.stale_s, cfg.pair_tol_s, depth_wait_s=cfg.depth_wait_s
        )
        self._lock = threading.Lock()
        self.subscribe(LEFT, self._on_left, msg_type=CameraImage, latest_only=True)
        self.subscribe(DepthImage.TOPIC, self._on_depth, msg_type=DepthImage, latest_only=True)
        self.timer(cfg.rate_hz, self._tick, name="waterline", main=True)

    # -- inputs (subscription threads) ---------------------------------------------
    def _on_left(self, msg: CameraImage) -> None:
        with self._lock:
            self.pairer.add_left(msg)

    def _on_depth(self, msg: DepthImage) -> None:
        with self._lock:
            self.pairer.add_depth(msg)

    # -- the processing step ------------------------------------------------------------
    def _tick(self) -> None:
        self.step(clock.now())

    def step(self, now: float) -> Waterline | None:
        """Process the newest unprocessed frame at clock time ``now``; the published message
        (None when there was nothing new, the frame was stale or undecodable)."""
        t0 = time.perf_counter()
        with self._lock:
            pick = self.pairer.take(now)
        stale_msg = f"camera/left stale (> {self.cfg.stale_s:g} s)"
        if pick.verdict == NOTHING:
            self.set_status("degraded", "no camera/left")
            return None
        if pick.verdict == SEEN:
            if pick.stale:
                self.set_status("degraded", stale_msg)
            return None
        if pick.verdict == WAIT:
            self.count("depth_wait")
            return None
        left = pick.left
        assert left is not None
        if pick.skipped:
            self.count("skipped", pick.skipped)
        if pick.verdict != FRESH:
            self.count("stale")
            self.set_status("degraded", stale_msg)
            return None
        intr = Intrinsics(left.width, left.height, left.fx, left.fy, left.cx, left.cy)
        depth = pick.depth.depth if pick.depth is not None else None
        res = self.pipeline.process(left.jpeg, intr, left.stamp, depth)
        if res.fields is None:
            self.count(res.error)
            self.set_status("degraded", "camera/left: undecodable JPEG or wrong size")
            return None
        if res.depth_shape_mismatch:
            self.count("depth_shape_mismatch")
        if not res.depth_used:
            self.count("no_depth")
        f = res.fields
        msg = Waterline(rows=f.rows, state=f.state, points=f.points, stamp=left.stamp)
        # Health first, then the output: whoever sees the waterline sees the health of it.
        lat = (now + (time.perf_counter() - t0) - left.stamp) * 1e3
        self.report_latency(lat)
        self.count("frames")
        self.counters["latency_ms_last"] = max(0, int(round(lat)))
        self.count("ransac_outliers", res.ransac_outliers)
        self.count("kalman_rejected", res.kalman_rejected)
        self.counters["hit_columns"] = int(np.count_nonzero(f.state == HIT))
        self.counters["free_columns"] = int(np.count_nonzero(f.state == FREE))
        self.counters["depth_columns"] = f.depth_columns
        depth_note = "" if res.depth_used else "no depth: flat-water ray only; "
        self.set_status("ok", depth_note + self.backend_text)
        self.publish(Waterline.TOPIC, msg)
        return msg


def main(argv: list[str] | None = None) -> int:
    ap = service_argparser("perception", (PerceptionNode.__doc__ or "").strip())
    ap.add_argument(
        "--backend",
        choices=BACKENDS,
        default=None,
        help="segmentation backend (default: the config's, torch)",
    )

    def overrides(args: argparse.Namespace) -> dict[str, Any]:
        return {"backend": args.backend} if args.backend else {}

    return run_service(PerceptionNode, argv, ap, overrides)


if __name__ == "__main__":
    raise SystemExit(main())
