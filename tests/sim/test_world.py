"""The simulator's true world (sim/world.py), scenarios and faults."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from common.config import ConfigError
from mission.graph import MissionGraph
from sim.faults import FaultTimeline
from sim.scenario import FaultSpec, load_scenario
from sim.world import EXAMPLE_GRAPH, Wind, build_world, sample_edge_states


@pytest.fixture(scope="module")
def world():
    return build_world(load_scenario())


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


def test_example_world_matches_its_graph(world) -> None:
    g = world.graph
    assert g.n_nodes == MissionGraph.load(EXAMPLE_GRAPH).n_nodes
    # Every node of the graph and every sample of every deterministic path is on water.
    assert world.is_water(g.xy[:, 0], g.xy[:, 1]).all()
    for e in g.edges:
        p = np.asarray(e.path)
        t = np.linspace(0, 1, 50)[:, None]
        for a, b in zip(p[:-1], p[1:], strict=True):
            q = a * (1 - t) + b * t
            assert world.is_water(q[:, 0], q[:, 1]).all()
    # Far outside the raster is land; the start has some depth; depth is 0 on land.
    assert not world.is_water(1e5, 1e5)
    sx, sy, _ = world.start_pose()
    assert world.depth(sx, sy) > 0
    land = ~world.grid.water
    assert np.all(world.grid.depth[land] == 0)


def test_bathymetry_shoals_towards_shore(world) -> None:
    sc = world.scenario.bathymetry
    d = world.grid.depth
    assert float(d.max()) == pytest.approx(sc.max_depth_m, abs=1e-3)
    # Moving north from the start (near the south shore), depth grows and then saturates.
    sx, sy, _ = world.start_pose()
    ys = sy + np.arange(0, 400, 5.0)
    depths = world.depth(np.full_like(ys, sx), ys)
    assert depths[0] < depths[10] <= sc.max_depth_m
    assert np.all(np.diff(depths[:10]) >= -1e-3)


def test_edge_states_forced_and_sampled() -> None:
    g = MissionGraph.load(EXAMPLE_GRAPH)
    sc = load_scenario()
    sc.edges.blocked, sc.edges.open = [1], [0]
    st = sample_edge_states(g, sc)
    assert st[1] is True and st[0] is False
    # Sampling follows p_block: over many seeds, the frequency of a free edge is near it.
    free = [i for i in range(len(g.stochastic_edges)) if i not in (0, 1)][0]
    p = g.stochastic_edges[free].p_block
    freq = np.mean([sample_edge_states(g, _seeded(sc, s))[free] for s in range(400)])
    assert abs(freq - p) < 0.06
    sc.edges.blocked = [99]
    with pytest.raises(ValueError, match="99"):
        sample_edge_states(g, sc)


def _seeded(sc, seed):
    import copy

    s = copy.deepcopy(sc)
    s.edges.seed = seed
    return s


def test_blocked_pinch_is_a_shoal_and_open_pinch_is_water() -> None:
    sc = load_scenario()
    g = MissionGraph.load(EXAMPLE_GRAPH)
    pinch = [i for i, e in enumerate(g.stochastic_edges) if e.kind == "pinch"][0]
    path = np.asarray(g.stochastic_edges[pinch].path)
    dense = np.concatenate(
        [
            a * (1 - t) + b * t
            for a, b in zip(path[:-1], path[1:], strict=True)
            for t in [np.linspace(0, 1, 200)[:, None]]
        ]
    )
    sc.edges.open, sc.edges.blocked = [pinch], []
    w_open = build_world(sc, graph=g)
    assert w_open.is_water(dense[:, 0], dense[:, 1]).mean() > 0.95
    sc.edges.open, sc.edges.blocked = [], [pinch]
    w_shut = build_world(sc, graph=g)
    assert not w_shut.is_water(dense[:, 0], dense[:, 1]).all()
    # The shoal closes the channel: no 4-connected water route from one end to the other.
    from scipy import ndimage

    lab, _ = ndimage.label(w_shut.grid.water)
    r0, c0, _ = w_shut.grid.index(path[0, 0], path[0, 1])
    r1, c1, _ = w_shut.grid.index(path[-1, 0], path[-1, 1])
    assert lab[r0, c0] != lab[r1, c1]
    lab_o, _ = ndimage.label(w_open.grid.water)
    assert lab_o[r0, c0] == lab_o[r1, c1]


def test_blocked_windy_edge_pushes_back(world) -> None:
    sc = load_scenario()
    g = world.graph
    windy = [i for i, e in enumerate(g.stochastic_edges) if e.kind == "windy"][0]
    sc.edges.blocked = [windy]
    w = build_world(sc, graph=g)
    (z,) = w.waves
    ux, uy = z.bx - z.ax, z.by - z.ay
    L = math.hypot(ux, uy)
    ux, uy = ux / L, uy / L
    # In the first half the force points back towards a, in the second towards b.
    f1 = w.wave_force(z.ax + 0.25 * L * ux, z.ay + 0.25 * L * uy)
    f2 = w.wave_force(z.ax + 0.75 * L * ux, z.ay + 0.75 * L * uy)
    assert f1[0] * ux + f1[1] * uy == pytest.approx(-z.push)
    assert f2[0] * ux + f2[1] * uy == pytest.approx(z.push)
    assert w.wave_force(z.ax - 10 * ux, z.ay - 10 * uy) == (0.0, 0.0)
    assert world.wave_force(z.ax + 0.25 * L * ux, z.ay + 0.25 * L * uy) == (0.0, 0.0)


def test_obstacles_solid_ray_and_drag(world) -> None:
    rock = world.rocks[0]  # top -0.2 m: hits a 0.3 m draft, invisible above water
    assert world.solid(rock.x, rock.y, draft=0.3)
    assert not world.solid(rock.x, rock.y, draft=0.1)
    # A ray at the surface passes over the submerged rock; one below the surface hits it.
    x0 = rock.x - 10.0
    r_surface = world.ray(x0, rock.y, 0.0, 12.0, z=0.0)
    r_under = world.ray(x0, rock.y, 0.0, 12.0, z=-0.3)
    assert r_under == pytest.approx(10.0 - rock.radius, abs=0.3)
    assert r_surface > 10.0 + rock.radius
    log = world.logs[0]
    mx, my = 0.5 * (log.x0 + log.x1), 0.5 * (log.y0 + log.y1)
    assert world.solid(mx, my) and not world.solid(mx + 3.0, my + 3.0 * -1.0)
    weed = world.patches[0]
    assert world.drag_factor(weed.x, weed.y) == weed.drag
    assert world.drag_factor(weed.x + weed.radius + 1, weed.y) == 1.0


def test_gps_conditions_worse_under_trees(world) -> None:
    z = world.scenario.gps_zone[0]
    inside = world.gps_conditions(z.x, z.y)
    outside = world.gps_conditions(z.x + z.radius_m + 50, z.y)
    assert inside == (z.sigma_m, z.hdop)
    assert outside == (world.scenario.gps.sigma_m, world.scenario.gps.hdop)


def test_wind_force_and_gust_statistics() -> None:
    w = Wind(4.0, 270.0, 0.0, 8.0, np.random.default_rng(0))  # from the west: blows east
    vx, vy = w.velocity()
    assert vx == pytest.approx(4.0) and abs(vy) < 1e-9
    fx, fy = w.force(0.0, 0.0)
    assert fx == pytest.approx(0.5 * 1.225 * 0.4 * 16.0) and abs(fy) < 1e-9
    assert w.force(4.0, 0.0) == pytest.approx((0.0, 0.0))  # moving with the wind
    g = Wind(4.0, 0.0, 1.0, 2.0, np.random.default_rng(1))
    series = []
    for _ in range(20000):
        g.step(0.1)
        series.append(g.gust)
    s = np.asarray(series)
    assert s.std() == pytest.approx(1.0, rel=0.15)
    lag = int(2.0 / 0.1)
    rho = np.corrcoef(s[:-lag], s[lag:])[0, 1]
    assert rho == pytest.approx(math.exp(-1), abs=0.1)


def test_scenario_refusals(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="bogus"):
        load_scenario(_write(tmp_path, "bogus = 1\n"))
    with pytest.raises(ConfigError, match="kind"):
        load_scenario(_write(tmp_path, '[[obstacle]]\nkind = "whale"\n'))
    with pytest.raises(ConfigError, match="both"):
        load_scenario(_write(tmp_path, "[edges]\nblocked = [1]\nopen = [1]\n"))
    with pytest.raises(ConfigError, match="does not exist"):
        load_scenario(tmp_path / "missing.toml")
    sc = load_scenario(_write(tmp_path, '[lake]\ngraph = "g.json"\n'))
    assert sc.resolve("g.json") == tmp_path / "g.json"


def test_fault_timeline() -> None:
    tl = FaultTimeline([FaultSpec("gps_outage", 5.0, 2.0), FaultSpec("link_loss", 6.0, 1.0)])
    assert tl.advance(0.0) == []
    ev = tl.advance(5.0)
    assert [(e.kind, e.active) for e in ev] == [("gps_outage", True)]
    assert tl.is_active("gps_outage") and not tl.is_active("link_loss")
    ev = tl.advance(6.5)
    assert [(e.kind, e.active) for e in ev] == [("link_loss", True)]
    ev = tl.advance(7.0)
    assert {(e.kind, e.active) for e in ev} == {("gps_outage", False), ("link_loss", False)}
    assert tl.active_at(5.99) == {"gps_outage"}
