"""The inputs of ``asv planner plan``: GRID.npz and PATH.json round-trip, and every malformed
file is refused with a :class:`PlanFileError` naming the file and the problem."""

from __future__ import annotations

import io
import json
import re
from pathlib import Path

import numpy as np
import pytest

from services.planner.collision import Grid
from services.planner.files import (
    PathFile,
    PlanFileError,
    load_grid_npz,
    load_path_json,
    parse_path,
    save_grid_npz,
)


def _grid() -> Grid:
    prob = np.full((7, 11), 128, np.uint8)  # H=7 rows (north), W=11 cols (east)
    prob[2, 3:6] = 255
    prob[4:, :] = 0
    return Grid(origin_x=-12.5, origin_y=30.25, resolution=0.5, prob=prob)


def _fields() -> dict[str, np.ndarray]:
    g = _grid()
    return {
        "origin_x": np.float64(g.origin_x),
        "origin_y": np.float64(g.origin_y),
        "resolution": np.float64(g.resolution),
        "prob": g.prob,
    }


def _npz(path: Path, **arrays: object) -> Path:
    np.savez(path, **arrays)
    return path


def _refused_grid(path: Path, problem: str) -> str:
    with pytest.raises(PlanFileError) as info:
        load_grid_npz(path)
    text = str(info.value)
    assert text.startswith(str(path)), text
    assert re.search(problem, text), text
    return text


# --- GRID.npz ----------------------------------------------------------------------------


def test_grid_round_trip(tmp_path: Path) -> None:
    g = _grid()
    out = save_grid_npz(tmp_path / "sub" / "grid.npz", g)
    assert out == tmp_path / "sub" / "grid.npz"
    assert [p.name for p in out.parent.iterdir()] == ["grid.npz"]  # atomic: no temp left
    back = load_grid_npz(out)
    assert isinstance(back, Grid)
    assert (back.origin_x, back.origin_y, back.resolution) == (-12.5, 30.25, 0.5)
    assert back.prob.dtype == np.uint8 and back.prob.shape == (7, 11)
    np.testing.assert_array_equal(back.prob, g.prob)
    with np.load(out) as z:  # the layout itself, for other readers
        assert sorted(z.files) == ["origin_x", "origin_y", "prob", "resolution"]
        assert z["origin_x"].shape == () and z["prob"].dtype == np.uint8


def test_grid_extra_keys_and_integer_scalars_are_accepted(tmp_path: Path) -> None:
    f = _fields() | {"origin_x": np.int64(-12), "width": np.int64(11), "note": np.array("x")}
    back = load_grid_npz(_npz(tmp_path / "g.npz", **f))
    assert back.origin_x == -12.0 and isinstance(back.origin_x, float)
    np.testing.assert_array_equal(back.prob, _grid().prob)


def test_save_replaces_an_existing_file(tmp_path: Path) -> None:
    p = tmp_path / "g.npz"
    p.write_bytes(b"old")
    save_grid_npz(p, _grid())
    assert load_grid_npz(p).prob.shape == (7, 11)


@pytest.mark.parametrize("key", ["origin_x", "origin_y", "resolution", "prob"])
def test_grid_missing_key(tmp_path: Path, key: str) -> None:
    f = _fields()
    del f[key]
    _refused_grid(_npz(tmp_path / "g.npz", **f), rf"missing key\(s\) {key}\b")


def test_grid_prob_wrong_dtype(tmp_path: Path) -> None:
    f = _fields() | {"prob": _grid().prob.astype(np.float32)}
    _refused_grid(_npz(tmp_path / "g.npz", **f), r"prob must have dtype uint8, got float32")


@pytest.mark.parametrize("shape", [(77,), (7, 11, 1), (0, 11)])
def test_grid_prob_wrong_shape(tmp_path: Path, shape: tuple[int, ...]) -> None:
    f = _fields() | {"prob": np.zeros(shape, np.uint8)}
    _refused_grid(_npz(tmp_path / "g.npz", **f), re.escape(f"H×W array, got shape {shape}"))


