"""The simulated stereo camera (sim/camera.py): geometry, depth, stereo, mask, topics, CLI."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from support.helpers import sim_first_messages
from support.sim_worlds import wall_world

from common import vehicle
from common.messages import CameraImage, DepthImage
from sim.camera import CameraConfig, CameraRig, Frame, StereoCamera
from sim.cli import main as sim_cli
from sim.world import Rock

HERON = vehicle.load("heron-sim").camera
CFG = CameraRig.of(HERON, CameraConfig())  # the expectations below: the simulated Heron


def test_intrinsics_follow_the_field_of_view() -> None:
    assert CFG.fx == pytest.approx(320 / math.tan(math.radians(55)))
    assert (CFG.width, CFG.height) == (640, 360) and CFG.baseline_m == 0.12


def test_flat_water_depth_matches_height_and_ray_angle() -> None:
    cam = StereoCamera(wall_world(150.0), camera=HERON)  # the shore is far: all near water
    f = cam.render(0.0, 0.0, 0.0)
    rows = np.arange(CFG.height)[:, None] + np.zeros((1, CFG.width))
    low = (rows > CFG.cy + 30) & f.water  # water closer than ~4 m: rippled, textured
    ok = low & np.isfinite(f.depth)
    assert ok.sum() > 0.3 * low.sum()
    expected = CFG.fy * CFG.height_m / (rows[ok] - CFG.cy)
    rel = np.abs(f.depth[ok] - expected) / expected
    assert np.median(rel) < 0.02 and np.percentile(rel, 95) < 0.1
    # Calm patches and the far water have no depth (a real stereo camera sees no texture).
    water = f.water & (rows > CFG.cy + 2)
    assert 0.1 < np.isnan(f.depth[water]).mean() < 0.95
    assert np.isnan(f.depth[~f.water]).all()  # sky (no shore in range)


@pytest.mark.parametrize("wall", [12.0, 25.0])
def test_shore_row_and_depth_at_a_known_distance(wall: float) -> None:
    cam = StereoCamera(wall_world(wall), camera=HERON)
    f = cam.render(0.0, 0.0, 0.0)
    z = wall - CFG.forward_m  # forward depth of the wall from the left camera
    col = int(round(CFG.cx))
    r_expected = CFG.cy + CFG.fy * CFG.height_m / z
    water_rows = np.flatnonzero(f.water[:, col])
    assert abs(water_rows.min() - r_expected) <= 1.0  # the waterline row
    # Off-axis columns see the wall at the same forward depth (a plane x = wall).
    band = slice(int(r_expected) - 15, int(r_expected) - 3)  # above the waterline: shore
    shore = f.depth[band, 100:540]
    assert np.isfinite(shore).mean() > 0.95
    assert np.nanmedian(shore) == pytest.approx(z, rel=0.03)
    assert not f.water[band, 100:540].any()


def test_stereo_pair_gives_the_baseline_disparity_on_textured_shore() -> None:
    wall = 6.0
    cam = StereoCamera(wall_world(wall), camera=HERON)
    f = cam.render(0.0, 0.0, 0.0)
    gl = cv2.cvtColor(f.left, cv2.COLOR_BGR2GRAY)
    gr = cv2.cvtColor(f.right, cv2.COLOR_BGR2GRAY)
    sgbm = cv2.StereoSGBM_create(
        minDisparity=0, numDisparities=32, blockSize=7, P1=8 * 49, P2=32 * 49, uniquenessRatio=5
    )
    disp = sgbm.compute(gl, gr).astype(np.float32) / 16.0
    z = wall - CFG.forward_m
    expected = CFG.fx * CFG.baseline_m / z
    r_w = CFG.cy + CFG.fy * CFG.height_m / z
    region = disp[int(CFG.cy) - 60 : int(r_w) - 5, 120:520]  # shore above the waterline
    good = region[region > 0]
    assert good.size > 0.5 * region.size
    assert np.median(good) == pytest.approx(expected, rel=0.15)


def test_water_mask_and_an_above_water_rock() -> None:
    rock = Rock(10.0, 0.0, 0.5, 0.4)
    cam = StereoCamera(wall_world(60.0, [rock]), camera=HERON)
    f = cam.render(0.0, 0.0, 0.0)
    col = int(round(CFG.cx))
    z = rock.x - rock.radius - CFG.forward_m
    r_bot = CFG.cy + CFG.fy * CFG.height_m / z
    r_top = CFG.cy - CFG.fy * (rock.top - CFG.height_m) / z
    rows = slice(int(math.ceil(r_top)) + 1, int(r_bot) - 1)
    assert not f.water[rows, col].any()  # the rock is not water
    assert np.nanmedian(f.depth[rows, col]) == pytest.approx(z, rel=0.05)
    assert f.water[int(r_bot) + 3 :, col].all()  # water in front of it
    # A column beside the rock sees water down from the far shore's waterline.
    side = col + 150
    assert f.water[int(r_bot) :, side].all()


def test_frame_time_is_reasonable_for_the_example_lake() -> None:
    # Not a benchmark (bench/sim_camera.py is): only that a frame renders, twice, alike.
    cam = StereoCamera(wall_world(40.0), camera=HERON)
    a = cam.render(0.0, 0.0, 0.3)
    b = cam.render(0.0, 0.0, 0.3)
    assert a.left.shape == (360, 640, 3) and a.left.dtype == np.uint8
    assert np.array_equal(a.left, b.left) and np.array_equal(a.water, b.water)


def test_node_publishes_camera_topics(memory_bus, monkeypatch) -> None:
    topics = {"left": "camera/left", "right": "camera/right", "depth": DepthImage.TOPIC}
    got = sim_first_messages(memory_bus, monkeypatch, wall_world(30.0), "heron-sim", topics)
    left: CameraImage = got["left"]
    img = cv2.imdecode(np.frombuffer(left.jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == (left.height, left.width, 3) == (360, 640, 3)
    assert left.fx == pytest.approx(CFG.fx) and left.baseline_m == CFG.baseline_m
    d = got["depth"].depth
    assert d.shape == (360, 640) and d.dtype == np.float16
    assert np.nanmax(d) <= CFG.max_depth_m + 0.1


def test_node_stamps_a_frame_with_the_time_of_the_pose_it_shows(memory_bus, monkeypatch) -> None:
    # Rendering and encoding take tens of ms (hundreds on a busy machine). The left image,
    # the right one and the depth are one observation: one stamp, that of the pose they
    # were rendered at, so perception pairs the depth with its left image and the mapper
    # places the frame at the right pose. Depth goes out first.
    from common import clock
    from sim.node import SimConfig, SimNode
    from sim.runner import DevicesConfig, SimParams

    world = wall_world(30.0)
    monkeypatch.setattr("sim.node.build_world", lambda sc, res_m: world)
    t = [1000.0]

    def fake_now() -> float:  # every reading of the clock is 40 ms later
        t[0] += 0.04
        return t[0]

    monkeypatch.setattr(clock, "now", fake_now)
    cfg = SimConfig(
        vehicle_description="heron-sim", sim=SimParams(devices=DevicesConfig(enabled=False))
    )
    node = SimNode(memory_bus, cfg)  # not started: the test drives physics and the camera
    sent: list[tuple[str, float]] = []
    monkeypatch.setattr(node, "publish", lambda topic, msg: sent.append((topic, msg.stamp)))
    try:
        node.physics()
        t_pose = t[0]  # the physics tick's clock time
        pose = node.sim.pose()
        render = node.camera.render

        def slow_render(x: float, y: float, yaw: float, right: bool = True) -> Frame:
            assert (x, y, yaw) == pose
            clock.now()  # time passes while rendering
            return render(x, y, yaw, right=True)

        monkeypatch.setattr(node.camera, "render", slow_render)
        node.publish_camera()
    finally:
        node.stop()
    assert [topic for topic, _ in sent] == [DepthImage.TOPIC, "camera/left", "camera/right"]
    assert [stamp for _, stamp in sent] == [t_pose] * 3 and t[0] > t_pose


def test_the_right_image_is_rendered_only_while_someone_subscribes(memory_bus, monkeypatch) -> None:
    # Perception takes the left image and the depth: in a mission stack nobody takes
    # camera/right, and rendering it was a sixth of the simulator's CPU. A subscriber
    # (the recorder, a viewer) makes the node render and publish it again.
    from sim.node import SimConfig, SimNode
    from sim.runner import DevicesConfig, SimParams

    monkeypatch.setattr("sim.node.build_world", lambda sc, res_m: wall_world(30.0))
    cfg = SimConfig(
        vehicle_description="heron-sim", sim=SimParams(devices=DevicesConfig(enabled=False))
    )
    node = SimNode(memory_bus, cfg)
    sent: list[str] = []
    rendered: list[bool] = []
    render = node.camera.render
    monkeypatch.setattr(node, "publish", lambda topic, msg: sent.append(topic))
    monkeypatch.setattr(
        node.camera,
        "render",
        lambda x, y, yaw, right=True: rendered.append(right) or render(x, y, yaw, right=right),
    )
    try:
        node.physics()
        node.publish_camera()
        assert sent == [DepthImage.TOPIC, "camera/left"] and rendered == [False]
        assert node.counters["camera_right_skipped"] == 1
        sub = memory_bus.subscribe("camera/right", lambda msg: None)
        assert memory_bus.wait_matching("camera/right", 5.0, CameraImage.QOS)
        sent.clear()
        node.publish_camera()
        assert sent == [DepthImage.TOPIC, "camera/left", "camera/right"]
        assert rendered == [False, True] and node.counters["camera_right_skipped"] == 1
        sub.close()
    finally:
        node.stop()


def test_render_cli_writes_frames(tmp_path: Path, capsys) -> None:
    out = tmp_path / "frames"
    assert sim_cli(["render", "--n", "2", "-o", str(out)]) == 0
    doc = json.loads((out / "frames.json").read_text())
    assert len(doc["frames"]) == 2
    for fr in doc["frames"]:
        left = cv2.imread(str(out / f"left_{fr['id']}.png"))
        mask = cv2.imread(str(out / f"mask_{fr['id']}.png"), cv2.IMREAD_GRAYSCALE)
        depth = np.load(out / f"depth_{fr['id']}.npy")
        assert left.shape == (360, 640, 3) and mask.shape == (360, 640)
        assert set(np.unique(mask)) <= {0, 255} and 0.2 < (mask > 0).mean() < 0.9
        assert depth.shape == (360, 640) and np.nanmax(depth) <= 35.1
    bad = tmp_path / "bad.toml"
    bad.write_text("nonsense = 1\n")
    assert sim_cli(["render", "--scenario", str(bad), "-o", str(tmp_path / "x")]) == 2
    assert not (tmp_path / "x").exists()
    assert "nonsense" in capsys.readouterr().err
