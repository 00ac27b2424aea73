"""sim.campaign.hardcases: the named hard cases of issue 25 (rock-garden, log, weeds,
canopy, gusts), their placed geometry, success rules and early verdicts.

Each case is drawn for two seeds once for the module. Every set of a seed shares the lake,
so the satellite water step (most of a draw's time) is computed once per seed here: the
water is what ``tests/sim/campaign/test_world.py`` checks; these tests check what the cases
place on top. The geometry is checked against the simulator's own world
(``sim.world.build_world`` of the written scenario) and the graph, not the generator's
internals."""

from __future__ import annotations

import json
import math
import threading
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from common.messages import ExecutorState, SimTruth
from services.executor.walker import WalkerParams
from sim.boat import BoatConfig, sim_vehicle
from sim.campaign import hardcases as hc
from sim.campaign import world as cw
from sim.campaign.world import MissionSpec, WorldError, draw_mission, load_mission
from sim.scenario import load_scenario
from sim.world import World, _seg_dist, build_world

SEEDS = (0, 2)  # the strait drawn blocked (0) and open (2)
CASES = ("rock-garden", "log", "weeds", "canopy", "gusts")
RADIUS = sim_vehicle("heron-sim").hull.clearance_radius_m
DIAM = 2.0 * RADIUS
_WATER: dict[tuple, Any] = {}


def _cached_water(dirs):  # noqa: ANN001, ANN202
    """``water_probability`` once per seed: the scenes of ``<set>-<seed>/synth`` are the
    same for every set of a seed."""
    p = Path(dirs[0])
    mid = next(a for a, b in zip(p.parts, p.parts[1:], strict=False) if b == cw.SYNTH_DIR)
    key = (int(mid.rsplit("-", 1)[1]), tuple(Path(d).name for d in dirs))
    if key not in _WATER:
        _WATER[key] = REAL_WATER(dirs)
    return _WATER[key]


REAL_WATER = cw.water_probability


@pytest.fixture(scope="module")
def drawn(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, int], MissionSpec]:
    mp = pytest.MonkeyPatch()
    mp.setattr(cw, "water_probability", _cached_water)
    root = tmp_path_factory.mktemp("hardcases")
    try:
        out = {(s, seed): draw_mission(root, seed, s) for seed in SEEDS for s in CASES}
        out.update({("random", seed): draw_mission(root, seed) for seed in SEEDS})
        again = draw_mission(tmp_path_factory.mktemp("again"), SEEDS[1], "rock-garden")
        out[("again", SEEDS[1])] = again
    finally:
        mp.undo()
    return out


@pytest.fixture(scope="module")
def worlds(drawn: dict[tuple[str, int], MissionSpec]) -> dict[tuple[str, int], World]:
    return {k: build_world(load_scenario(s.scenario)) for k, s in drawn.items()}


def _leg(spec: MissionSpec, world: World) -> np.ndarray:
    doc = json.loads(spec.policy.read_text())
    return hc.truth_walk(world.graph, doc, spec.truth)[spec.hard_case["leg"]].points


