"""The camera service (services.camera.node) on a memory bus, fed by rendered recordings.

Recordings are made with the simulator's own renderer (sim.stereo_video: a lossless
side-by-side video and a folder of side-by-side PNGs) at poses near the example lake's
shore; the reference depth is the renderer's exact depth at the same poses (its stereo
noise switched off)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from support.helpers import sim_first_messages, wait_for

from common import clock
from common.config import ConfigError
from common.messages import CameraImage, DepthImage
from services.camera.node import CameraConfig, CameraNode, main
from services.camera.source import SourceError, StereoFrame
from sim.camera import CameraConfig as SimCameraConfig
from sim.camera import StereoCamera, poses_near_shore
from sim.scenario import load_scenario
from sim.stereo_video import write_stereo
from sim.world import build_world

N = 6


@pytest.fixture(scope="module")
def world():  # noqa: ANN201 - sim.world.World
    return build_world(load_scenario(None))


@pytest.fixture(scope="module")
def recordings(world, tmp_path_factory) -> dict:  # noqa: ANN001
    base = tmp_path_factory.mktemp("rec")
    cam = StereoCamera(world)  # the simulator's camera as it publishes (stereo noise on)
    poses = poses_near_shore(world, N, 11)
    video, folder = base / "shore.mkv", base / "frames"
    write_stereo(cam, poses, video, progress=False)
    write_stereo(cam, poses, folder, progress=False)
    exact = StereoCamera(world, SimCameraConfig(disparity_sigma_px=0.0))
    truth = [exact.render(*p) for p in poses]
    return {"video": video, "folder": folder, "poses": poses, "truth": truth}


def node_for(bus, source: str, **kw) -> CameraNode:  # noqa: ANN001
    return CameraNode(bus, CameraConfig(source=source, vehicle_description="heron-sim", **kw))


def shore_errors(node: CameraNode, truth: list) -> np.ndarray:
    """Relative depth errors of the published depth on shore pixels at 10-25 m."""
    rel = []
    for f in truth:
        out = node.step()
        assert out is not None
        z = out.depth.depth.astype(np.float32)
        shore = ~f.water & (f.depth >= 10) & (f.depth <= 25) & np.isfinite(z)
        rel.append(z[shore] / f.depth[shore] - 1)
    return np.concatenate(rel)


@pytest.mark.parametrize("kind", ["video", "folder"])
def test_recorded_shore_depth_within_ten_percent(memory_bus, recordings, kind: str) -> None:
    node = node_for(memory_bus, str(recordings[kind]))
    try:
        r = shore_errors(node, recordings["truth"])
    finally:
        node.stop()
    med = float(np.median(np.abs(r)))
    print(f"{kind}: {r.size} shore pixels at 10-25 m, median |rel error| {med:.3f}")
    assert r.size > 10_000 and med <= 0.10 and abs(np.median(r)) <= 0.03


def test_messages_identical_in_form_to_the_simulators(
    memory_bus, recordings, world, monkeypatch
) -> None:
    topics = {"left": "camera/left", "right": "camera/right", "depth": DepthImage.TOPIC}
    sim = sim_first_messages(memory_bus, monkeypatch, world, "heron-sim", topics)
    got: dict[str, list] = {k: [] for k in topics}
    for k, t in topics.items():
        mt = DepthImage if k == "depth" else CameraImage
        memory_bus.subscribe(t, got[k].append, msg_type=mt, latest_only=False)
    node = node_for(memory_bus, str(recordings["video"]))
    try:
        out = node.step()
        assert out is not None
        assert wait_for(lambda: all(got.values()), 5.0)
    finally:
        node.stop()
    for k in topics:
        a, b = got[k][0], sim[k]
        assert type(a) is type(b)
        assert set(vars(a)) == set(vars(b))
    for k in ("left", "right"):
        a, b = got[k][0], sim[k]
        for f in ("width", "height", "fx", "fy", "cx", "cy", "baseline_m"):
            assert getattr(a, f) == pytest.approx(getattr(b, f)), f
        img = cv2.imdecode(np.frombuffer(a.jpeg, np.uint8), cv2.IMREAD_COLOR)
        assert img.shape == (b.height, b.width, 3)
    da, db = got["depth"][0].depth, sim["depth"].depth
    assert da.dtype == db.dtype == np.float16 and da.shape == db.shape
    assert got["left"][0].stamp == got["right"][0].stamp == got["depth"][0].stamp == out.stamp


def test_a_file_ends_unless_looped(memory_bus, recordings) -> None:
    node = node_for(memory_bus, str(recordings["folder"]))
    try:
        assert all(node.step() is not None for _ in range(N))
        assert node.step() is None and node.step() is None
        h = node.health()
        assert h.status == "degraded" and f"ended after {N} frames" in h.message
    finally:
        node.stop()
    looped = node_for(memory_bus, str(recordings["video"]), loop=True)
    try:
        assert all(looped.step() is not None for _ in range(N + 3))
        assert looped.health().status == "ok"
    finally:
        looped.stop()


class FlakySource:
    """A device that gives frames, then fails ``fail_reads`` reads (unplugged), then
    refuses ``fail_opens`` opens, then works again."""

    live = True
    url = "uvc:9"

    def __init__(self, frame: StereoFrame, good: int, fail_reads: int, fail_opens: int) -> None:
        self.frame, self.good, self.fail_reads, self.fail_opens = (
            frame,
            good,
            fail_reads,
            fail_opens,
        )
        self.opened = 0
        self.reads = 0
        self._open = False

    @property
    def is_open(self) -> bool:
        return self._open

    def open(self) -> None:
        self.opened += 1
        if 1 < self.opened <= 1 + self.fail_opens:
            raise SourceError("uvc:9: cannot be opened")
        self._open = True

    def read(self) -> StereoFrame | None:
        self.reads += 1
        if self.good < self.reads <= self.good + self.fail_reads:
            raise SourceError("uvc:9: no frame (device unplugged or stalled?)")
        return self.frame

    def close(self) -> None:
        self._open = False


def test_a_lost_device_degrades_retries_and_resumes(memory_bus, recordings, monkeypatch) -> None:
    t = [100.0]
    monkeypatch.setattr(clock, "monotonic", lambda: t[0])
    f = recordings["truth"][0]
    src = FlakySource(StereoFrame(f.left, f.right), good=2, fail_reads=3, fail_opens=2)
    node = CameraNode(
        memory_bus, CameraConfig(vehicle_description="heron-sim", source="uvc:9"), source=src
    )
    try:
        assert node.step() is not None and node.step() is not None
        assert node.health().status == "ok"
        for _ in range(3):  # three failed reads: lost
            assert node.step() is None
        h = node.health()
        assert h.status == "degraded" and "uvc:9" in h.message and "lost" in h.message
        assert not src.is_open
        assert node.step() is None and src.opened == 1  # no reopen before the interval
        for _ in range(2):  # two refused reopens, one per interval
            t[0] += 2.1
            assert node.step() is None
        assert src.opened == 3 and node.health().status == "degraded"
        t[0] += 2.1
        assert node.step() is not None  # reopened: frames again
        h = node.health()
        assert h.status == "ok" and h.counters["reconnects"] == 3
        assert h.counters["read_failures"] == 3 and h.counters["open_failed"] == 2
    finally:
        node.stop()


def test_bad_config_is_refused(tmp_path: Path, capsys) -> None:
    with pytest.raises(ConfigError, match="not auto"):
        CameraConfig(source=str(tmp_path / "missing.mkv"), vehicle_description="heron-sim")
    bad = tmp_path / "stereo.yaml"
    bad.write_text("%YAML:1.0\n---\nimage_width: 640\n")
    with pytest.raises(ConfigError, match="calibration"):
        CameraConfig(source="uvc:0", calibration=str(bad), vehicle_description="heron-sim")
    assert main(["--source", str(tmp_path / "nothing"), "--connect", "tcp/127.0.0.1:9"]) == 2
    assert "not auto" in capsys.readouterr().err


def test_a_larger_capture_is_rectified_to_the_descriptions_size(
    memory_bus, recordings, tmp_path: Path
) -> None:
    # A 1280 x 720 per-eye capture (the ZED's HD720) with a calibration file at that
    # size: published at the description's 640 x 360 with the intrinsics scaled, and the
    # depth still right.
    from common import vehicle
    from services.camera.calibration import StereoCalibration, save_yaml

    cam = vehicle.load("heron-sim").camera
    cal = StereoCalibration.ideal(cam).scaled(2 * cam.width, 2 * cam.height)
    yaml = save_yaml(cal, tmp_path / "hd.yaml")
    folder = tmp_path / "hd"
    folder.mkdir()
    for i, f in enumerate(recordings["truth"][:3]):
        big = [
            cv2.resize(im, (1280, 720), interpolation=cv2.INTER_CUBIC) for im in (f.left, f.right)
        ]
        cv2.imwrite(str(folder / f"sbs_{i:04d}.png"), np.concatenate(big, axis=1))
    node = node_for(memory_bus, str(folder), calibration=str(yaml))
    try:
        r = shore_errors(node, recordings["truth"][:3])
        out = node.step()
    finally:
        node.stop()
    assert out is None  # three frames, then the end
    med = float(np.median(np.abs(r)))
    print(f"HD capture: median |rel error| {med:.3f} over {r.size} shore pixels")
    assert r.size > 5_000 and med <= 0.10
    left = node._rectifiers[(1280, 720)].intrinsics()
    assert (left["width"], left["height"]) == (cam.width, cam.height)
    assert left["fx"] == pytest.approx(cam.fx, rel=0.01)
    assert left["baseline_m"] == pytest.approx(cam.baseline_m, rel=1e-6)


def test_sdk_frames_keep_their_depth_and_intrinsics(memory_bus, recordings) -> None:
    # The ZED SDK gives rectified frames with its own depth and calibration (here at
    # 1280 x 720): published resized, depth not recomputed, intrinsics scaled.
    from services.camera.source import SourceIntrinsics

    f = recordings["truth"][0]
    big = [cv2.resize(im, (1280, 720), interpolation=cv2.INTER_CUBIC) for im in (f.left, f.right)]
    depth = np.full((720, 1280), 7.5, np.float32)
    depth[:100] = np.nan
    intr = SourceIntrinsics(fx=448.1, fy=448.1, cx=639.5, cy=359.5, baseline_m=0.12)

    class Sdk(FlakySource):
        url = "zed"

        def read(self) -> StereoFrame | None:
            return StereoFrame(big[0], big[1], depth, intr)

    node = CameraNode(
        memory_bus,
        CameraConfig(vehicle_description="heron-sim", source="uvc:9"),
        source=Sdk(StereoFrame(f.left, f.right), 0, 0, 0),
    )
    try:
        out = node.step()
    finally:
        node.stop()
    assert out is not None
    z = out.depth.depth.astype(np.float32)
    assert z.shape == (360, 640) and np.all(np.isnan(z[:50])) and np.all(z[60:] == 7.5)
    assert out.left.fx == pytest.approx(224.05) and out.left.cx == pytest.approx(319.5)
    assert (out.left.width, out.left.height) == (640, 360)


def test_a_missing_device_is_reported_and_retried(memory_bus, monkeypatch) -> None:
    # The real OpenCV path: /dev/video99 does not exist.
    t = [0.0]
    monkeypatch.setattr(clock, "monotonic", lambda: t[0])
    node = CameraNode(
        memory_bus, CameraConfig(vehicle_description="heron-sim", source="/dev/video99")
    )
    try:
        assert node.step() is None
        h = node.health()
        assert h.status == "degraded" and "/dev/video99" in h.message
        assert node.step() is None and h.counters["open_failed"] == 1
        t[0] += 2.5
        assert node.step() is None
        assert node.health().counters["open_failed"] == 2
    finally:
        node.stop()
