"""sim.campaign.world: a randomized mission drawn from a seed (issue 25, first part).

Two missions are drawn once for the module (about a second each); the checks read them
back through the simulator's and the planner's own loaders."""

from __future__ import annotations

import itertools
import json
import math
import shutil
from dataclasses import replace
from pathlib import Path

import networkx as nx
import numpy as np
import pytest
from scipy import ndimage

from common.geo import Origin
from mission.graph import Edge, MissionGraph
from mission.policy import Policy
from sim.campaign import world as cw
from sim.campaign.world import (
    MISSION_FILE,
    MissionSpec,
    WorldConfig,
    WorldError,
    draw_mission,
    load_mission,
)
from sim.scenario import load_scenario
from sim.world import Grid, World, _seg_dist, build_world

SEEDS = (2, 6)  # 2 targets with the strait open; 3 targets with it blocked (default config)


@pytest.fixture(scope="module")
def drawn(tmp_path_factory: pytest.TempPathFactory) -> dict[int, MissionSpec]:
    root = tmp_path_factory.mktemp("campaign")
    return {s: draw_mission(root, s) for s in SEEDS}


@pytest.fixture(scope="module")
def worlds(drawn: dict[int, MissionSpec]) -> dict[int, World]:
    return {s: build_world(load_scenario(spec.scenario)) for s, spec in drawn.items()}


def test_the_folder_holds_every_file_and_the_spec_loads_back(
    drawn: dict[int, MissionSpec],
) -> None:
    for seed, spec in drawn.items():
        assert spec.mission_id == f"random-{seed:05d}" and spec.dir.name == spec.mission_id
        for p in (spec.graph, spec.policy, spec.scenario, spec.raster, spec.dir / MISSION_FILE):
            assert p.is_file() and p.parent == spec.dir, p
        assert load_mission(spec.dir) == spec
        assert MissionSpec.from_json(json.loads(json.dumps(spec.to_json()))) == spec
        lo, hi = WorldConfig().res_m
        assert WorldConfig().size_px * lo <= spec.lake_extent_m <= WorldConfig().size_px * hi


def test_the_scenario_loads_and_its_world_builds_with_the_drawn_truth(
    drawn: dict[int, MissionSpec], worlds: dict[int, World]
) -> None:
    for seed, spec in drawn.items():
        sc = load_scenario(spec.scenario)
        g = MissionGraph.load(spec.graph)
        assert sorted(spec.truth) == list(range(g.k)) and g.k >= 1
        assert sc.edges.blocked == [i for i, s in spec.truth.items() if s == "U"]
        assert sc.edges.open == [i for i, s in spec.truth.items() if s == "T"]
        assert worlds[seed].blocked == {i: s == "U" for i, s in spec.truth.items()}
        assert [o.kind for o in sc.obstacle] == [o["kind"] for o in spec.obstacles]
        assert len(worlds[seed].rocks) == sum(o["kind"] == "rock" for o in spec.obstacles)
    assert {s for spec in drawn.values() for s in spec.truth.values()} == {"T", "U"}


