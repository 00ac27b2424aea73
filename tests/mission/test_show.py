"""`mission.show`: PNG rendering of graphs and policies, the CLI entry and the tree layout."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from matplotlib import colors
from matplotlib import image as mpimg
from matplotlib import pyplot as plt

from mission import show
from mission.graph import MissionGraph
from mission.pcctp import solve
from mission.policy import Policy, policy_document

# Start 0, targets 1 and 2; a pinch 0–1 (p 0.5) with a long detour 0–3–1, a windy 1–2.
GRAPH = {
    "name": "show-test",
    "n_nodes": 4,
    "start": 0,
    "targets": [1, 2],
    "xy": [[0.0, 0.0], [100.0, 0.0], [200.0, 50.0], [50.0, -150.0]],
    "edges": [
        {"u": 0, "v": 3, "length": 160.0},
        {"u": 3, "v": 1, "length": 160.0},
        {"u": 1, "v": 2, "length": 150.0},
    ],
    "stochastic_edges": [
        {"u": 0, "v": 1, "length": 100.0, "p_block": 0.5, "kind": "pinch"},
        {"u": 1, "v": 2, "length": 112.0, "p_block": 0.3, "kind": "windy"},
    ],
}


def rgb(png: Path) -> np.ndarray:
    img = mpimg.imread(png)
    return img[..., :3]


def count_near(img: np.ndarray, colour: str, tol: float = 0.08) -> int:
    target = np.array(colors.to_rgb(colour))
    return int((np.abs(img - target).max(axis=-1) < tol).sum())


@pytest.fixture
def graph_file(tmp_path: Path) -> Path:
    p = tmp_path / "t.graph.json"
    p.write_text(json.dumps(GRAPH))
    return p


@pytest.fixture
def policy_file(tmp_path: Path) -> Path:
    graph = MissionGraph.from_dict(GRAPH)
    p = tmp_path / "t.policy.json"
    p.write_text(json.dumps(policy_document(graph, solve(graph))))
    return p


def test_render_graph_png(graph_file: Path, tmp_path: Path) -> None:
    out = show.render(graph_file, tmp_path / "sub" / "g.png")
    assert out.stat().st_size > 0
    img = rgb(out)
    w, h = (round(v * show.DPI) for v in (8.5, 8.0))
    assert img.shape[:2] == (h, w)
    assert count_near(img, show.KIND_COLOURS["pinch"]) > 100  # the pinch edge
    assert count_near(img, show.KIND_COLOURS["windy"]) > 100  # the windy edge
    assert count_near(img, show.TARGET_COLOUR) > 50  # the target markers


def test_render_policy_png(policy_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "p.png"
    assert show.main([str(policy_file), "-o", str(out)]) == 0
    img = rgb(out)
    pol = Policy.load(policy_file)
    fig = show.figure_for(pol)
    w, h = (round(v * show.DPI) for v in fig.get_size_inches())
    plt.close(fig)
    assert img.shape[:2] == (h, w)
    assert w > h  # two panels side by side
    assert count_near(img, show.KIND_COLOURS["pinch"]) > 100
    assert count_near(img, show.TARGET_COLOUR) > 50


def pixel_at(img: np.ndarray, ax: object, x: float, y: float, r: int = 2) -> np.ndarray:
    """The pixels within r of the data point (x, y) of ``ax`` (after the figure is saved)."""
    px, py = ax.transData.transform((x, y))  # type: ignore[attr-defined]
    col, row = int(round(px)), int(round(img.shape[0] - py))
    return img[row - r : row + r + 1, col - r : col + r + 1].reshape(-1, 3)


def test_colours_where_the_pinch_and_targets_are(tmp_path: Path) -> None:
    graph = MissionGraph.from_dict(GRAPH)
    fig = show.figure_for(graph)
    png = tmp_path / "g.png"
    fig.savefig(png, dpi=show.DPI)
    img = rgb(png)
    ax = fig.axes[0]
    pinch = np.array(colors.to_rgb(show.KIND_COLOURS["pinch"]))
    red = np.array(colors.to_rgb(show.TARGET_COLOUR))
    # A fifth of the way along the pinch 0–1 (its label sits in the middle).
    near = pixel_at(img, ax, 20.0, 0.0)
    assert (np.abs(near - pinch).max(axis=1) < 0.08).any()
    for t in GRAPH["targets"]:
        near = pixel_at(img, ax, *GRAPH["xy"][t])
        assert (np.abs(near - red).max(axis=1) < 0.1).any(), t
    # Nowhere else on a deterministic-only stretch: the detour 0–3 is grey, not orange.
    near = pixel_at(img, ax, 25.0, -75.0)
    assert not (np.abs(near - pinch).max(axis=1) < 0.08).any()
    plt.close(fig)


def test_policy_detected_by_content(policy_file: Path, graph_file: Path) -> None:
    assert isinstance(show.load_any(policy_file), Policy)
    assert isinstance(show.load_any(graph_file), MissionGraph)


@pytest.mark.parametrize(
    "text",
    [
        "{not json",
        "[1, 2]",
        json.dumps({**GRAPH, "start": 9}),
        json.dumps({"graph": GRAPH, "nodes": []}),
    ],
)
def test_broken_file_exit_2_nothing_written(
    tmp_path: Path, text: str, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(text)
    out = tmp_path / "out" / "x.png"
    assert show.main([str(bad), "-o", str(out)]) == 2
    assert "asv mission show:" in capsys.readouterr().err
    assert not out.exists() and not out.parent.exists()


def test_missing_file_exit_2(tmp_path: Path) -> None:
    out = tmp_path / "x.png"
    assert show.main([str(tmp_path / "nope.json"), "-o", str(out)]) == 2
    assert not out.exists()


def test_raster_without_rasterio_is_a_clear_error(graph_file: Path, tmp_path: Path) -> None:
    try:
        import rasterio  # noqa: F401
    except ImportError:
        pass
    else:
        pytest.skip("rasterio is installed")
    out = tmp_path / "r.png"
    with pytest.raises(show.ShowError, match="rasterio"):
        show.render(graph_file, out, raster=tmp_path / "prob.tif")
    assert not out.exists()


def check_layout(root: int, succ: dict[int, list[int]]) -> dict[int, tuple[float, float]]:
    pos = show.tree_layout(root, succ)
    assert len(set(pos.values())) == len(pos)  # distinct positions
    for parent, kids in succ.items():
        for c in kids:
            assert pos[c][1] < pos[parent][1]  # every child below every parent
    return pos


def test_tree_layout_tree_and_shared_dag() -> None:
    tree = {0: [1, 2], 1: [3, 4], 2: [5], 3: [], 4: [], 5: []}
    pos = check_layout(0, tree)
    assert pos[3][0] < pos[4][0] < pos[5][0]  # leaves left to right in order
    assert pos[1][0] == pytest.approx((pos[3][0] + pos[4][0]) / 2)
    # A DAG: node 4 shared by 1 and a deeper node 3, so it sits below both.
    dag = {0: [1, 2], 1: [3, 4], 2: [4], 3: [4], 4: [5], 5: []}
    check_layout(0, dag)


def test_policy_layout_of_real_policy(policy_file: Path) -> None:
    pol = Policy.load(policy_file)
    pos = show.policy_layout(pol)
    assert set(pos) == set(pol.topological_order())
    check_layout(pol.root, {n: pol.successors(n) for n in pol.nodes})
    labels = {show.action_label(pol, n) for n, d in pol.nodes.items() if d["kind"] == "or"}
    assert "home" in labels and any(lab.startswith("try e") for lab in labels)


def test_lake_example_policy_layout(tmp_path: Path) -> None:
    lake = Path(__file__).resolve().parents[2] / "mission" / "examples" / "lake.graph.json"
    graph = MissionGraph.load(lake)
    pol = Policy.from_dict(policy_document(graph, solve(graph)))
    check_layout(pol.root, {n: pol.successors(n) for n in pol.nodes})


def test_graph_over_a_probability_raster(tmp_path: Path) -> None:
    """--raster draws the GeoTIFF underneath: the picture gains the raster's blues."""
    import numpy as np
    import rasterio
    from matplotlib import image as mpimg
    from rasterio.transform import from_origin

    from mission.graph import MissionGraph
    from mission.show import render

    tif = tmp_path / "prob.tif"
    prob = np.zeros((50, 50), np.float32)
    prob[10:40, 10:40] = 1.0  # a square lake of 300 m in a 500 m tile
    with rasterio.open(
        tif,
        "w",
        driver="GTiff",
        width=50,
        height=50,
        count=1,
        dtype="float32",
        crs="EPSG:32632",
        transform=from_origin(500000, 5200500, 10, 10),
    ) as dst:
        dst.write(prob, 1)
    g = MissionGraph.from_dict(
        {
            "n_nodes": 2,
            "start": 0,
            "targets": [1],
            "xy": [[500150.0, 5200150.0], [500350.0, 5200350.0]],
            "edges": [{"u": 0, "v": 1, "length": 283.0}],
            "stochastic_edges": [],
        }
    )
    gpath = tmp_path / "g.graph.json"
    g.save(gpath)
    plain, over = tmp_path / "plain.png", tmp_path / "over.png"
    render(gpath, plain)
    render(gpath, over, raster=tif)

    def blue_share(p: Path) -> float:
        img = mpimg.imread(p)[..., :3]
        return float(((img[..., 2] - img[..., 0]) > 0.12).mean())

    assert blue_share(over) > blue_share(plain) + 0.01
