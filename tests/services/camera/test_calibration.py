"""Stereo calibration files and rectification (services/camera/calibration.py): the
vehicle description's ideal pinhole passes frames unchanged, YAML round trips, a ZED
factory file reads with OpenCV's sign conventions, broken files are refused naming the
file and the key, and a rotated, distorted rig rectifies onto common rows."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from common import vehicle
from common.fileio import NotRegularFileError
from services.camera.calibration import CalibrationError, StereoCalibration, load, save_yaml

# A made-up ZED 2i-like factory file: HD and VGA sections with values chosen here.
ZED_CONF = """\
[LEFT_CAM_HD]
cx=652.5
cy=361.25
fx=530.5
fy=530.25
k1=-0.041
k2=0.0102
p1=0.00031
p2=-0.00021
k3=-0.0047

[RIGHT_CAM_HD]
cx=648.0
cy=358.75
fx=531.0
fy=530.75
k1=-0.039
k2=0.0098
p1=-0.00011
p2=0.00017
k3=-0.0044

[LEFT_CAM_VGA]
cx=340.25
cy=190.5
fx=265.0
fy=264.5
k1=-0.04
k2=0.01
p1=0
p2=0
k3=0

[RIGHT_CAM_VGA]
cx=335.0
cy=186.0
fx=265.5
fy=265.0
k1=-0.04
k2=0.01
p1=0
p2=0
k3=0

[STEREO]
Baseline=119.8
TY=0.42
TZ=-0.31
CV_HD=0.0021
RX_HD=-0.0013
RZ_HD=0.0006
CV_VGA=0.0019
RX_VGA=-0.0011
RZ_VGA=0.0004

