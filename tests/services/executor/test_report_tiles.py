"""report.png over base-map tiles (services/executor/report.py ``tiles=``) and
``asv executor report --tiles``: a small state folder of the ``support.executor_policies``
TINY policy (origin 43 N, 79 W) with a known track, and an MBTiles whose tiles covering it
(found with ``mercantile``) are all one colour no other part of the figure uses."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import cv2
import mercantile
import numpy as np
import pymap3d
import pytest
from support.executor_policies import ORIGIN, tiny, write_policy

from common.mbtiles import MBTiles
from mission.policy import Policy
from services.executor import statefile
from services.executor.cli import main as cli_main
from services.executor.report import (
    REPORT_JSON,
    REPORT_PNG,
    figure,
    load_record,
    summarise,
    write_report,
)
from services.executor.walker import Walker

MAGENTA = (255, 0, 255)  # RGB of every tile
TRACK = [(0.0, 0.0, 0.0), (10.0, 0.0, -40.0), (20.0, 10.0, -40.0), (30.0, 10.0, 5.0)]
INSIDE = (3.7, -23.3)  # ENU m: inside the track's loop, off every line, grid line and label
ATTRIBUTION = "© test tiles"


def state_folder(d: Path, doc: dict[str, Any] | None = None) -> Path:
    pp = write_policy(d / "tiny.policy.json", doc)
    w = Walker(Policy.load(pp))
    w.start(0.0)
    state = {"policy_path": str(pp), "walker": w.snapshot(30.0), "saved_t": 30.0}
    statefile.save(d / "state.json", state, statefile.policy_hash(pp))
    (d / "track.csv").write_text(
        "stamp,x,y\n" + "".join(f"{t},{x},{y}\n" for t, x, y in TRACK), encoding="utf-8"
    )
    return d


def magenta_tiles(path: Path, z: int = 17) -> Path:
    """Every zoom-``z`` tile within 200 m of the origin, magenta."""
    lat, lon, _ = pymap3d.enu2geodetic(
        np.array([-200.0, 200.0]),
        np.array([-200.0, 200.0]),
        0.0,
        ORIGIN["lat0"],
        ORIGIN["lon0"],
        0.0,
    )
    img = np.empty((256, 256, 3), np.uint8)
    img[:] = MAGENTA[::-1]
    data = cv2.imencode(".png", img)[1].tobytes()
    with MBTiles(path, "w") as mb:
        for t in mercantile.tiles(lon[0], lat[0], lon[1], lat[1], [z]):
            mb.put(t.z, t.x, t.y, data)
        mb.set_metadata(format="png", attribution=ATTRIBUTION)
    return path


def is_magenta(rgb: np.ndarray) -> np.ndarray:
    r, g, b = (rgb[..., i].astype(int) for i in range(3))
    return (r > 200) & (b > 200) & (g < 60)


def png_rgb(p: Path) -> np.ndarray:
    return cv2.cvtColor(cv2.imread(str(p), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def inside_pixel(d: Path, tiles: Path | None) -> tuple[int, int]:
    """The (row, col) of ``INSIDE`` in report.png, from matplotlib's own transform of the
    same figure drawn again (same size, dpi and layout)."""
    rec = load_record(d)
    fig = figure(rec, summarise(rec), tiles)
    fig.canvas.draw()
    ax = fig.axes[0]
    x, y = ax.transData.transform(INSIDE)
    assert any(t.get_text() == ATTRIBUTION for t in ax.texts) == (tiles is not None)
    h = fig.canvas.get_width_height()[1]
    import matplotlib.pyplot as plt

    plt.close(fig)
    return int(round(h - y)), int(round(x))


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    d = tmp_path / "state"
    d.mkdir()
    return state_folder(d)


def test_the_track_is_drawn_over_the_tiles(folder: Path, tmp_path: Path) -> None:
    tiles = magenta_tiles(tmp_path / "lake.mbtiles")
    write_report(folder, tiles=tiles)
    img = png_rgb(folder / REPORT_PNG)
    row, col = inside_pixel(folder, tiles)
    assert is_magenta(img[row - 1 : row + 2, col - 1 : col + 2]).all()
    # the tiles fill the axes: a good part of the picture, and the track is drawn over them
    assert is_magenta(img).mean() > 0.1
    blue = (img[..., 2] > 150) & (img[..., 0] < 80) & (img[..., 1] < 100)
    assert blue.sum() > 100


def test_without_usable_tiles_the_report_is_drawn_as_before(
    folder: Path, tmp_path: Path, caplog: Any
) -> None:
    write_report(folder)
    plain = png_rgb(folder / REPORT_PNG)
    assert not is_magenta(plain).any()
    broken = tmp_path / "broken.mbtiles"
    broken.write_bytes(b"no sqlite here" * 100)
    (folder / REPORT_PNG).unlink()
    with caplog.at_level(logging.WARNING, logger="asv.executor"):
        out = write_report(folder, tiles=broken)
    assert out["png"].exists() and "broken.mbtiles" in caplog.text
    assert np.array_equal(png_rgb(folder / REPORT_PNG), plain)


def test_a_graph_without_origin_gets_no_base_map(tmp_path: Path, caplog: Any) -> None:
    doc = tiny()
    del doc["graph"]["origin"]
    d = state_folder(tmp_path, doc)
    tiles = magenta_tiles(tmp_path / "lake.mbtiles")
    with caplog.at_level(logging.WARNING, logger="asv.executor"):
        write_report(d, tiles=tiles)
    assert "origin" in caplog.text
    assert not is_magenta(png_rgb(d / REPORT_PNG)).any()


def test_cli_tiles(folder: Path, tmp_path: Path, capsys: Any) -> None:
    for bad in (tmp_path / "absent.mbtiles", tmp_path / "junk.mbtiles"):
        if bad.name == "junk.mbtiles":
            bad.write_bytes(b"SQLite format 3\0" + bytes(range(256)) * 8)
        assert cli_main(["report", str(folder), "--tiles", str(bad)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "--tiles" in err and bad.name in err
        assert not (folder / REPORT_JSON).exists() and not (folder / REPORT_PNG).exists()
    tiles = magenta_tiles(tmp_path / "lake.mbtiles")
    assert cli_main(["report", str(folder), "--tiles", str(tiles)]) == 0
    capsys.readouterr()
    assert is_magenta(png_rgb(folder / REPORT_PNG)).mean() > 0.1