def _crosses(poly: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
    """Segment a-b crosses the polyline (a sign change of both cross products)."""
    for p, q in zip(poly[:-1], poly[1:], strict=True):

        def side(o: np.ndarray, u: np.ndarray, w: np.ndarray) -> float:
            return float((u[0] - o[0]) * (w[1] - o[1]) - (u[1] - o[1]) * (w[0] - o[0]))

        if side(a, b, p) * side(a, b, q) < 0 and side(p, q, a) * side(p, q, b) < 0:
            return True
    return False


def _poly_dist(poly: np.ndarray, x: float, y: float) -> float:
    return min(
        float(_seg_dist(np.array([x]), np.array([y]), *p, *q)[0])
        for p, q in zip(poly[:-1], poly[1:], strict=True)
    )


def _disc_wet(world: World, x: float, y: float, r: float) -> bool:
    a = np.linspace(0, 2 * math.pi, 32, endpoint=False)
    return bool(world.is_water(x + r * np.cos(a), y + r * np.sin(a)).all())


# ------------------------------------------------------------------------- the registry


def test_the_registry_names_every_set_and_an_unknown_one_is_refused(tmp_path: Path) -> None:
    from sim.campaign.cli import SCENARIO_SETS
    from sim.campaign.report import ROCK_GARDEN

    assert tuple(hc.SCENARIO_SETS) == ("random", *CASES) == SCENARIO_SETS
    assert ROCK_GARDEN in hc.SCENARIO_SETS
    assert all(name == case.name for name, case in hc.SCENARIO_SETS.items())
    assert hc.SCENARIO_SETS["random"].generate is None
    with pytest.raises(WorldError, match="'nope' is not one of random, rock-garden") as e:
        draw_mission(tmp_path, 1, "nope")
    assert e.value.step == "scenario_set" and not list(tmp_path.iterdir())


def test_every_case_writes_a_loadable_scenario_and_a_spec_that_reads_back(
    drawn: dict[tuple[str, int], MissionSpec],
) -> None:
    for (name, seed), spec in drawn.items():
        if name == "again":
            continue
        if name == "random":
            assert spec.hard_case == {}
            assert "hard_case" not in json.loads((spec.dir / cw.MISSION_FILE).read_text())
            continue
        assert spec.mission_id == f"{name}-{seed:05d}" and spec.hard_case["case"] == name
        assert load_mission(spec.dir) == spec
        sc = load_scenario(spec.scenario)
        assert [o.kind for o in sc.obstacle] == [o["kind"] for o in spec.obstacles]
        assert len(sc.gps_zone) == len(spec.gps_zones)
        assert sc.wind.speed_mps == spec.wind["speed_mps"]
        same = drawn[("random", seed)]  # the same lake, policy and drawn truth
        assert spec.policy.read_bytes() != b"" and spec.expected_cost_m == same.expected_cost_m
        assert spec.res_m == same.res_m and spec.n_targets == same.n_targets
        if name != "weeds":
            assert spec.truth == same.truth and spec.optimum_m == same.optimum_m


def test_a_case_is_deterministic_for_its_seed(drawn: dict[tuple[str, int], MissionSpec]) -> None:
    a, b = drawn[("rock-garden", SEEDS[1])], drawn[("again", SEEDS[1])]
    assert a.scenario.read_bytes() == b.scenario.read_bytes()
    assert a.hard_case == b.hard_case and a.obstacles == b.obstacles


def test_the_walk_chains_from_the_start(
    drawn: dict[tuple[str, int], MissionSpec], worlds: dict[tuple[str, int], World]
) -> None:
    for seed in SEEDS:
        spec, world = drawn[("random", seed)], worlds[("random", seed)]
        doc = json.loads(spec.policy.read_text())
        legs = hc.truth_walk(world.graph, doc, spec.truth)
        assert legs[0].start == world.graph.start and legs[-1].end == world.graph.start
        for a, b in zip(legs[:-1], legs[1:], strict=True):
            if a.kind == "crossing" and spec.truth[a.edge_id] == "U":
                assert b.start == a.start  # blocked: the next action starts at the near end
            else:
                assert b.start == a.end
        ors = {int(n["id"]): n for n in doc["nodes"] if n["kind"] == "or"}
        assert all(
            int(ors[leg.node]["state"]["at"]) == leg.start for leg in legs if leg.kind == "route"
        )
        xy = np.asarray(world.graph.xy)
        for leg in legs:
            assert np.hypot(*(leg.points[0] - xy[leg.start])) < 1.01
            assert np.hypot(*(leg.points[-1] - xy[leg.end])) < 1.01


# ------------------------------------------------------------------------- rock garden


def test_the_rock_garden_is_a_line_across_the_path_with_two_openings(
    drawn: dict[tuple[str, int], MissionSpec], worlds: dict[tuple[str, int], World]
) -> None:
    for seed in SEEDS:
        spec, world = drawn[("rock-garden", seed)], worlds[("rock-garden", seed)]
        h = spec.hard_case
        c, t = np.array(h["crossing"]), np.array(h["tangent"])
        n = np.array([-t[1], t[0]])
        rocks = spec.obstacles
        assert rocks and all(o["kind"] == "rock" for o in rocks) and spec.gps_zones == []
        xy = np.array([[o["x"], o["y"]] for o in rocks])
        r = np.array([o["radius_m"] for o in rocks])
        assert np.abs((xy - c) @ t).max() < 0.02  # on one straight line
        u = (xy - c) @ n
        order = np.argsort(u)
        u, r = u[order], r[order]
        gaps = (u[1:] - r[1:]) - (u[:-1] + r[:-1])
        assert gaps.min() > 0  # neighbours do not overlap
        wide_gaps = np.flatnonzero(gaps >= DIAM)
        assert len(wide_gaps) == 2, gaps  # every other gap narrower than the boat
        openings = {o["name"]: o for o in h["openings"]}
        got = sorted(gaps[wide_gaps])
        want = sorted(o["width_m"] for o in openings.values())
        assert np.allclose(got, want, atol=0.03), (got, want)
        narrow, wide = openings["narrow"], openings["wide"]
        assert DIAM <= narrow["width_m"] and 2 * DIAM - 0.02 <= narrow["width_m"] <= 2.5 * DIAM
        assert (
            4 * DIAM - 0.02 <= wide["width_m"] <= 5 * DIAM and wide["width_m"] > narrow["width_m"]
        )
        leg = _leg(spec, world)
        # Where the openings are: their centres along the line from the path's crossing.
        mids = sorted(0.5 * (u[i] + r[i] + u[i + 1] - r[i + 1]) for i in wide_gaps)
        assert np.allclose(mids, sorted(o["offset_m"] for o in openings.values()), atol=0.03)
        assert abs(narrow["offset_m"]) <= 6.0 + 0.01
        assert _poly_dist(leg, *narrow["centre"]) <= 10.0
        assert 30.0 - 0.01 <= abs(wide["offset_m"]) <= 40.0 + 0.01
        # The line crosses the path and lies in water, clear of the start and the targets.
        a, b = np.array(h["line"][0]), np.array(h["line"][1])
        assert _crosses(leg, a, b)
        # In the water: wholly, but for the last rocks to a shore, which may touch it.
        assert world.is_water(xy[:, 0], xy[:, 1]).all()
        dry = [not _disc_wet(world, *p, rr) for p, rr in zip(xy[order], r, strict=True)]
        for i in np.flatnonzero(dry):
            side = "right" if i < 3 else "left" if i >= len(rocks) - 3 else "middle"
            assert h["ends"].get(side) == "shore", (seed, i, side)
        g = world.graph
        ends = np.asarray(g.xy)[[g.start, *g.targets]]
        for o in rocks:
            assert np.hypot(*(ends - (o["x"], o["y"])).T).min() - o["radius_m"] >= 15.0
        assert h["clear_m"] in (30.0, 20.0) and h["s_m"] >= h["clear_m"]
        assert np.hypot(*(ends - c).T).min() >= h["clear_m"] - 0.05
        # An end at the shore leaves no way round; an open end is farther than the wide one.
        for side, lat in (("right", u[0] - r[0]), ("left", u[-1] + r[-1])):
            d = n if side == "left" else -n
            if h["ends"][side] == "shore":
                run, land = hc.free_run(world, c + lat * n, d, 5.0, step=0.05)
                assert land and run < DIAM, (seed, side, run)
            else:
                assert abs(lat) >= abs(wide["offset_m"]) + 0.5 * wide["width_m"] + 5.0
        # Surface and submerged rocks, the submerged ones within the hull's draft.
        tops = np.array([o["top_m"] for o in rocks])
        draft = BoatConfig().draft_m
        assert (tops > 0).any() and (tops < 0).any() and (tops > -draft).all()
        assert h["rocks"] == len(rocks) and h["submerged"] == int((tops < 0).sum())


# ------------------------------------------------------------------------- log


def test_the_log_lies_across_the_path_with_its_sunken_end(
    drawn: dict[tuple[str, int], MissionSpec], worlds: dict[tuple[str, int], World]
) -> None:
    for seed in SEEDS:
        spec, world = drawn[("log", seed)], worlds[("log", seed)]
        h = spec.hard_case
        assert len(world.logs) == 1 and spec.obstacles[0]["kind"] == "log"
        lg = world.logs[0]
        a, b = np.array([lg.x0, lg.y0]), np.array([lg.x1, lg.y1])
        assert 6.0 <= np.hypot(*(b - a)) <= 10.0 + 0.01
        leg = _leg(spec, world)
        assert _crosses(leg, a, b)  # the floating trunk across the path
        along = (b - a) / np.hypot(*(b - a))
        t = np.array(h["tangent"])
        assert abs(float(along @ t)) <= math.sin(math.radians(20.0)) + 0.01  # across it
        sunk = world.rocks
        assert len(sunk) == h["sunk"]["rocks"] >= 5
        assert all(-BoatConfig().draft_m < rk.top < 0 for rk in sunk)  # under water, hit
        pts = np.array([[rk.x, rk.y] for rk in sunk])
        # The sunken end continues the trunk's line from one end, each rock touching the last.
        off_line = _seg_dist(pts[:, 0], pts[:, 1], *(a - 50 * along), *(b + 50 * along))
        assert off_line.max() < 0.02
        first = min(np.hypot(*(pts[0] - a)), np.hypot(*(pts[0] - b)))
        assert first <= lg.radius + sunk[0].radius
        steps = np.hypot(*np.diff(pts, axis=0).T)
        assert (steps < np.array([rk.radius for rk in sunk[1:]]) * 2).all()
        assert 9.0 - 0.5 <= h["span_m"] <= 15.0 + 0.5
        assert all(_disc_wet(world, rk.x, rk.y, rk.radius) for rk in sunk)
        assert world.is_water(np.array([lg.x0, lg.x1]), np.array([lg.y0, lg.y1])).all()


# ------------------------------------------------------------------------- weeds


def _speed(k: float) -> float:
    """The simulated Heron's steady surge (m/s) at the controller's feed-forward thrust for
    0.8 m/s in drag factor k, from the vehicle's gains and sim.boat's damping."""
    from services.controller.thrust_model import load_gains

    v = sim_vehicle("heron-sim")
    gains = load_gains(v.gains_path)
    boat = BoatConfig()
    force = 2 * boat.max_thrust_n * (gains.k_v * 0.8 + gains.bias)
    return (-boat.x_u + math.sqrt(boat.x_u**2 + 4 * boat.x_uu * force / k)) / (2 * boat.x_uu)


def test_the_weeds_cover_an_open_edge_and_slow_its_crossing_under_the_timer(
    drawn: dict[tuple[str, int], MissionSpec], worlds: dict[tuple[str, int], World]
) -> None:
    for seed in SEEDS:
        spec, world = drawn[("weeds", seed)], worlds[("weeds", seed)]
        h = spec.hard_case
        e = world.graph.stochastic_edges[h["edge_id"]]
        doc = json.loads(spec.policy.read_text())
        assert hc.first_attempt(doc) == (h["edge_id"], h["near"]) and {e.u, e.v} == {
            h["near"],
            h["far"],
        }
        assert spec.truth[h["edge_id"]] == "T" and not world.blocked[h["edge_id"]]
        drawn_u = drawn[("random", seed)].truth[h["edge_id"]] == "U"
        assert h["truth_forced"] == drawn_u
        # The patches cover the crossing's middle stretch.
        pts = np.asarray(e.path if e.path is not None else np.asarray(world.graph.xy)[[e.u, e.v]])
        if e.u != h["near"]:
            pts = pts[::-1]
        seg = np.hypot(*np.diff(pts, axis=0).T)
        cum = np.r_[0.0, np.cumsum(seg)]
        s = np.arange(0.125, cum[-1], 0.25)
        x, y = np.interp(s, cum, pts[:, 0]), np.interp(s, cum, pts[:, 1])
        k = np.array([world.drag_factor(float(a), float(b)) for a, b in zip(x, y, strict=True)])
        sa, sb = h["covered_m"]
        inside = (s > sa + 0.5) & (s < sb - 0.5)
        assert (k[inside] == h["drag"]).all() and h["drag"] > 1.0
        assert all(o["kind"] == "weed" for o in spec.obstacles)
        # The crossing time of the sim's boat model, under the executor's timer limit.
        limit = WalkerParams().timer_limit_s(e.length)
        assert h["limit_s"] == pytest.approx(limit, abs=0.01)
        speeds = {kk: _speed(kk) for kk in np.unique(k)}
        t = float(sum(0.25 / speeds[kk] for kk in k))
        assert t == pytest.approx(h["predicted_s"], rel=0.01)
        # 0.8 of the limit, or less where the weed speed is at its floor (a short edge).
        assert t < 0.85 * limit, (seed, t, limit)
        assert _speed(h["drag"]) >= 0.45 - 1e-3  # above the evasive manoeuvre's stuck speed
        assert t > 0.78 * limit or _speed(h["drag"]) < 0.46, (seed, t, limit)


# ------------------------------------------------------------------------- canopy, gusts


def test_the_canopy_covers_the_end_of_the_first_attempted_edge(
    drawn: dict[tuple[str, int], MissionSpec], worlds: dict[tuple[str, int], World]
) -> None:
    for seed in SEEDS:
        spec, world = drawn[("canopy", seed)], worlds[("canopy", seed)]
        h = spec.hard_case
        sc = load_scenario(spec.scenario)
        assert len(sc.gps_zone) == 1 and spec.obstacles == []
        z = sc.gps_zone[0]
        end = h["far"] if spec.truth[h["edge_id"]] == "T" else h["near"]
        assert h["end"] == end
        ex, ey = np.asarray(world.graph.xy)[end]
        assert math.hypot(ex - z.x, ey - z.y) <= z.radius_m - 10.0
        assert z.sigma_m == 3.0 and z.hdop >= 4.0
        assert world.gps_conditions(float(ex), float(ey)) == (3.0, z.hdop)
    # One drawn blocked, one open: the near end and the far end.
    assert {drawn[("canopy", s)].truth[0] for s in SEEDS} == {"T", "U"}


def test_the_gusts_are_a_gale_over_the_random_mission(
    drawn: dict[tuple[str, int], MissionSpec],
) -> None:
    for seed in SEEDS:
        spec, same = drawn[("gusts", seed)], drawn[("random", seed)]
        w = spec.wind
        assert 6.0 <= w["speed_mps"] <= 8.0 and 2.0 <= w["gust_std_mps"] <= 3.0
        assert 0.0 <= w["from_deg"] < 360.0 and w["gust_tau_s"] > 0
        assert spec.obstacles == same.obstacles and spec.gps_zones == same.gps_zones
        assert spec.wind != same.wind


# ------------------------------------------------------------------------- success rules


def _rec(**over: Any) -> dict[str, Any]:
    r = {"completed": True, "targets_sampled": 2, "collisions": 0, "interventions": 0,
         "edges": {"0": "T"}, "stopped": None}  # fmt: skip
    r.update(over)
    return r


def _spec(name: str, **hard: Any) -> SimpleNamespace:
    return SimpleNamespace(scenario_set=name, targets_reachable=2, truth={0: "T"}, hard_case=hard)


def test_the_success_rules() -> None:
    passed = "verdict: passed the rock garden (16 m beyond it, +2 m lateral)"
    for name in ("rock-garden", "log"):
        spec = _spec(name)
        assert hc.success(spec, _rec(completed=False, targets_sampled=0, stopped=passed))
        assert hc.success(spec, _rec())  # completed the whole mission: it got past
        for bad in (
            {"collisions": 1},
            {"interventions": 1, "stopped": "stalled 180 s"},
            {"completed": False, "stopped": "verdict: collision (1) at (3, 4)"},
            {"completed": False, "stopped": None},
            {"targets_sampled": 1},
        ):  # home, a target given up: not past (01007)
            assert not hc.success(spec, _rec(**bad)), (name, bad)
    weeds = _spec("weeds", edge_id=0)
    assert hc.success(weeds, _rec(completed=False, stopped="verdict: passed the weeds"))
    assert not hc.success(weeds, _rec(completed=False, edges={"0": "U"}))
    assert not hc.success(weeds, _rec(edges={"0": "A"}))
    assert not hc.success(weeds, _rec(collisions=1))
    assert not hc.success(_spec("weeds"), _rec())  # no record of the edge: no success
    canopy = _spec("canopy", edge_id=0)
    assert hc.success(canopy, _rec())
    assert not hc.success(canopy, _rec(edges={"0": "U"}))
    assert not hc.success(canopy, _rec(targets_sampled=1))
    blocked = SimpleNamespace(**{**vars(canopy), "truth": {0: "U"}})
    assert hc.success(blocked, _rec(edges={"0": "U"}))
    over_target = _spec("canopy", edge_id=None)  # a lake without a stochastic edge
    assert hc.success(over_target, _rec(edges={})) and not hc.success(
        over_target, _rec(collisions=1)
    )
    assert not hc.success(_spec("canopy"), _rec())  # no record of what was placed
    for name in ("random", "gusts", "no-such-set"):
        assert hc.success(_spec(name), _rec())
        assert not hc.success(_spec(name), _rec(targets_sampled=1))
        assert not hc.success(_spec(name), _rec(completed=False, stopped=passed))
    assert hc.is_verdict(passed) and not hc.is_verdict("stalled 200 s") and not hc.is_verdict(None)


# ------------------------------------------------------------------------- verdicts


@dataclass
class FakeWatch:
    lock: threading.Lock = field(default_factory=threading.Lock)
    truth: list = field(default_factory=list)
    states: list = field(default_factory=list)
    queries: list = field(default_factory=list)

    def at(
        self, t: float, x: float, y: float, collisions: int = 0, edges: str = "A", node: str = "0"
    ) -> None:
        self.truth.append(SimTruth(x=x, y=y, yaw=0.0, v=0.5, collisions=collisions,
                                   in_contact=False, stamp=t))  # fmt: skip
        state = ExecutorState(policy_node=node, phase="moving", visited=[], edges=list(edges),
                              timer_left_s=0.0, last_event="", stamp=t)  # fmt: skip
        self.states.append((1, state))

    def query(self, topic: str, msg: Any, timeout: float = 5.0) -> bool:
        self.queries.append((topic, msg))
        return True


def test_past_the_line_after_being_seen_before_it() -> None:
    # A line across y = 0 (the path runs north along x = 0), lateral (along the path's left
    # normal: -x here) from -40 to 10, i.e. x from 40 to -10.
    rule, w = hc.PastLine("rock garden", (0.0, 0.0), (0.0, 1.0), (-40.0, 10.0)), FakeWatch()
    assert rule(w) is None  # nothing yet
    w.at(0.0, 0.0, 20.0)  # beyond, but never seen before it (e.g. another leg): no verdict
    assert rule(w) is None
    w.at(1.0, 0.0, -30.0)
    assert rule(w) is None and rule.near
    w.at(2.0, 0.0, 10.0)  # through, not yet 15 m beyond
    assert rule(w) is None
    w.at(3.0, 121.0, 30.0)  # beyond but 81 m to the side of the line's extent: not it
    assert rule(w) is None
    w.at(4.0, 30.0, 16.0)  # through the wide opening, 16 m beyond
    why = rule(w)
    assert why is not None and why.startswith(hc.PASSED) and "rock garden" in why
    # Round the line's end and on towards the leg's end (rock-garden-01006): 55 m to the
    # side of the extent when 15 m beyond it.
    rounded, w4 = hc.PastLine("rock garden", (0.0, 0.0), (0.0, 1.0), (-40.0, 10.0)), FakeWatch()
    w4.at(0.0, 0.0, -30.0)
    assert rounded(w4) is None and rounded.near
    w4.at(1.0, 65.0, -5.0)  # 25 m off the end, not yet beyond: seen before it is enough
    assert rounded(w4) is None
    w4.at(2.0, 95.0, 16.0)
    assert (rounded(w4) or "").startswith(hc.PASSED)
    # Armed only on the line's leg (policy node 3): before it, another leg went by.
    leg3, w3 = hc.PastLine("log", (0.0, 0.0), (0.0, 1.0), (-5.0, 5.0), node="3"), FakeWatch()
    w3.at(0.0, 0.0, -20.0, node="1")
    w3.at(1.0, 0.0, 20.0, node="1")
    assert leg3(w3) is None and not leg3.near
    w3.at(2.0, 0.0, -20.0, node="3")
    assert leg3(w3) is None and leg3.near
    w3.at(3.0, 0.0, 20.0, node="4")  # the next action already: still past the log
    assert (leg3(w3) or "").startswith("verdict: passed the log")
    crash, w2 = hc.PastLine("log", (0.0, 0.0), (0.0, 1.0), (-5.0, 5.0)), FakeWatch()
    w2.at(0.0, 0.0, -20.0)
    w2.at(1.0, 0.0, -1.0, collisions=1)
    why = crash(w2)
    assert why is not None and hc.is_verdict(why) and "collision" in why
    assert not why.startswith(hc.PASSED)


def test_the_edge_verdicts_and_the_canopy_outages() -> None:
    weeds, w = hc.EdgeVerdict(1, "T", "weeds"), FakeWatch()
    w.at(0.0, 0.0, 0.0, edges="AA")
    assert weeds(w) is None
    w.at(1.0, 0.0, 0.0, edges="AT")
    assert (weeds(w) or "").startswith(hc.PASSED)
    w.at(2.0, 0.0, 0.0, edges="AU")
    assert weeds(w) == "verdict: edge 1 decided U (truth T)"
    hook, w = (
        hc.CanopyOutages((100.0, 0.0, 20.0), hc.EdgeVerdict(0, "T", "canopy", False)),
        FakeWatch(),
    )
    w.at(0.0, 0.0, 0.0)
    assert hook(w) is None and w.queries == []  # outside the zone: no outage
    for t in (100.0, 110.0, 120.0, 130.0, 140.0):  # in the zone, every 10 s
        w.at(t, 95.0, 5.0)
        assert hook(w) is None
    assert [m.kind for _, m in w.queries] == ["gps_outage", "gps_outage"]  # at 100 and 130
    assert all(topic == "sim/fault" and m.duration_s == hc.OUTAGE_S for topic, m in w.queries)
    w.at(150.0, 100.0, 0.0, edges="T")  # decided right: the mission goes on
    assert hook(w) is None and hook.outages == 2
    w.at(151.0, 100.0, 0.0, edges="U")
    assert hook(w) == "verdict: edge 0 decided U (truth T)"
    zone = {"x": 0.0, "y": 0.0, "radius_m": 20.0}
    spec = SimpleNamespace(truth={}, hard_case={"edge_id": None, "zone": zone})
    hook, w = hc.SCENARIO_SETS["canopy"].verdict(spec), FakeWatch()  # type: ignore[misc]
    w.at(0.0, 1.0, 1.0)
    assert hook(w) is None and len(w.queries) == 1
    w.at(1.0, 1.0, 1.0, collisions=1)
    assert (hook(w) or "").startswith("verdict: collision")
    gusts, w = hc.CollisionStop(), FakeWatch()
    w.at(0.0, 1.0, 2.0)
    assert gusts(w) is None
    w.at(1.0, 1.0, 2.0, collisions=2)
    assert gusts(w) == "verdict: collision (2) at (1, 2)"


def test_the_runner_asks_the_stall_rule_and_the_verdict(
    drawn: dict[tuple[str, int], MissionSpec],
) -> None:
    from sim.campaign.runner import StallRule, stop_rule

    stall = StallRule(stall_s=100.0, radius_m=3.0)
    assert stop_rule(drawn[("random", SEEDS[0])], stall) is stall
    spec = drawn[("rock-garden", SEEDS[0])]
    h = spec.hard_case
    c, t = np.array(h["crossing"]), np.array(h["tangent"])
    stop, w = stop_rule(spec, StallRule(stall_s=100.0, radius_m=3.0)), FakeWatch()
    node = str(h["node"])
    for i, d in enumerate((-25.0, -10.0, 5.0)):
        w.at(float(i), *(c + d * t), node=node)
        assert stop(w) is None
    w.at(3.0, *(c + 16.0 * t), node=node)
    assert (stop(w) or "").startswith("verdict: passed the rock garden")
    stop, w = stop_rule(spec, StallRule(stall_s=100.0, radius_m=3.0)), FakeWatch()
    for i in range(0, 130, 10):  # stuck before the garden: the stall rule, an intervention
        w.at(float(i), *(c - 20.0 * t))
        why = stop(w)
    assert why is not None and why.startswith("stalled")


def test_run_one_records_a_verdict_as_no_intervention(
    drawn: dict[tuple[str, int], MissionSpec], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from sim.campaign import runner
    from sim.mission import RunResult

    spec = drawn[("rock-garden", SEEDS[1])]
    report = {"completed": False, "targets_sampled": [], "collisions": 0, "interventions": 0,
              "distance_m": 80.0, "edges": {"0": "A"}}  # fmt: skip
    said = "verdict: passed the rock garden (17 m beyond it, -31 m lateral)"

    asked: list[bool] = []

    def fake_run(*a: Any, **k: Any) -> RunResult:
        assert k["stop"] is not None
        asked.append(k["record"])
        return RunResult(report, {}, [], "", 1.0, stopped=said)

    monkeypatch.setattr(runner, "run_mission", fake_run)
    rec = runner.run_one(spec, spec.dir.parent, runner.RunConfig())
    assert rec.stopped == said and rec.success and rec.interventions == 0
    runner.run_one(spec, spec.dir.parent, runner.RunConfig(record=True))
    assert asked == [False, True]  # the bus is recorded only when asked (--record)
    assert rec.intervention_reasons == [] and not rec.completed
    from sim.campaign.report import failure_reasons

    assert failure_reasons(rec) == []
    stalled = "stalled 180 s within 3 m of (1, 2) while moving"
    stalled_run = RunResult(report, {}, [], "", 1.0, stopped=stalled)
    monkeypatch.setattr(runner, "run_mission", lambda *a, **k: stalled_run)
    rec = runner.run_one(spec, spec.dir.parent, runner.RunConfig())
    assert rec.interventions == 1 and rec.intervention_reasons == [stalled] and not rec.success
    crash = "verdict: collision (1) at (3, 4)"
    crashed = RunResult({**report, "collisions": 1}, {}, [], "", 1.0, stopped=crash)
    monkeypatch.setattr(runner, "run_mission", lambda *a, **k: crashed)
    rec = runner.run_one(spec, spec.dir.parent, runner.RunConfig())
    assert rec.interventions == 0 and not rec.success
    assert f"the rock-garden success rule not met ({crash})" in failure_reasons(rec)
