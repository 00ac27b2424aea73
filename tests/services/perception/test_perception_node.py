"""The perception node on a memory bus: rendered frames in, waterline points out (``step(t)``).

The tests see only what the node shows: its ``perception/waterline`` messages, its health
(status, counters) and the callbacks it has handled (``helpers.HandledBus``)."""

from __future__ import annotations

from collections.abc import Iterator

import cv2
import numpy as np
import pytest
from support.helpers import HandledBus
from support.helpers import wait_for as poll
from support.helpers import wait_or_fail as wait_for
from support.sim_worlds import wall_world

from common import clock, vehicle
from common.bus import Bus
from common.config import ConfigError, load
from common.messages import CameraImage, DepthImage, Waterline
from services.perception.node import PerceptionConfig, PerceptionNode, main
from services.perception.waterline import FREE, HIT
from sim.camera import CameraRig, Frame, StereoCamera

HERON = vehicle.load("heron-sim")
CAM = CameraRig.of(HERON.camera)  # the simulated Heron: what the sim renders and perception uses
SHORE_X = 10.0  # a straight north-south shore 10 m ahead of the boat's origin
CENTRE = slice(220, 420)  # central columns (±100 px, about ±24 deg)


@pytest.fixture(scope="module")
def camera() -> StereoCamera:
    return StereoCamera(wall_world(SHORE_X), camera=HERON.camera)


@pytest.fixture(scope="module")
def frame(camera: StereoCamera) -> Frame:
    return camera.render(0.0, 0.0, 0.0)


class TruthSegmenter:
    """Returns a given mask (the simulator's true water mask) whatever the image."""

    def __init__(self, mask: np.ndarray) -> None:
        self.mask = mask
        self.calls = 0

    def predict(self, bgr: np.ndarray) -> np.ndarray:
        assert bgr.shape == (360, 640, 3) and bgr.dtype == np.uint8
        self.calls += 1
        return self.mask


class Rig:
    def __init__(self, bus: Bus, segmenter, cfg: PerceptionConfig | None = None) -> None:
        self.bus = bus
        self.segmenter = segmenter
        self.node_bus = HandledBus(bus)
        cfg = cfg or PerceptionConfig(vehicle_description="heron-sim")
        self.node = PerceptionNode(self.node_bus, cfg, segmenter=segmenter)  # type: ignore[arg-type]
        self.out: list[Waterline] = []
        self.sub = bus.subscribe(Waterline.TOPIC, self.out.append, latest_only=False)

    def publish(self, topic: str, msg: CameraImage | DepthImage) -> None:
        """Publish ``msg`` and wait until the node's callback for it has returned."""
        n = self.node_bus.handled[topic]
        self.bus.publish(topic, msg)
        wait_for(lambda: self.node_bus.handled[topic] > n)

    def send(self, camera: StereoCamera, f: Frame, t: float, depth: bool = True) -> None:
        img = CameraImage(jpeg=camera.encode(f.left), **camera.cfg.intrinsics(), stamp=t)
        self.publish("camera/left", img)
        if depth:
            self.publish(DepthImage.TOPIC, DepthImage(depth=f.depth.astype(np.float16), stamp=t))

    def counters(self) -> dict[str, int]:
        return self.node.health().counters

    def step(self, t: float) -> Waterline:
        n = len(self.out)
        assert self.node.step(t) is not None
        wait_for(lambda: len(self.out) == n + 1)
        return self.out[-1]

    def close(self) -> None:
        self.sub.close()
        self.node.stop()


@pytest.fixture
def rig(memory_bus: Bus, frame: Frame) -> Iterator[Rig]:
    r = Rig(memory_bus, TruthSegmenter(frame.water))
    yield r
    r.close()