def test_grid_scalar_with_a_shape(tmp_path: Path) -> None:
    f = _fields() | {"origin_y": np.array([1.0, 2.0])}
    _refused_grid(_npz(tmp_path / "g.npz", **f), r"origin_y must be a scalar, got shape \(2,\)")


def test_grid_scalar_not_a_number(tmp_path: Path) -> None:
    f = _fields() | {"resolution": np.array("0.5")}
    _refused_grid(_npz(tmp_path / "g.npz", **f), r"resolution must be a real number")


@pytest.mark.parametrize("key", ["origin_x", "origin_y", "resolution"])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_grid_scalar_not_finite(tmp_path: Path, key: str, bad: float) -> None:
    f = _fields() | {key: np.float64(bad)}
    _refused_grid(_npz(tmp_path / "g.npz", **f), rf"{key} is not finite")


@pytest.mark.parametrize("res", [0.0, -0.5])
def test_grid_resolution_not_positive(tmp_path: Path, res: float) -> None:
    f = _fields() | {"resolution": np.float64(res)}
    _refused_grid(_npz(tmp_path / "g.npz", **f), r"resolution must be > 0 m")


def test_grid_file_not_a_zip(tmp_path: Path) -> None:
    p = tmp_path / "g.npz"
    p.write_text("origin_x = 0\n")
    _refused_grid(p, r"not an \.npz file \(not a zip archive\)")


def test_grid_file_is_a_single_npy(tmp_path: Path) -> None:
    p = tmp_path / "g.npz"
    with p.open("wb") as f:
        np.save(f, _grid().prob)
    _refused_grid(p, r"not an \.npz file \(it is a single \.npy array\)")


def test_grid_file_empty(tmp_path: Path) -> None:
    p = tmp_path / "g.npz"
    p.write_bytes(b"")
    _refused_grid(p, r"not an \.npz file \(the file is empty\)")


def test_grid_file_truncated(tmp_path: Path) -> None:
    buf = io.BytesIO()
    np.savez(buf, **_fields())
    p = tmp_path / "g.npz"
    p.write_bytes(buf.getvalue()[:200])
    _refused_grid(p, r"not a readable \.npz file")


def test_grid_pickled_array_is_not_loaded(tmp_path: Path) -> None:
    f = _fields() | {"prob": np.array([[object()]], dtype=object)}
    _refused_grid(_npz(tmp_path / "g.npz", **f), r"not a readable \.npz file \(.*pickle")


def test_grid_file_missing(tmp_path: Path) -> None:
    _refused_grid(tmp_path / "nope.npz", r"cannot read \(No such file")


def test_save_refuses_an_invalid_grid_and_writes_nothing(tmp_path: Path) -> None:
    p = tmp_path / "g.npz"
    bad = Grid(origin_x=0.0, origin_y=0.0, resolution=0.0, prob=_grid().prob)
    with pytest.raises(PlanFileError, match=r"g\.npz: resolution must be > 0 m"):
        save_grid_npz(p, bad)
    assert not p.exists() and not list(tmp_path.iterdir())


# --- PATH.json ---------------------------------------------------------------------------


def _write(tmp_path: Path, obj: object) -> Path:
    p = tmp_path / "path.json"
    p.write_text(obj if isinstance(obj, str) else json.dumps(obj))
    return p


GOOD = {"points": [[0, 0], [10.5, 2.0], [20, 5]], "start": [0.5, -1.0, 0.3], "edge_id": 2}


def test_path_round_trip(tmp_path: Path) -> None:
    pf = load_path_json(_write(tmp_path, GOOD | {"action_id": "a3"}))  # extra keys ignored
    assert isinstance(pf, PathFile)
    assert pf.points.dtype == np.float64 and pf.points.shape == (3, 2)
    np.testing.assert_array_equal(pf.points, np.array(GOOD["points"], float))
    assert pf.start == (0.5, -1.0, 0.3) and all(isinstance(v, float) for v in pf.start)
    assert pf.edge_id == 2


