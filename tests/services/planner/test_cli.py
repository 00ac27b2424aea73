"""``asv planner plan``: one offline Lateral BIT* plan from a grid file and a path file — the
one-line JSON, free / blocked / detour grids, refused inputs (exit 2, nothing written) and
the PNG."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import asv_cli
from services.planner.cli import JSON_KEYS, main
from services.planner.collision import Grid
from services.planner.files import save_grid_npz

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
PATH = [[5.0, 30.0], [30.0, 30.0], [55.0, 32.0]]


def _grid(tmp_path: Path, prob: np.ndarray, name: str = "grid.npz") -> Path:
    return save_grid_npz(tmp_path / name, Grid(0.0, 0.0, 0.5, prob))


def _free() -> np.ndarray:
    return np.zeros((120, 120), np.uint8)  # 60 m × 60 m of free water at 0.5 m


def _path(tmp_path: Path, obj: object | None = None, name: str = "path.json") -> Path:
    p = tmp_path / name
    if obj is None:
        obj = {"points": PATH, "start": [5.0, 30.0, 0.0], "edge_id": -1}
    p.write_text(json.dumps(obj) if not isinstance(obj, str) else obj)
    return p


def _config(tmp_path: Path) -> Path:
    cfg = tmp_path / "planner.toml"
    cfg.write_text("[planner]\nimprove_s = 0.05\nfirst_solution_s = 2.0\n")
    return cfg


def _run_json(capsys: pytest.CaptureFixture[str], argv: list[str]) -> dict:
    assert main(["plan", *argv, "--json"]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert len(lines) == 1, out
    obj = json.loads(lines[0])
    assert set(JSON_KEYS) <= set(obj), obj
    return obj


def _dist_to_polyline(pts: np.ndarray, poly: np.ndarray) -> np.ndarray:
    a, b = poly[:-1], poly[1:]
    d = b - a
    t = ((pts[:, None] - a[None]) * d[None]).sum(-1) / (d * d).sum(-1)[None]
    foot = a[None] + np.clip(t, 0, 1)[..., None] * d[None]
    return np.hypot(*(pts[:, None] - foot).transpose(2, 0, 1)).min(axis=1)


def test_free_grid_gives_the_global_path(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    grid, path = _grid(tmp_path, _free()), _path(tmp_path)
    obj = _run_json(capsys, ["--grid", str(grid), "--path", str(path)])
    assert obj["feasible"] is True and obj["trivial"] is True
    assert obj["first_solution_ms"] is None and obj["planning_ms"] >= 0
    pts = np.asarray(obj["points"], float)
    poly = np.asarray(PATH)
    assert pts.shape[1] == 2 and len(pts) >= len(PATH)
    assert _dist_to_polyline(pts, poly).max() < 0.1
    assert np.hypot(*(pts[0] - poly[0])) < 0.1 and np.hypot(*(pts[-1] - poly[-1])) < 0.1
    length = np.hypot(*np.diff(poly, axis=0).T).sum()
    assert obj["cost"] == pytest.approx(length, abs=0.1)


def test_wall_across_is_infeasible(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    # x = 30..31 m over the whole grid's height, y -40..100 m: wider than the widest window
    # (100 m about the path at y = 30 m)
    prob = np.zeros((280, 120), np.uint8)
    prob[:, 60:62] = 255
    grid = save_grid_npz(tmp_path / "grid.npz", Grid(0.0, -40.0, 0.5, prob))
    obj = _run_json(capsys, ["--grid", str(grid), "--path", str(_path(tmp_path))])
    assert obj["feasible"] is False
    assert obj["cost"] is None and obj["points"] == []
    assert obj["reason"]


def test_obstacle_on_the_path_is_avoided_and_drawn(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    prob = _free()
    prob[56:66, 46:54] = 255  # a 4 m × 5 m rock on the path near x = 25 m
    grid, path, png = _grid(tmp_path, prob), _path(tmp_path), tmp_path / "out" / "plan.png"
    argv = ["--grid", str(grid), "--path", str(path), "--config", str(_config(tmp_path))]
    obj = _run_json(capsys, [*argv, "--seed", "7", "-o", str(png)])
    assert obj["feasible"] is True and obj["trivial"] is False
    assert obj["first_solution_ms"] is not None and obj["cost"] > 0
    pts = np.asarray(obj["points"], float)
    cells = np.floor(pts / 0.5).astype(int)
    assert not (prob[cells[:, 1], cells[:, 0]] == 255).any()  # no point in the rock
    data = png.read_bytes()
    assert data[:8] == PNG_MAGIC and len(data) > 10_000
    with Image.open(png) as im:
        assert im.format == "PNG" and min(im.size) >= 300
    assert not [p for p in png.parent.iterdir() if p.name != "plan.png"]  # no temp left


def test_human_line_and_infeasible_png(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    prob = np.zeros((280, 120), np.uint8)  # y -40..100 m: the wall spans the widest window
    prob[:, 60:62] = 255
    grid = save_grid_npz(tmp_path / "grid.npz", Grid(0.0, -40.0, 0.5, prob))
    png = tmp_path / "plan.png"
    argv = ["plan", "--grid", str(grid), "--path", str(_path(tmp_path))]
    assert main([*argv, "-o", str(png)]) == 0
    out = capsys.readouterr().out.strip()
    assert "\n" not in out and out.startswith("infeasible:") and str(png) in out
    assert png.read_bytes()[:8] == PNG_MAGIC  # an infeasible plan still draws
    assert main(argv[:-4] + ["--grid", str(_grid(tmp_path, _free(), "f.npz"))] + argv[3:]) == 0
    out = capsys.readouterr().out.strip()
    assert out.startswith("feasible:") and "trivial" in out and "points" in out


def test_asv_planner_group(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert "planner" in asv_cli.GROUPS and "planner" in (asv_cli.__doc__ or "")
    argv = ["--grid", str(_grid(tmp_path, _free())), "--path", str(_path(tmp_path)), "--json"]
    assert asv_cli.main(["planner", "plan", *argv]) == 0
    assert json.loads(capsys.readouterr().out)["feasible"] is True
    assert main([]) == 2


@pytest.mark.parametrize(
    ("which", "content", "problem"),
    [
        ("path", "{not json", "not JSON"),
        ("path", {"points": PATH}, "missing key 'start'"),
        ("path", {"points": [[0, 0]], "start": [0, 0, 0]}, "at least 2 points"),
        ("grid", np.zeros((120, 120), np.float32), "dtype uint8"),
        ("grid", b"not a zip", "not an .npz"),
        ("grid", None, "cannot read"),
    ],
)
def test_malformed_files_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture, which: str, content: object, problem: str
) -> None:
    grid, path = _grid(tmp_path, _free()), _path(tmp_path)
    if which == "path":
        path = _path(tmp_path, content, "bad.json")
    elif isinstance(content, np.ndarray):
        grid = tmp_path / "bad.npz"
        np.savez(grid, origin_x=0.0, origin_y=0.0, resolution=0.5, prob=content)
    elif isinstance(content, bytes):
        grid = tmp_path / "bad.npz"
        grid.write_bytes(content)
    else:
        grid = tmp_path / "missing.npz"
    png = tmp_path / "plan.png"
    assert main(["plan", "--grid", str(grid), "--path", str(path), "-o", str(png), "--json"]) == 2
    cap = capsys.readouterr()
    assert cap.out == ""
    bad = grid if which == "grid" else path
    assert cap.err.startswith("asv planner plan: ") and str(bad) in cap.err, cap.err
    assert problem in cap.err, cap.err
    assert not png.exists()


@pytest.mark.parametrize(
    ("toml", "extra", "problem"),
    [
        ("[planner\nseed = 1\n", [], "not valid TOML"),
        ("[planner]\nno_such_key = 1\n", [], "no_such_key"),
        ("[planner]\ninitial_samples = 0\n", [], "initial_samples"),
        ("", ["--vehicle-description", "no-such-boat"], "no-such-boat"),
    ],
)
def test_refused_config_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture, toml: str, extra: list[str], problem: str
) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text(toml)
    png = tmp_path / "plan.png"
    argv = ["plan", "--grid", str(_grid(tmp_path, _free())), "--path", str(_path(tmp_path))]
    assert main([*argv, "--config", str(cfg), "-o", str(png), *extra]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err.startswith("asv planner plan: ")
    assert problem in cap.err, cap.err
    assert not png.exists()
