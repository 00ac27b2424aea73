"""asv sim stereo: rendered side-by-side recordings (sim.stereo_video)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from sim.camera import StereoCamera
from sim.cli import main as sim_cli
from sim.scenario import load_scenario
from sim.world import build_world


def test_a_video_and_a_folder_hold_the_rendered_pairs(tmp_path: Path) -> None:
    pose = "165,736,180"  # sim/scenarios/shore.toml's boat
    video, folder = tmp_path / "s.mkv", tmp_path / "f"
    assert sim_cli(["stereo", "--n", "2", "--pose", pose, "-o", str(video)]) == 0
    assert sim_cli(["stereo", "--n", "2", "--pose", pose, "-o", str(folder)]) == 0
    doc = json.loads(Path(f"{video}.json").read_text())
    assert [f["i"] for f in doc["frames"]] == [0, 1] and doc["camera"]["width"] == 640
    assert doc["frames"][0]["yaw"] == np.pi
    cam = StereoCamera(build_world(load_scenario(None)))
    f = cam.render(165.0, 736.0, np.pi)
    want = np.concatenate([f.left, f.right], axis=1)
    cap = cv2.VideoCapture(str(video))
    ok, got = cap.read()
    cap.release()
    assert ok and got.shape == (360, 1280, 3)
    assert np.array_equal(got, want)  # FFV1: lossless
    png = cv2.imread(str(folder / "sbs_0001.png"))
    assert np.array_equal(png, want)
    assert json.loads((folder / "frames.json").read_text())["frames"][1]["x"] == 165.0


def test_refusals(tmp_path: Path, capsys) -> None:
    out = str(tmp_path / "x.mkv")
    assert sim_cli(["stereo", "--pose", "130,736,0", "-o", out]) == 2  # on land
    assert "on land" in capsys.readouterr().err
    assert sim_cli(["stereo", "--pose", "1,2", "-o", out]) == 2
    assert "X,Y,YAW_DEG" in capsys.readouterr().err
    assert sim_cli(["stereo", "--n", "0", "-o", out]) == 2
    f = tmp_path / "file.txt"
    f.write_text("keep")
    assert sim_cli(["stereo", "--n", "1", "-o", str(f)]) == 2
    assert f.read_text() == "keep" and not Path(out).exists()