def test_path_edge_id_defaults_to_minus_one(tmp_path: Path) -> None:
    obj = {k: v for k, v in GOOD.items() if k != "edge_id"}
    assert load_path_json(_write(tmp_path, obj)).edge_id == -1
    assert parse_path(GOOD | {"edge_id": -1}).edge_id == -1


@pytest.mark.parametrize(
    ("content", "problem"),
    [
        ("{not json", r"not JSON \(Expecting property name .* at line 1 col 2\)"),
        ("", r"not JSON \(Expecting value"),
        ([GOOD], r"must be a JSON object, got list"),
        ({"start": [0, 0, 0]}, r"missing key 'points'"),
        ({"points": [[0, 0], [1, 0]]}, r"missing key 'start'"),
        (GOOD | {"points": {"x": [0, 1]}}, r"points must be a list of \[x, y\]"),
        (GOOD | {"points": []}, r"at least 2 points, got 0"),
        (GOOD | {"points": [[1, 2]]}, r"at least 2 points, got 1"),
        (GOOD | {"points": [[0, 0], [1, 2, 3]]}, r"points\[1\] must be a list of 2 numbers"),
        (GOOD | {"points": [[0, 0], 5]}, r"points\[1\] must be a list of 2 numbers"),
        (GOOD | {"points": [[0, 0], ["1", 2]]}, r"points\[1\] must hold numbers only"),
        (GOOD | {"points": [[True, 0], [1, 2]]}, r"points\[0\] must hold numbers only"),
        (GOOD | {"points": [[0, 0], [None, 2]]}, r"points\[1\] must hold numbers only"),
        (
            '{"points": [[0, 0], [NaN, 1]], "start": [0, 0, 0]}',
            r"points\[1\] is not finite",
        ),
        (
            '{"points": [[0, 0], [1e999, 1]], "start": [0, 0, 0]}',
            r"points\[1\] is not finite",
        ),
        (GOOD | {"points": [[3, 4], [3, 4], [3, 4]]}, r"zero-length path \(all 3 points"),
        (GOOD | {"start": [0, 0]}, r"start \[x, y, yaw\] must be a list of 3 numbers"),
        (GOOD | {"start": "origin"}, r"start \[x, y, yaw\] must be a list of 3 numbers"),
        (GOOD | {"start": [0, 0, "east"]}, r"start \[x, y, yaw\] must hold numbers only"),
        (
            '{"points": [[0, 0], [1, 1]], "start": [0, 0, Infinity]}',
            r"start \[x, y, yaw\] is not finite",
        ),
        (GOOD | {"edge_id": 1.0}, r"edge_id must be an integer, got 1\.0"),
        (GOOD | {"edge_id": True}, r"edge_id must be an integer, got True"),
        (GOOD | {"edge_id": "3"}, r"edge_id must be an integer, got '3'"),
        (GOOD | {"edge_id": -2}, r"edge_id must be >= -1, got -2"),
    ],
)
def test_path_malformed(tmp_path: Path, content: object, problem: str) -> None:
    p = _write(tmp_path, content)
    with pytest.raises(PlanFileError) as info:
        load_path_json(p)
    text = str(info.value)
    assert text.startswith(f"{p}: "), text
    assert re.search(problem, text), text


def test_path_not_utf8(tmp_path: Path) -> None:
    p = tmp_path / "path.json"
    p.write_bytes(b"\xff\xfe{}")
    with pytest.raises(PlanFileError, match=r"path\.json: not JSON \(not UTF-8 text"):
        load_path_json(p)


def test_path_file_missing(tmp_path: Path) -> None:
    with pytest.raises(PlanFileError, match=r"nope\.json: cannot read \(No such file"):
        load_path_json(tmp_path / "nope.json")


def test_plan_file_error_is_a_value_error() -> None:
    assert issubclass(PlanFileError, ValueError)
    with pytest.raises(ValueError, match=r"^PATH\.json: missing key 'points'"):
        parse_path({}, where="PATH.json")