def _surface_distance(o: dict, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    if o["kind"] == "log":
        h = 0.5 * o["length_m"]
        c, s = math.cos(math.radians(o["yaw_deg"])), math.sin(math.radians(o["yaw_deg"]))
        d = _seg_dist(x, y, o["x"] - h * c, o["y"] - h * s, o["x"] + h * c, o["y"] + h * s)
    else:
        d = np.hypot(x - o["x"], y - o["y"])
    return d - o["radius_m"]


def test_obstacles_lie_in_water_clear_of_the_start_and_the_targets(
    drawn: dict[int, MissionSpec], worlds: dict[int, World]
) -> None:
    cfg = WorldConfig()
    kinds = set()
    for seed, spec in drawn.items():
        w = worlds[seed]
        g = w.graph
        assert spec.obstacles, "nothing scattered"
        key = np.asarray(g.xy)[[g.start, *g.targets]]
        for o in spec.obstacles:
            kinds.add((o["kind"], o.get("top_m", 0) > 0))
            assert w.is_water(np.array([o["x"]]), np.array([o["y"]]))[0], o
            assert _surface_distance(o, key[:, 0], key[:, 1]).min() >= cfg.min_clear_m, o
            if o["kind"] == "rock":  # wholly in water
                a = np.linspace(0, 2 * math.pi, 16, endpoint=False)
                px, py = o["x"] + o["radius_m"] * np.cos(a), o["y"] + o["radius_m"] * np.sin(a)
                assert w.is_water(px, py).all(), o
    assert ("rock", False) in kinds and ("rock", True) in kinds  # submerged and breaking


def _region(labels: np.ndarray, gr: Grid, x: float, y: float) -> int:
    """The commonest region label within 5 cells of (x, y) (1 m cells)."""
    r, c = int(y - gr.y0), int(x - gr.x0)
    win = labels[r - 5 : r + 6, c - 5 : c + 6]
    return int(np.bincount(win[win > 0]).argmax())


def test_the_obstacles_leave_an_opening_to_every_reachable_target(
    drawn: dict[int, MissionSpec], worlds: dict[int, World]
) -> None:
    """On the built world's cells: water minus every rock (however deep) and log, eroded
    by a little less than half the opening the rule keeps (a cell of slack), still joins
    the start to every target the truth leaves reachable."""
    cfg = WorldConfig()
    half = 0.5 * cfg.min_gap_radii * 1.0 - 1.0  # heron-sim's clearance radius: 1 m
    for seed, spec in drawn.items():
        w = worlds[seed]
        gr, g = w.grid, w.graph
        h, wd = gr.water.shape
        X, Y = np.meshgrid(gr.x0 + (np.arange(wd) + 0.5), gr.y0 + (np.arange(h) + 0.5))
        solid = w.solid(X.ravel(), Y.ravel(), draft=100.0).reshape(h, wd)
        assert solid.sum() > (~gr.water).sum()  # the obstacles are in it
        labels, _ = ndimage.label(ndimage.distance_transform_edt(~solid) >= half + 0.5)
        open_ids = [i for i, v in spec.truth.items() if v == "T"]
        reach = nx.node_connected_component(g.to_networkx(open_ids), g.start)
        home = _region(labels, gr, *g.xy[g.start])
        for t in g.targets:
            if t in reach:
                assert _region(labels, gr, *g.xy[t]) == home, (seed, t)


def test_the_policy_file_loads_with_the_specs_expected_cost(drawn: dict[int, MissionSpec]) -> None:
    for spec in drawn.values():
        pol = Policy.load(spec.policy)
        assert pol.expected_cost == spec.expected_cost_m
        assert pol.lower_bound == pol.expected_cost  # solved exactly
        assert pol.graph == MissionGraph.load(spec.graph)


def _brute_force_optimum(g: MissionGraph, truth: dict[int, str]) -> tuple[float, int]:
    """Shortest closed walk start -> every reachable target -> start, over all orders."""
    nxg = nx.Graph()
    nxg.add_nodes_from(range(g.n_nodes))
    links = list(g.edges) + [e for i, e in enumerate(g.stochastic_edges) if truth[i] == "T"]
    for e in links:
        if not nxg.has_edge(e.u, e.v) or nxg[e.u][e.v]["w"] > e.length:
            nxg.add_edge(e.u, e.v, w=e.length)
    d = dict(nx.all_pairs_dijkstra_path_length(nxg, weight="w"))
    ts = [t for t in g.targets if t in d[g.start]]
    best = 0.0 if not ts else math.inf
    for order in itertools.permutations(ts):
        walk = [g.start, *order, g.start]
        best = min(best, sum(d[a][b] for a, b in itertools.pairwise(walk)))
    return best, len(ts)


def test_the_optimum_is_the_brute_force_tour_of_the_true_graph(
    drawn: dict[int, MissionSpec],
) -> None:
    for spec in drawn.values():
        g = MissionGraph.load(spec.graph)
        best, reachable = _brute_force_optimum(g, spec.truth)
        assert spec.optimum_m == pytest.approx(best, abs=1e-6)
        assert spec.targets_reachable == reachable
    # the blocked strait cut a target off in one of them
    assert any(s.targets_reachable < s.n_targets for s in drawn.values())


def test_same_seed_same_files_other_seed_other_files(
    drawn: dict[int, MissionSpec], tmp_path: Path
) -> None:
    a = drawn[SEEDS[0]]
    again = draw_mission(tmp_path, SEEDS[0])
    for name in ("scenario", "graph"):
        assert getattr(again, name).read_bytes() == getattr(a, name).read_bytes(), name
    assert again.raster.read_bytes() == a.raster.read_bytes()
    assert {**again.to_json(), "dir": ""} == {**a.to_json(), "dir": ""}
    assert drawn[SEEDS[1]].scenario.read_bytes() != a.scenario.read_bytes()


def test_a_failed_redraw_raises_world_error_and_leaves_no_mission(
    drawn: dict[int, MissionSpec], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    seed = SEEDS[0]
    copy = tmp_path / drawn[seed].mission_id
    shutil.copytree(drawn[seed].dir, copy)
    assert load_mission(copy) is not None

    def broken(*args: object, **kwargs: object) -> None:
        raise RuntimeError("solver exploded")

    monkeypatch.setattr(cw, "solve", broken)
    with pytest.raises(WorldError, match=rf"seed {seed}: solve failed: .*solver exploded") as e:
        draw_mission(tmp_path, seed)
    assert (e.value.seed, e.value.step) == (seed, "solve")
    assert not (copy / MISSION_FILE).exists() and load_mission(copy) is None


def test_a_config_the_synth_refuses_fails_at_its_step(tmp_path: Path) -> None:
    with pytest.raises(WorldError, match=r"seed 3: synth failed: .*even"):
        draw_mission(tmp_path, 3, cfg=WorldConfig(size_px=121))
    assert load_mission(tmp_path / "random-00003") is None


@pytest.mark.parametrize(
    "bad",
    [{"res_m": (6.0, 2.0)}, {"n_targets": (0, 2)}, {"rocks_per_km": -1.0}, {"tries": 0}],
)
def test_world_config_refuses_values_out_of_their_domain(bad: dict) -> None:
    with pytest.raises(ValueError, match=next(iter(bad))):
        WorldConfig(**bad)


def test_load_mission_is_none_for_a_folder_without_a_good_spec(tmp_path: Path) -> None:
    assert load_mission(tmp_path) is None
    (tmp_path / MISSION_FILE).write_text("{not json")
    assert load_mission(tmp_path) is None


def _channel_world() -> World:
    """Two 40 x 40 m pools joined by a 6 m wide, 20 m long channel (1 m cells)."""
    water = np.zeros((60, 120), bool)
    water[10:50, 0:40] = True
    water[10:50, 60:100] = True
    water[27:33, 40:60] = True  # y 27..33 m: 6 m wide
    grid = Grid(0.0, 0.0, 1.0, water, water.astype(np.float32))
    g = MissionGraph(
        n_nodes=2,
        start=0,
        targets=(1,),
        edges=(Edge(0, 1, 80.0),),
        stochastic_edges=(),
        xy=np.array([[20.0, 30.0], [80.0, 30.0]]),
    )
    return World(g, Origin(47.0, 9.0), grid, {})


def test_an_obstacle_may_not_close_a_passage() -> None:
    w = _channel_world()
    space = cw._Space(w, 2.0, np.asarray(w.graph.xy))  # 4 m openings must stay

    def rock(x: float, y: float, r: float) -> bool:
        return space.add(lambda X, Y: np.hypot(X - x, Y - y) - r, (x - r, y - r, x + r, y + r))

    assert not rock(50.0, 30.0, 1.0)  # leaves 2 m each side of it
    assert rock(50.0, 27.5, 0.5)  # 5 m left open above it
    assert not rock(50.0, 31.5, 0.6)  # 2.9 m between the two: shut
    assert rock(20.0, 20.0, 2.0)  # open water
    assert space.groups[0] == space.groups[1] != 0


def test_the_channel_slope_makes_the_middle_of_a_narrow_channel_deep_enough() -> None:
    w = _channel_world()  # the channel: 6 m wide (y 27..33 m), the pools 40 m
    cfg = WorldConfig()  # channel_depth_m 2.5, bathymetry_slope 0.08
    hugging = np.array([[20.0, 28.0], [80.0, 28.0]])  # 1 m off the channel's south bank
    s = cw.channel_slope(cfg, w, [hugging])
    # the channel's middle, 3 m from either bank, is at least 2.5 m deep; a cell's
    # discretisation makes it deeper, never shallower
    assert 3.0 * s >= cfg.channel_depth_m
    assert 2.5 * s <= cfg.channel_depth_m * 1.01
    in_pool = np.array([[10.0, 30.0], [30.0, 30.0]])  # the pool's middle is 20 m off shore
    assert cw.channel_slope(cfg, w, [in_pool]) == pytest.approx(2.5 / 20.0, rel=0.05)
    assert cw.channel_slope(replace(cfg, channel_depth_m=1.0), w, [in_pool]) == 0.08
    assert cw.channel_slope(cfg, w, []) == 0.08


def test_an_open_strait_is_deep_enough_in_its_middle_a_closed_one_keeps_the_slope(
    drawn: dict[int, MissionSpec], worlds: dict[int, World]
) -> None:
    cfg = WorldConfig()
    for s, spec in drawn.items():
        slope = load_scenario(spec.scenario).bathymetry.slope
        w = worlds[s]
        g = w.graph
        opened = [i for i, v in spec.truth.items() if v == "T"]
        if not opened:
            assert slope == cfg.bathymetry_slope
            continue
        for i in opened:
            p = cw._line(g, g.stochastic_edges[i])
            mid = 0.5 * (p[0] + p[-1])
            t = (p[-1] - p[0]) / np.hypot(*(p[-1] - p[0]))
            o = np.arange(-30.0, 30.0, 0.25)
            x, y = mid[0] - o * t[1], mid[1] + o * t[0]  # across the strait's middle
            assert w.depth(x, y).max() >= cfg.channel_depth_m - 1e-6
        assert slope > cfg.bathymetry_slope


def test_a_blocked_straits_shoal_closes_it_and_leaves_its_ends_in_water(
    tmp_path: Path,
) -> None:
    """Campaign random-01001 (quick set, 2.5 m cells): the shoal's disc was centred on the
    farthest water within 30 m of the strait's middle - in the basin beside the short
    strait - and buried the pinch's end node, so the boat could not reach it."""
    spec = draw_mission(tmp_path, 1001, cfg=WorldConfig(res_m=(2.5, 2.5), n_targets=(2, 2)))
    assert spec.truth == {0: "U"}
    w = build_world(load_scenario(spec.scenario))
    g = w.graph
    assert g.xy is not None
    e = g.stochastic_edges[0]
    ends = np.asarray(g.xy, float)[[e.u, e.v]]
    assert w.is_water(ends[:, 0], ends[:, 1]).all()
    lab, _ = ndimage.label(w.grid.water)
    (r0, r1), (c0, c1), _ = w.grid.index(ends[:, 0], ends[:, 1])
    assert lab[r0, c0] != lab[r1, c1]  # still closed