[MISC]
Sensor_ID=1
"""


def _zed(tmp_path: Path, text: str = ZED_CONF, name: str = "SN12345.conf") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _rig(distortion: bool = True) -> StereoCalibration:
    """A rig with a small known rotation, different eyes and some distortion."""
    k1 = np.array([[224.0, 0, 318.2], [0, 223.6, 181.1], [0, 0, 1]])
    k2 = np.array([[225.1, 0, 322.7], [0, 224.9, 177.4], [0, 0, 1]])
    d1 = np.array([-0.05, 0.011, 0.0006, -0.0004, -0.001]) if distortion else np.zeros(5)
    d2 = np.array([-0.047, 0.009, -0.0003, 0.0005, 0.0]) if distortion else np.zeros(5)
    rot, _ = cv2.Rodrigues(np.array([0.009, -0.014, 0.006]))
    return StereoCalibration(
        640, 360, k1, d1, k2, d2, rot, np.array([-0.12, 0.0021, -0.0013]), source="test rig"
    )


# --------------------------------------------------------------------------- ideal


@pytest.mark.parametrize("name", ["heron", "heron-sim"])
def test_the_ideal_calibration_passes_frames_unchanged_with_the_description_intrinsics(
    name: str,
) -> None:
    cam = vehicle.load(name).camera
    cal = StereoCalibration.ideal(cam)
    r = cal.rectifier(cam.width, cam.height)
    assert r.is_identity
    rng = np.random.default_rng(0)
    left = rng.integers(0, 255, (cam.height, cam.width, 3), dtype=np.uint8)
    right = rng.integers(0, 255, (cam.height, cam.width, 3), dtype=np.uint8)
    out_l, out_r = r.rectify(left, right)
    assert out_l is left and out_r is right
    want = {
        "width": cam.width,
        "height": cam.height,
        "fx": cam.fx,
        "fy": cam.fy,
        "cx": cam.cx,
        "cy": cam.cy,
        "baseline_m": cam.baseline_m,
    }
    assert r.intrinsics() == pytest.approx(want, rel=1e-12)
    assert set(r.intrinsics()) == set(want)
    assert cal.baseline_m == pytest.approx(cam.baseline_m)
    # Frames of another size are refused, naming both sizes.
    small = np.zeros((180, 320, 3), np.uint8)
    with pytest.raises(ValueError, match=rf"320x180.*{cam.width}x{cam.height}"):
        r.rectify(small, small)


def test_an_ideal_calibration_rectified_to_another_size_is_a_real_remap() -> None:
    cam = vehicle.load("heron").camera
    r = StereoCalibration.ideal(cam).rectifier(320, 180)
    assert not r.is_identity
    assert (r.width, r.height) == (320, 180)
    assert r.fx == pytest.approx(cam.fx / 2, rel=1e-9)
    assert r.baseline_m == pytest.approx(cam.baseline_m, rel=1e-9)
    img = np.zeros((360, 640), np.uint8)
    out_l, out_r = r.rectify(img, img)
    assert out_l.shape == out_r.shape == (180, 320)


def test_a_swapped_or_vertical_rig_is_refused() -> None:
    good = _rig()
    with pytest.raises(CalibrationError, match="right camera to the right"):
        StereoCalibration(640, 360, good.K1, good.D1, good.K2, good.D2, good.R, [0.12, 0, 0])
    with pytest.raises(CalibrationError, match="right camera to the right"):
        StereoCalibration(640, 360, good.K1, good.D1, good.K2, good.D2, good.R, [-0.01, 0.12, 0])


# --------------------------------------------------------------------------- YAML


def test_a_yaml_round_trip_keeps_every_number(tmp_path: Path) -> None:
    cal = _rig()
    cal = StereoCalibration(
        cal.width, cal.height, cal.K1, cal.D1, cal.K2, cal.D2, cal.R, cal.T, "run 7", 0.0731
    )
    out = tmp_path / "cal" / "stereo.yaml"
    errors = np.array([[0.05, 0.06], [0.07, 0.08]])
    save_yaml(cal, out, extra={"pair_names": ["a", "b"], "pair_errors_px": errors, "n": 2})
    assert sorted(os.listdir(out.parent)) == ["stereo.yaml"]  # no temporary file left
    back = load(out)
    assert (back.width, back.height) == (640, 360)
    for key in ("K1", "D1", "K2", "D2", "R", "T"):
        np.testing.assert_allclose(getattr(back, key), getattr(cal, key), rtol=1e-15, atol=0)
    assert back.rms_px == pytest.approx(0.0731, rel=1e-15)
    assert str(out) in back.source and "run 7" in back.source
    fs = cv2.FileStorage(str(out), cv2.FILE_STORAGE_READ)
    names = fs.getNode("pair_names")
    assert [names.at(i).string() for i in range(names.size())] == ["a", "b"]
    np.testing.assert_array_equal(fs.getNode("pair_errors_px").mat(), errors)
    assert fs.getNode("n").real() == 2
    assert fs.getNode("baseline_m").real() == pytest.approx(cal.baseline_m)
    fs.release()
    # The same rectification from the file as from the object.
    a, b = cal.rectifier(640, 360), back.rectifier(640, 360)
    np.testing.assert_allclose(a.P1, b.P1, rtol=1e-12)
    np.testing.assert_allclose(a.P2, b.P2, rtol=1e-12)
    # Loaded at half size: scaled.
    half = load(out, width=320, height=180)
    assert half.K1[0, 0] == pytest.approx(cal.K1[0, 0] / 2)


def test_an_ideal_calibration_stays_an_identity_through_a_file(tmp_path: Path) -> None:
    cam = vehicle.load("heron").camera
    p = save_yaml(StereoCalibration.ideal(cam), tmp_path / "ideal.yml")
    assert load(p).rectifier(cam.width, cam.height).is_identity


def test_save_refuses_a_folder_and_a_non_yaml_name(tmp_path: Path) -> None:
    cal = _rig()
    folder = tmp_path / "x.yaml"
    folder.mkdir()
    with pytest.raises(NotRegularFileError, match="folder"):
        save_yaml(cal, folder)
    with pytest.raises(ValueError, match=r"\.yaml or \.yml"):
        save_yaml(cal, tmp_path / "x.json")
    with pytest.raises(ValueError, match="not allowed"):
        save_yaml(cal, tmp_path / "y.yaml", extra={"K1": 3})
    assert not (tmp_path / "y.yaml").exists()


# --------------------------------------------------------------------------- ZED


def test_a_zed_file_loads_the_section_of_the_capture_size_in_opencv_conventions(
    tmp_path: Path,
) -> None:
    p = _zed(tmp_path)
    cal = load(p, width=1280, height=720)
    assert (cal.width, cal.height) == (1280, 720)
    np.testing.assert_array_equal(cal.K1, [[530.5, 0, 652.5], [0, 530.25, 361.25], [0, 0, 1]])
    np.testing.assert_array_equal(cal.K2, [[531.0, 0, 648.0], [0, 530.75, 358.75], [0, 0, 1]])
    np.testing.assert_array_equal(cal.D1, [-0.041, 0.0102, 0.00031, -0.00021, -0.0047])
    np.testing.assert_array_equal(cal.D2, [-0.039, 0.0098, -0.00011, 0.00017, -0.0044])
    # ZED: Baseline > 0 mm, right eye to the right; OpenCV: X2 = R X1 + T, T[0] = -B (m).
    np.testing.assert_allclose(cal.T, [-0.1198, -0.00042, 0.00031], rtol=1e-12)
    assert cal.baseline_m == pytest.approx(np.sqrt(0.1198**2 + 0.00042**2 + 0.00031**2))
    # R's small-angle form I + [w]x with w = (RX, CV, RZ): CV is the angle about y.
    rx, ry, rz = -0.0013, 0.0021, 0.0006
    skew = np.array([[0, -rz, ry], [rz, 0, -rx], [-ry, rx, 0]])
    np.testing.assert_allclose(cal.R, np.eye(3) + skew, atol=5e-6)
    assert "SN12345.conf" in cal.source and "HD" in cal.source
    # Rectified, the right camera is baseline_m to the right (a positive baseline).
    r = cal.rectifier(1280, 720)
    assert r.baseline_m == pytest.approx(cal.baseline_m, rel=1e-9)
    # The VGA section for a VGA capture (its own numbers, not HD's scaled).
    vga = load(p, width=672, height=376)
    np.testing.assert_array_equal(vga.K1, [[265.0, 0, 340.25], [0, 264.5, 190.5], [0, 0, 1]])
    assert vga.R[0, 2] == pytest.approx(0.0019, abs=1e-6)
    # scaled() halves the focal lengths; principal points scale as pixel centres.
    half = cal.scaled(640, 360)
    assert (half.width, half.height) == (640, 360)
    assert half.K1[0, 0] == 530.5 / 2 and half.K1[1, 1] == 530.25 / 2
    assert half.K1[0, 2] == pytest.approx((652.5 + 0.5) / 2 - 0.5)
    assert half.K2[1, 2] == pytest.approx((358.75 + 0.5) / 2 - 0.5)
    np.testing.assert_array_equal(half.D1, cal.D1)
    np.testing.assert_array_equal(half.T, cal.T)


def test_a_zed_file_refuses_a_size_it_has_no_section_for(tmp_path: Path) -> None:
    p = _zed(tmp_path)
    with pytest.raises(CalibrationError, match=r"SN12345\.conf.*640x360.*HD 1280x720, VGA 672x376"):
        load(p, width=640, height=360)
    with pytest.raises(CalibrationError, match=r"SN12345\.conf.*give the per-eye capture width"):
        load(p)


def test_scaling_to_another_aspect_ratio_is_refused(tmp_path: Path) -> None:
    cal = load(_zed(tmp_path), width=1280, height=720)
    with pytest.raises(CalibrationError, match="aspect ratio"):
        cal.scaled(672, 376)  # the ZED's VGA is not HD shrunk: 1280/672 != 720/376


# --------------------------------------------------------------------------- broken


def _yaml(**nodes: str) -> str:
    """An OpenCV YAML calibration text; a node given as "" is left out."""
    mat = "!!opencv-matrix\n   rows: {r}\n   cols: {c}\n   dt: d\n   data: [ {d} ]"
    defaults = {
        "image_width": "640",
        "image_height": "360",
        "K1": mat.format(r=3, c=3, d="224., 0., 319.5, 0., 224., 179.5, 0., 0., 1."),
        "D1": mat.format(r=1, c=5, d="0., 0., 0., 0., 0."),
        "K2": mat.format(r=3, c=3, d="224., 0., 319.5, 0., 224., 179.5, 0., 0., 1."),
        "D2": mat.format(r=1, c=5, d="0., 0., 0., 0., 0."),
        "R": mat.format(r=3, c=3, d="1., 0., 0., 0., 1., 0., 0., 0., 1."),
        "T": mat.format(r=3, c=1, d="-0.12, 0., 0."),
    }
    defaults.update(nodes)
    body = "".join(f"{k}: {v}\n" for k, v in defaults.items() if v)
    return "%YAML:1.0\n---\n" + body


def test_the_hand_written_yaml_is_valid(tmp_path: Path) -> None:
    p = tmp_path / "ok.yaml"
    p.write_text(_yaml())
    assert load(p).rectifier(640, 360).is_identity


_MAT = "!!opencv-matrix\n   rows: {r}\n   cols: {c}\n   dt: d\n   data: [ {d} ]"


@pytest.mark.parametrize(
    "name, text, needle",
    [
        ("a.yaml", _yaml(K2=""), "missing K2"),
        ("b.yaml", _yaml(image_width="", T=""), "missing image_width, T"),
        (
            "c.yaml",
            _yaml(D1=_MAT.format(r=1, c=5, d=".nan, 0., 0., 0., 0.")),
            "D1 has a non-finite",
        ),
        (
            "d.yaml",
            _yaml(K1=_MAT.format(r=3, c=2, d="1., 0., 0., 1., 0., 0.")),
            "K1 must be 3x3, got 3x2",
        ),
        (
            "e.yaml",
            _yaml(T=_MAT.format(r=2, c=1, d="-0.12, 0.")),
            "T must be 3 values, got 2 values",
        ),
        ("f.yaml", _yaml(D2=_MAT.format(r=1, c=3, d="0., 0., 0.")), "D2 must be a vector of 4, 5"),
        ("g.yaml", _yaml(image_height="180.5"), "image_height must be a positive integer"),
        ("h.yaml", _yaml(R='"identity"'), "R is not an !!opencv-matrix"),
        (
            "i.yaml",
            _yaml(R=_MAT.format(r=3, c=3, d="1., 0., 0., 0., 2., 0., 0., 0., 1.")),
            "R is not a rotation",
        ),
        ("j.yaml", "this is not a calibration\n", "not an OpenCV FileStorage"),
        ("empty.yaml", "", "the calibration file is empty"),
        ("k.yml", "a: [1, 2\nb: }\n", "not an OpenCV FileStorage"),
        ("l.xml", "<opencv_storage><K1>oops", "not an OpenCV FileStorage"),
        ("SN1.conf", ZED_CONF.replace("fx=530.5\n", ""), r"missing \[LEFT_CAM_HD\] fx"),
        (
            "SN2.conf",
            ZED_CONF.replace("fy=530.75", "fy=5a0.75"),
            r"\[RIGHT_CAM_HD\] fy = '5a0.75' is not a number",
        ),
        (
            "SN3.conf",
            ZED_CONF.replace("k2=0.0102", "k2=nan"),
            r"\[LEFT_CAM_HD\] k2 = 'nan' is not finite",
        ),
        ("SN4.conf", ZED_CONF.replace("RZ_HD=0.0006\n", ""), r"missing \[STEREO\] RZ_HD"),
        ("SN5.conf", ZED_CONF.replace("Baseline=119.8\n", ""), r"missing \[STEREO\] Baseline"),
        (
            "SN6.conf",
            ZED_CONF.replace("Baseline=119.8", "Baseline=-119.8"),
            "Baseline = -119.8 mm must be > 0",
        ),
        ("SN7.conf", ZED_CONF.split("[STEREO]")[0], r"missing the \[STEREO\] section"),
        ("SN8.conf", "fx=1\nfy=2\n", "not a ZED calibration file"),
        ("SN9.conf", "[LEFT_CAM_4K]\nfx=1\n[RIGHT_CAM_4K]\nfx=1\n", "no \\[LEFT_CAM_<RES>\\]"),
        ("cal.txt", "whatever", "unsupported calibration file type '.txt'"),
    ],
)
def test_broken_files_are_refused_naming_the_file_and_the_key(
    tmp_path: Path, name: str, text: str, needle: str
) -> None:
    p = tmp_path / name
    p.write_text(text)
    with pytest.raises(CalibrationError, match=needle) as e:
        load(p, width=1280, height=720) if name.endswith(".conf") else load(p)
    assert str(e.value).startswith(f"{p}:"), str(e.value)


def test_a_missing_file_is_refused(tmp_path: Path) -> None:
    with pytest.raises(CalibrationError, match=r"nope\.yaml: no such calibration file"):
        load(tmp_path / "nope.yaml")


# --------------------------------------------------------------------------- rectify


def _scene(n: int = 60, seed: int = 1) -> np.ndarray:
    """Points in front of the rig, 2-30 m away, spread over the view (left camera, m)."""
    rng = np.random.default_rng(seed)
    z = rng.uniform(2.0, 30.0, n)
    x = rng.uniform(-1.0, 1.0, n) * z * 1.1  # within about +-48 deg
    y = rng.uniform(-0.6, 0.6, n) * z
    return np.column_stack([x, y, z])


def _project(cal: StereoCalibration, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pl, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), cal.K1, cal.D1)
    pr, _ = cv2.projectPoints(pts, cv2.Rodrigues(cal.R)[0], cal.T, cal.K2, cal.D2)
    return pl.reshape(-1, 2), pr.reshape(-1, 2)


def test_rectified_corresponding_points_share_a_row_and_give_the_right_depth() -> None:
    cal = _rig()
    r = cal.rectifier(640, 360)
    assert not r.is_identity
    pts = _scene()
    pl, pr = _project(cal, pts)
    ql = cv2.undistortPoints(pl.reshape(-1, 1, 2), cal.K1, cal.D1, R=r.R1, P=r.P1).reshape(-1, 2)
    qr = cv2.undistortPoints(pr.reshape(-1, 1, 2), cal.K2, cal.D2, R=r.R2, P=r.P2).reshape(-1, 2)
    # Before: the rotation and TY/TZ put the same point on different rows.
    assert np.abs(pl[:, 1] - pr[:, 1]).max() > 1.0
    # After: the same row, and depth from disparity is the points' depth in the rectified
    # left frame (Z = fx B / d with the rectifier's own fx and baseline).
    assert np.abs(ql[:, 1] - qr[:, 1]).max() < 0.1
    z_rect = (pts @ r.R1.T)[:, 2]
    z_disp = r.fx * r.baseline_m / (ql[:, 0] - qr[:, 0])
    np.testing.assert_allclose(z_disp, z_rect, rtol=1e-4)
    # And the rectified left pixel is the pinhole projection with (fx, fy, cx, cy).
    xr = pts @ r.R1.T
    np.testing.assert_allclose(ql[:, 0], r.fx * xr[:, 0] / xr[:, 2] + r.cx, atol=1e-3)
    np.testing.assert_allclose(ql[:, 1], r.fy * xr[:, 1] / xr[:, 2] + r.cy, atol=1e-3)


def _blobs(shape: tuple[int, int], centres: np.ndarray, sigma: float = 1.6) -> np.ndarray:
    """Gaussian spots (peak 220 on 20) at sub-pixel ``centres`` (u, v)."""
    h, w = shape
    img = np.full((h, w), 20.0)
    vv, uu = np.mgrid[0:h, 0:w]
    for u, v in centres:
        u0, v0 = int(round(u)), int(round(v))
        sl = (slice(max(v0 - 8, 0), v0 + 9), slice(max(u0 - 8, 0), u0 + 9))
        img[sl] += 200.0 * np.exp(-((uu[sl] - u) ** 2 + (vv[sl] - v) ** 2) / (2 * sigma**2))
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _centroid(img: np.ndarray, u: float, v: float, half: int = 5) -> tuple[float, float]:
    u0, v0 = int(round(u)), int(round(v))
    patch = img[v0 - half : v0 + half + 1, u0 - half : u0 + half + 1].astype(float) - 20.0
    patch = np.clip(patch, 0, None)
    vv, uu = np.mgrid[v0 - half : v0 + half + 1, u0 - half : u0 + half + 1]
    return float((patch * uu).sum() / patch.sum()), float((patch * vv).sum() / patch.sum())


def _apart(*points: np.ndarray, gap: float = 16.0) -> np.ndarray:
    """Indices of a greedy subset of the points at least ``gap`` px from each other in
    every one of the images given (so no two spots overlap)."""
    keep: list[int] = []
    for i in range(len(points[0])):
        if all(np.linalg.norm(p[keep] - p[i], axis=1).min(initial=1e9) >= gap for p in points):
            keep.append(i)
    return np.array(keep, dtype=int)


def test_rectified_images_put_a_scenes_spots_on_the_same_rows() -> None:
    cal = _rig()
    r = cal.rectifier(640, 360)
    pts = _scene(80, seed=3)
    pl, pr = _project(cal, pts)
    ql = cv2.undistortPoints(pl.reshape(-1, 1, 2), cal.K1, cal.D1, R=r.R1, P=r.P1).reshape(-1, 2)
    qr = cv2.undistortPoints(pr.reshape(-1, 1, 2), cal.K2, cal.D2, R=r.R2, P=r.P2).reshape(-1, 2)
    allp = np.hstack([pl, pr, ql, qr]).reshape(-1, 4, 2)
    inside = np.flatnonzero(
        (allp[..., 0].min(1) > 10)
        & (allp[..., 0].max(1) < 630)
        & (allp[..., 1].min(1) > 10)
        & (allp[..., 1].max(1) < 350)
    )
    sel = inside[_apart(pl[inside], pr[inside], ql[inside], qr[inside])]
    assert len(sel) >= 20
    left, right = r.rectify(_blobs((360, 640), pl[sel]), _blobs((360, 640), pr[sel]))
    assert left.shape == right.shape == (360, 640) and left.dtype == np.uint8
    found_l = np.array([_centroid(left, u, v) for u, v in ql[sel]])
    found_r = np.array([_centroid(right, u, v) for u, v in qr[sel]])
    dy = found_l[:, 1] - found_r[:, 1]
    print(f"rectified spot row difference: max {np.abs(dy).max():.3f} px over {len(dy)} spots")
    # Unrectified, the same spots are rows apart; rectified, on the same row.
    assert np.abs(pl[sel, 1] - pr[sel, 1]).max() > 1.0
    assert np.abs(dy).max() < 0.1
    # Where the spots land is where the rectifier's geometry says (fixed-point maps: 1/32 px).
    assert np.abs(found_l - ql[sel]).max() < 0.1
    assert np.abs(found_r - qr[sel]).max() < 0.1
