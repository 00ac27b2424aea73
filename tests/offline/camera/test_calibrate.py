"""``asv camera calibrate`` on exact renders of a checkerboard seen by a known rig (the
Heron's 640 x 360, 110 deg camera with a little distortion, 0.12 m baseline, a small
rotation between the eyes): the calibration recovers the baseline within 2 % and the focal
length within 1 % (issue 24's acceptance), rectifies a held-out pair onto common rows, and
the CLI refuses what it cannot use with one line and exit 2."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from support.checkerboard import BoardSpec, Rig, random_poses, render, render_pairs

from offline.camera.calibrate import Board, calibrate, find_corners
from offline.camera.cli import InputError, find_inputs, iter_pairs, main
from services.camera.calibration import CalibrationError, StereoCalibration, load

N_PAIRS = 15
SPEC = BoardSpec(9, 6, 0.1)
BOARD = Board(9, 6, 0.1)
Pairs = list[tuple[np.ndarray, np.ndarray]]


@pytest.fixture(scope="module")
def rig() -> Rig:
    return Rig.heron(distortion=True)


@pytest.fixture(scope="module")
def pairs(rig: Rig) -> Pairs:
    return render_pairs(rig, SPEC, N_PAIRS, seed=0, ss=3)


def _named(pairs: Pairs) -> list[tuple[str, np.ndarray, np.ndarray]]:
    return [(f"pair{i:02d}", left, right) for i, (left, right) in enumerate(pairs)]


def _errors(rig: Rig, cal: StereoCalibration) -> dict[str, float]:
    """Relative errors (%) of the recovered focal lengths and baseline."""
    return {
        "fx_left": 100 * (cal.K1[0, 0] / rig.K1[0, 0] - 1),
        "fy_left": 100 * (cal.K1[1, 1] / rig.K1[1, 1] - 1),
        "fx_right": 100 * (cal.K2[0, 0] / rig.K2[0, 0] - 1),
        "baseline": 100 * (cal.baseline_m / rig.baseline_m - 1),
    }


def test_the_renders_are_the_rig_the_corner_finder_sees(rig: Rig) -> None:
    # The renderer's geometry: detected corners sit where the pinhole + distortion model
    # projects the board's corners (so the calibration below is checked against truth).
    (rvec, tvec), *_ = random_poses(rig, SPEC, 1, seed=5)
    img = render(rig, SPEC, rvec, tvec, ss=3)
    found = find_corners(img, BOARD)
    assert found is not None
    truth, _ = cv2.projectPoints(BOARD.object_points(), rvec, tvec, rig.K1, rig.D1)
    found, truth = found.reshape(-1, 2), truth.reshape(-1, 2)
    if np.linalg.norm(found[0] - truth[0]) > np.linalg.norm(found[-1] - truth[0]):
        found = found[::-1]
    err = np.linalg.norm(found - truth, axis=1)
    assert np.sqrt((err**2).mean()) < 0.2 and err.max() < 0.6


def test_calibration_recovers_the_rig(rig: Rig, pairs: Pairs) -> None:
    res = calibrate(_named(pairs), BOARD)
    cal = res.calibration
    err = _errors(rig, cal)
    fixed = _errors(rig, calibrate(_named(pairs), BOARD, intrinsic_guess=False).calibration)
    print(
        f"\nrecovered from {res.used} of {res.total} pairs, RMS {cal.rms_px:.3f} px: "
        + ", ".join(f"{k} {v:+.3f} %" for k, v in err.items())
        + "\n(CALIB_FIX_INTRINSIC instead: "
        + ", ".join(f"{k} {v:+.3f} %" for k, v in fixed.items())
        + ")"
    )
    assert abs(err["baseline"]) < 2.0
    assert abs(err["fx_left"]) < 1.0 and abs(err["fy_left"]) < 1.0 and abs(err["fx_right"]) < 1.0
    assert res.total == N_PAIRS and 10 <= res.used <= N_PAIRS
    assert cal.rms_px is not None and cal.rms_px < 0.3
    assert (cal.width, cal.height) == (rig.width, rig.height)
    # The pose between the eyes: T along -x (right eye to the right), R within 0.2 deg.
    assert cal.T[0] < 0
    dr = np.degrees(np.linalg.norm(cv2.Rodrigues(cal.R @ rig.R.T)[0]))
    assert dr < 0.2
    # Per-pair statistics: the used pairs have both errors, the others none.
    for p in res.pairs:
        assert p.used == (p.error_left_px is not None and p.error_right_px is not None)
    assert max(p.error_left_px for p in res.pairs if p.used) < 0.5


def test_the_calibration_rectifies_a_held_out_pair_onto_common_rows(
    rig: Rig,
    pairs: Pairs,
) -> None:
    cal = calibrate(_named(pairs), BOARD).calibration
    r = cal.rectifier(rig.width, rig.height)
    rows = []
    for rvec, tvec in random_poses(rig, SPEC, 3, seed=99):
        left = render(rig, SPEC, rvec, tvec, right=False, ss=3, seed=1)
        right = render(rig, SPEC, rvec, tvec, right=True, ss=3, seed=2)
        cl, cr = find_corners(left, BOARD), find_corners(right, BOARD)
        if cl is None or cr is None:
            continue
        if float((cl[-1, 0] - cl[0, 0]) @ (cr[-1, 0] - cr[0, 0])) < 0:
            cr = cr[::-1]
        ql = cv2.undistortPoints(cl, cal.K1, cal.D1, R=r.R1, P=r.P1).reshape(-1, 2)
        qr = cv2.undistortPoints(cr, cal.K2, cal.D2, R=r.R2, P=r.P2).reshape(-1, 2)
        rows.append(ql[:, 1] - qr[:, 1])
    assert rows, "no held-out pair was detected"
    dy = np.concatenate(rows)
    rms = float(np.sqrt((dy**2).mean()))
    print(f"\nheld-out row difference: RMS {rms:.3f} px, max {np.abs(dy).max():.3f} px")
    assert rms < 0.2 and np.abs(dy).max() < 0.5


def test_too_few_pairs_are_refused_saying_how_many_were_found(pairs: Pairs) -> None:
    blank = [
        (f"b{i}", np.full((360, 640), 128, np.uint8), np.full((360, 640), 128, np.uint8))
        for i in range(12)
    ]
    with pytest.raises(CalibrationError, match="found in both images of 0 of 12 pairs"):
        calibrate(blank, BOARD)
    with pytest.raises(CalibrationError, match=rf"of {N_PAIRS} pairs; at least 30 are needed"):
        calibrate(_named(pairs), BOARD, min_pairs=30)
    odd = [("a", *pairs[0]), ("b", pairs[1][0][:, :320], pairs[1][1][:, :320])]
    with pytest.raises(CalibrationError, match="b: the left image is 320x360"):
        calibrate(odd, BOARD)


def test_square_or_tiny_boards_are_refused() -> None:
    with pytest.raises(ValueError, match="ambiguous"):
        Board(7, 7, 0.03)
    with pytest.raises(ValueError, match="at least 3x3"):
        Board(2, 5, 0.03)
    with pytest.raises(ValueError, match="> 0 m"):
        Board(9, 6, 0.0)


# --------------------------------------------------------------------------- inputs


def _write(folder: Path, name: str, img: np.ndarray) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(folder / name), img)


def test_pairs_are_matched_by_id_in_natural_order_and_thinned(tmp_path: Path) -> None:
    for i in (1, 2, 10):
        _write(tmp_path, f"left_{i}.png", np.full((8, 12), i, np.uint8))
        _write(tmp_path, f"right_{i}.jpg", np.full((8, 12), 100 + i, np.uint8))
    _write(tmp_path, "notes.png", np.zeros((4, 4), np.uint8))
    inputs = find_inputs(tmp_path)
    assert inputs.kind == "pairs" and inputs.ignored == 1
    assert [i for i, _, _ in inputs.items] == ["1", "2", "10"]
    got = list(iter_pairs(inputs, every=2))
    assert [n for n, _, _ in got] == ["1", "10"]
    assert got[1][1][0, 0] == 10 and abs(int(got[1][2][0, 0]) - 110) <= 2  # JPEG
    assert inputs.count(every=2) == 2
    _write(tmp_path, "left_11.png", np.zeros((8, 12), np.uint8))
    with pytest.raises(InputError, match=r"1 image\(s\) without their other eye \(left_11.png\)"):
        find_inputs(tmp_path)


def test_side_by_side_images_are_split_into_halves(tmp_path: Path) -> None:
    img = np.hstack([np.full((6, 10), 30, np.uint8), np.full((6, 10), 200, np.uint8)])
    _write(tmp_path, "a.png", img)
    inputs = find_inputs(tmp_path)
    assert inputs.kind == "side-by-side"
    ((name, left, right),) = list(iter_pairs(inputs))
    assert name == "a" and left.shape == right.shape == (6, 10)
    assert (left == 30).all() and (right == 200).all()
    _write(tmp_path, "b.png", np.zeros((6, 21), np.uint8))
    with pytest.raises(InputError, match="b.png: 21 px wide is not a side-by-side"):
        list(iter_pairs(find_inputs(tmp_path)))


def test_a_side_by_side_video_gives_every_kth_frame(tmp_path: Path) -> None:
    path = tmp_path / "board.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 5, (64, 16))
    if not writer.isOpened():
        pytest.skip("this OpenCV build cannot write MJPG video")
    for i in range(6):
        frame = np.zeros((16, 64, 3), np.uint8)
        frame[:, :32] = 40 * i
        frame[:, 32:] = 250 - 40 * i
        writer.write(frame)
    writer.release()
    inputs = find_inputs(path)
    assert inputs.kind == "video"
    got = list(iter_pairs(inputs, every=2))
    assert [n for n, _, _ in got] == ["frame 0", "frame 2", "frame 4"]
    for (_, left, right), i in zip(got, (0, 2, 4), strict=True):
        assert left.shape == right.shape == (16, 32)
        assert (
            abs(float(left.mean()) - 40 * i) < 6 and abs(float(right.mean()) - (250 - 40 * i)) < 6
        )


# --------------------------------------------------------------------------- CLI


def test_the_cli_writes_a_calibration_that_loads_back(
    tmp_path: Path,
    rig: Rig,
    pairs: Pairs,
    capsys: pytest.CaptureFixture[str],
) -> None:
    folder = tmp_path / "shots"
    for i, (left, right) in enumerate(pairs):
        _write(
            folder, f"sbs_{i:02d}.png", cv2.cvtColor(np.hstack([left, right]), cv2.COLOR_GRAY2BGR)
        )
    out = tmp_path / "out" / "stereo.yaml"
    argv = ["calibrate", str(folder), "--board", "9x6", "--square", "0.1", "-o", str(out)]
    assert main(argv) == 0
    cap = capsys.readouterr()
    assert "pairs" in cap.err  # the progress bar
    cal = load(out)
    err = _errors(rig, cal)
    print("\nCLI calibration: " + ", ".join(f"{k} {v:+.3f} %" for k, v in err.items()))
    assert abs(err["baseline"]) < 2.0 and abs(err["fx_left"]) < 1.0
    assert f"baseline {cal.baseline_m:.4f} m" in cap.out
    assert f"fx {cal.K1[0, 0]:.2f} px" in cap.out
    assert f"RMS reprojection error {cal.rms_px:.3f} px" in cap.out
    fs = cv2.FileStorage(str(out), cv2.FILE_STORAGE_READ)
    used, total = int(fs.getNode("pairs_used").real()), int(fs.getNode("pairs_total").real())
    errors = fs.getNode("pair_errors_px").mat()
    n_names = fs.getNode("pair_names").size()
    fs.release()
    assert total == N_PAIRS and f"found in {used} of {total} pairs" in cap.out
    assert errors.shape == (used, 2) and n_names == used
    assert cal.rectifier(640, 360).baseline_m == pytest.approx(cal.baseline_m, rel=0.01)


def _refusal(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0, err
    assert err.startswith("asv camera calibrate: ")
    return err


def test_the_cli_refuses_a_folder_of_blank_images(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for i in range(11):
        _write(tmp_path / "blank", f"{i}.png", np.full((360, 1280, 3), 200, np.uint8))
    out = tmp_path / "s.yaml"
    args = ["calibrate", str(tmp_path / "blank"), "--board", "9x6", "--square", "0.025"]
    err = _refusal([*args, "-o", str(out), "--no-progress"], capsys)
    assert "found in both images of 0 of 11 pairs" in err
    assert not out.exists()


@pytest.mark.parametrize(
    "case, needle",
    [
        ("missing", "no such folder or video file"),
        ("empty", "no images in"),
        ("board", "--board '9by6' is not COLSxROWS"),
        ("square-board", "ambiguous"),
        ("square", "--square must be a side length > 0 m"),
        ("out-folder", "it is a folder"),
        ("out-json", "written as .yaml or .yml"),
        ("min-pairs", "--min-pairs must be >= 3"),
        ("every", "--every must be >= 1"),
        ("not-video", "neither a folder of images nor a video file"),
    ],
)
def test_the_cli_refuses_bad_arguments_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str, needle: str
) -> None:
    (tmp_path / "empty").mkdir()
    (tmp_path / "folder.yaml").mkdir()
    (tmp_path / "notes.txt").write_text("x")
    images = {"missing": "nope", "empty": "empty", "not-video": "notes.txt"}.get(case, "empty")
    board = {"board": "9by6", "square-board": "7x7"}.get(case, "9x6")
    square = "0" if case == "square" else "0.025"
    out = {"out-folder": "folder.yaml", "out-json": "s.json"}.get(case, "s.yaml")
    argv = ["calibrate", str(tmp_path / images), "--board", board, "--square", square]
    argv += ["-o", str(tmp_path / out), "--no-progress"]
    argv += {"min-pairs": ["--min-pairs", "2"], "every": ["--every", "0"]}.get(case, [])
    assert needle in _refusal(argv, capsys)