def test_rendered_frame_gives_points_on_the_shore(rig: Rig, camera: StereoCamera, frame) -> None:
    rig.send(camera, frame, 100.0)
    wl = rig.step(100.05)
    assert wl.stamp == 100.0  # the observation's time, not the publish time
    assert wl.rows.shape == (CAM.width,) and wl.points.shape == (CAM.width, 3)
    centre = wl.points[CENTRE]
    assert (wl.state[CENTRE] == HIT).all()
    # The boat is at the world origin facing +x, so the shore is the plane x = SHORE_X in
    # the boat frame (the camera sees it at optical depth SHORE_X - forward_m).
    assert np.abs(centre[:, 0] - SHORE_X).max() < 0.5
    # Lateral: the bearing of each column; height: on the water.
    cols = np.arange(220, 420)
    y_exp = -(cols - CAM.cx) * (centre[:, 0] - CAM.forward_m) / CAM.fx
    assert np.abs(centre[:, 1] - y_exp).max() < 0.05
    assert np.abs(centre[:, 2]).max() < 0.2
    # The waterline row is the simulator's: r_w = cy + fy h / Z.
    r_exp = CAM.cy + CAM.fy * CAM.height_m / (SHORE_X - CAM.forward_m)
    assert np.abs(wl.rows[CENTRE] - r_exp).max() <= 1
    # Every HIT column of the whole image lies on the shore plane too.
    hit = wl.state == HIT
    assert hit.mean() > 0.9
    assert np.nanmax(np.abs(wl.points[hit, 0] - SHORE_X)) < 1.0
    assert rig.counters()["depth_columns"] > 0.9 * hit.sum()


def test_without_depth_the_ray_still_finds_the_shore(rig: Rig, camera, frame) -> None:
    rig.send(camera, frame, 10.0, depth=False)
    wl = rig.step(10.1)
    c = rig.counters()
    assert c["no_depth"] == 1 and c["depth_columns"] == 0
    assert np.abs(wl.points[CENTRE, 0] - SHORE_X).max() < 0.6  # 1 px ≈ 0.9 m at 10 m


def test_a_left_frame_waits_for_its_depth_arriving_after_it(rig: Rig, camera, frame) -> None:
    # On a busy machine camera/depth often arrives tens of ms after its camera/left. The
    # frame must not be projected with the ray alone meanwhile: at 20-35 m the ray puts
    # the shore metres too far or beyond range ("free"), which frees land on the map.
    rig.send(camera, frame, 20.0)  # the depth stream is live
    rig.step(20.05)
    img = CameraImage(jpeg=camera.encode(frame.left), **camera.cfg.intrinsics(), stamp=20.2)
    rig.publish("camera/left", img)
    assert rig.node.step(20.25) is None and len(rig.out) == 1  # waits for the depth
    rig.publish(DepthImage.TOPIC, DepthImage(depth=frame.depth.astype(np.float16), stamp=20.2))
    wl = rig.step(20.3)
    c = rig.counters()
    assert wl.stamp == 20.2 and c["frames"] == 2 and c["depth_wait"] == 1
    assert c.get("no_depth", 0) == 0 and c["depth_columns"] > 0.9 * (wl.state == HIT).sum()


def test_without_its_depth_a_frame_is_projected_by_the_ray_after_the_wait(
    rig: Rig, camera, frame
) -> None:
    rig.send(camera, frame, 30.0)
    rig.step(30.05)
    img = CameraImage(jpeg=camera.encode(frame.left), **camera.cfg.intrinsics(), stamp=30.2)
    rig.publish("camera/left", img)
    assert rig.node.step(30.25) is None
    wl = rig.step(30.2 + rig.node.cfg.depth_wait_s + 0.01)  # its depth never came
    assert wl.stamp == 30.2 and rig.counters()["no_depth"] == 1


def test_depth_wait_must_be_shorter_than_the_staleness() -> None:
    with pytest.raises(ConfigError, match="depth_wait_s"):
        PerceptionConfig(vehicle_description="heron-sim", depth_wait_s=1.0, stale_s=1.0)


def test_far_shore_is_free_and_points_nan(memory_bus: Bus) -> None:
    cam = StereoCamera(wall_world(150.0), camera=HERON.camera)  # beyond the 35 m range
    f = cam.render(0.0, 0.0, 0.0)
    r = Rig(memory_bus, TruthSegmenter(f.water))
    try:
        r.send(cam, f, 5.0)
        wl = r.step(5.1)
        assert (wl.state == FREE).all() and np.isnan(wl.points).all()
        assert (wl.rows == -1).all()
    finally:
        r.close()


def test_only_new_fresh_frames_are_processed(rig: Rig, camera, frame) -> None:
    rig.send(camera, frame, 1.0)
    rig.step(1.1)
    assert rig.node.step(1.3) is None  # nothing new
    rig.send(camera, frame, 2.0)
    assert rig.node.step(5.0) is None  # 3 s old: stale, dropped
    h = rig.node.health()
    assert h.counters["stale"] == 1 and h.status == "degraded"
    rig.send(camera, frame, 6.0)
    wl = rig.step(6.2)
    assert wl.stamp == 6.0 and rig.node.health().status == "ok"
    assert rig.segmenter.calls == 2


def test_newest_frame_wins(rig: Rig, camera, frame) -> None:
    rig.send(camera, frame, 3.0)
    rig.send(camera, frame, 3.2)
    wl = rig.step(3.3)
    assert wl.stamp == 3.2 and rig.node.step(3.4) is None


def test_health_reports_frame_to_publish_latency(rig: Rig, camera, frame) -> None:
    rig.send(camera, frame, 50.0)
    rig.step(50.25)
    h = rig.node.health()
    assert 250.0 <= h.latency_ms < 2000.0
    assert h.counters["frames"] == 1 and h.counters["latency_ms_last"] >= 250
    assert "loop_ms" in h.counters


def test_bad_jpeg_is_counted_not_fatal(rig: Rig) -> None:
    intr = dict(width=640, height=360, fx=224.0, fy=224.0, cx=319.5, cy=179.5, baseline_m=0.12)
    rig.publish("camera/left", CameraImage(jpeg=b"not a jpeg", stamp=7.0, **intr))
    assert rig.node.step(7.1) is None
    assert rig.counters()["bad_jpeg"] == 1 and not rig.out


def test_config_sections_and_entry_point(tmp_path) -> None:
    p = tmp_path / "p.toml"
    p.write_text("rate_hz = 4.0\n[waterline]\ns = 7\n")
    cfg = load(PerceptionConfig, p, {})
    assert cfg.rate_hz == 4.0 and cfg.waterline.s == 7 and cfg.projection.max_range_m == 35.0
    assert main(["--config", str(tmp_path / "missing.toml")]) == 2  # refused config
    # The camera's pose is the vehicle description's, not a config key.
    p.write_text("[camera]\nheight_m = 0.6\n")
    with pytest.raises(ConfigError, match="camera"):
        load(PerceptionConfig, p, {})
    # A missing or unsupported description is refused at load (exit 2), naming the file.
    p.write_text(f'vehicle_description = "{tmp_path / "nope.toml"}"\n')
    with pytest.raises(ConfigError, match="nope.toml"):
        load(PerceptionConfig, p, {})
    assert main(["--config", str(p)]) == 2
    pitched = tmp_path / "pitched.toml"
    pitched.write_text("[camera]\npitch_deg = 5.0\n")
    with pytest.raises(ConfigError, match="pitch_deg"):
        PerceptionConfig(vehicle_description=str(pitched))


def test_real_model_on_a_rendered_frame(memory_bus: Bus, camera, frame) -> None:
    from services.perception.segment import Segmenter

    seg = Segmenter.load()  # the committed weights: missing ones are a failure, not a skip
    pred = seg.predict(cv2.imdecode(np.frombuffer(camera.encode(frame.left), np.uint8), 1))
    iou = (pred & frame.water).sum() / max(1, (pred | frame.water).sum())
    r = Rig(memory_bus, seg)
    try:
        r.send(camera, frame, 20.0)
        wl = r.step(20.1)
        hit = wl.state[CENTRE] == HIT
        assert wl.points.shape == (CAM.width, 3)
        assert hit.mean() > 0.5, f"only {hit.mean():.0%} central columns hit (IoU {iou:.2f})"
        x = wl.points[CENTRE][hit, 0]
        assert abs(float(np.median(x)) - SHORE_X) < 1.0, f"IoU {iou:.2f}"
    finally:
        r.close()


def test_timer_processes_live_frames(memory_bus: Bus, camera, frame) -> None:
    # The node's own 10 Hz timer (not step()) at the wall clock. A frame older than stale_s
    # is (rightly) dropped, so a generous stale_s keeps a loaded machine (make test-stress:
    # a CPU burner on every core) from turning every frame stale before the timer runs.
    cfg = PerceptionConfig(vehicle_description="heron-sim", stale_s=30.0)
    rig = Rig(memory_bus, TruthSegmenter(frame.water), cfg)
    try:
        rig.node.start()

        def fresh_frame_processed() -> bool:
            t = clock.now()
            rig.send(camera, frame, t)
            return poll(lambda: any(w.stamp == t for w in rig.out), 10.0)

        assert wait_for(fresh_frame_processed, 120.0), (
            f"no frame processed by the timer; counters {rig.counters()}"
        )
        h = rig.node.health()
        assert h.status == "ok", h.message
        assert 0.0 < h.latency_ms < cfg.stale_s * 1e3
    finally:
        rig.close()
