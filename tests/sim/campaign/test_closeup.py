"""A failure's close-up (sim/campaign/closeup.py): where it is centred, what it draws (the
true rocks in the window and only those, the depth of a submerged rock within the hull's
reach, the hull at a collision along the track), the file it writes, and the campaign
report linking it. The mission folder is written by the test: the bundled example lake
with rocks placed by hand, a straight track and a collision event."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from matplotlib.patches import Circle, Polygon

from common.plotting import pyplot
from sim.boat import BoatConfig
from sim.campaign.closeup import (
    closeup_figure,
    collisions_of,
    failure_point,
    heading_at,
    hull_corners,
    write_closeup,
)
from sim.campaign.report import write_report
from sim.campaign.results import RESULTS_FILE, MissionRecord
from sim.scenario import load_scenario
from sim.world import build_world

ROCKS = [  # x, y, radius, top: submerged within the 0.3 m draft, breaking, deep, far away
    (60.0, 80.0, 1.5, -0.2),
    (66.0, 80.0, 1.0, 0.4),
    (56.0, 86.0, 0.8, -1.0),
    (200.0, 200.0, 1.0, 0.5),
]
HIT = (58.6, 78.6)  # on the track, 1 m from the first rock's surface


def _track() -> np.ndarray:
    """A straight track north-east (45 degrees) ending at HIT, one point per second."""
    s = np.linspace(-30.0, 0.0, 31)
    return np.column_stack([1000.0 + s, HIT[0] + s / math.sqrt(2), HIT[1] + s / math.sqrt(2)])


def mission_folder(root: Path) -> Path:
    d = root / "missions" / "M"
    (d / "run").mkdir(parents=True)
    obstacles = "".join(
        f'\n[[obstacle]]\nkind = "rock"\nx = {x}\ny = {y}\nradius_m = {r}\ntop_m = {t}\n'
        for x, y, r, t in ROCKS
    )
    (d / "scenario.toml").write_text(
        f'name = "M"\n\n[lake]\ngraph = "example"\n\n[edges]\nseed = 7\nopen = [0]\n{obstacles}'
    )
    rows = "".join(f"{t:.3f},{x:.3f},{y:.3f}\n" for t, x, y in _track())
    (d / "run" / "track.csv").write_text("stamp,x,y\n" + rows)
    event = {"stamp": 1000.0, "kind": "collision", "text": "collision: 1 new contact(s)",
             "data": {"collisions": 1, "new": 1, "x": HIT[0], "y": HIT[1]}}  # fmt: skip
    start = {"stamp": 970.0, "kind": "start", "text": "mission started", "data": {}}
    (d / "run" / "events.jsonl").write_text(json.dumps(start) + "\n" + json.dumps(event) + "\n")
    return d


def test_the_failure_point_is_the_first_collision_else_a_named_place_else_the_end() -> None:
    track = _track()
    hits = [(5.0, 1.0, 2.0), (6.0, 3.0, 4.0)]
    assert failure_point(hits, ["stalled 180 s within 3 m of (44, 63)"], track) == (1.0, 2.0)
    assert failure_point([], ["wall-clock cap", "stalled 180 s within 3 m of (-35, 6.5) while"],
                         track) == (-35.0, 6.5)  # fmt: skip
    assert failure_point([], ["wall-clock cap"], track) == pytest.approx(HIT)
    assert failure_point([], [], None) is None
    events = [{"kind": "collision", "stamp": 3.0, "data": {"x": 1, "y": 2}},
              {"kind": "collision", "stamp": 4.0, "data": {}},  # no position: not a place
              {"kind": "arrived", "stamp": 5.0, "data": {"x": 9, "y": 9}}]  # fmt: skip
    assert collisions_of(events) == [(3.0, 1.0, 2.0)]


def test_the_heading_and_the_hull_follow_the_track() -> None:
    track = np.array([[0, 0.0, 0.0], [1, 2.0, 0.0], [2, 4.0, 0.0], [3, 4.0, 2.0], [4, 4.0, 4.0]])
    assert heading_at(track, 2.0, 0.1) == pytest.approx(0.0)
    assert heading_at(track, 4.1, 3.0) == pytest.approx(math.pi / 2)
    c = hull_corners(10.0, 20.0, math.pi / 2, 1.35, 0.98)  # heading north
    assert np.ptp(c[:, 0]) == pytest.approx(0.98) and np.ptp(c[:, 1]) == pytest.approx(1.35)
    assert c.mean(axis=0) == pytest.approx([10.0, 20.0])


def test_the_closeup_draws_the_rocks_in_its_window_and_the_hull_at_the_collision(
    tmp_path: Path,
) -> None:
    d = mission_folder(tmp_path)
    world = build_world(load_scenario(d / "scenario.toml"))
    hits = [(1000.0, *HIT)]
    fig = closeup_figure(world, _track(), hits, HIT, "M: 1 collision")
    try:
        ax = fig.axes[0]
        assert ax.get_xlim() == pytest.approx((HIT[0] - 20, HIT[0] + 20))
        assert ax.get_ylim() == pytest.approx((HIT[1] - 20, HIT[1] + 20))
        circles = {(round(p.center[0], 1), round(p.center[1], 1)): p
                   for p in ax.patches if isinstance(p, Circle)}  # fmt: skip
        assert set(circles) == {(x, y) for x, y, *_ in ROCKS[:3]}  # not the far one
        assert circles[(60.0, 80.0)].radius == pytest.approx(1.5)
        surface, submerged = circles[(66.0, 80.0)], circles[(60.0, 80.0)]
        assert surface.get_facecolor() != submerged.get_facecolor()
        labels = {t.get_text() for t in ax.texts}
        assert "-0.20" in labels and "-1.00" not in labels  # a deep rock is no hazard
        (hull,) = [p for p in ax.patches if isinstance(p, Polygon)]
        xy = hull.get_xy()[:4]
        assert xy.mean(axis=0) == pytest.approx(HIT, abs=1e-6)
        along, across = xy[0] - xy[3], xy[0] - xy[1]  # hull_corners: bow side first
        assert np.hypot(*along) == pytest.approx(BoatConfig().length_m)
        assert np.hypot(*across) == pytest.approx(BoatConfig().width_m)
        assert math.degrees(math.atan2(along[1], along[0])) == pytest.approx(45.0, abs=1.0)
    finally:
        pyplot().close(fig)


def test_write_closeup_writes_a_png_or_none_with_the_reason(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    d = mission_folder(tmp_path)
    out = write_closeup(d, ["1 collision"], tmp_path / "c.png", "M")
    assert out == tmp_path / "c.png" and out.read_bytes().startswith(b"\x89PNG")
    assert write_closeup(tmp_path / "nothing", [], tmp_path / "n.png", "N") is None
    (d / "scenario.toml").write_text("[lake\n")  # broken: refused, no picture, no raise
    assert write_closeup(d, [], tmp_path / "b.png", "B") is None
    assert not (tmp_path / "b.png").exists()
    assert "no close-up" in caplog.text


def test_the_report_links_a_failures_closeup_and_drops_it_once_it_passes(
    tmp_path: Path,
) -> None:
    mission_folder(tmp_path)
    rec = {
        "mission_id": "M", "seed": 1, "scenario_set": "rock-garden", "status": "finished",
        "error": None, "completed": False, "targets_sampled": 0, "targets_reachable": 1,
        "collisions": 1, "interventions": 0, "intervention_reasons": [], "distance_m": 30.0,
        "expected_cost_m": 300.0, "optimum_m": 300.0, "planner_infeasible_s": 0.0,
        "edges": {}, "edges_truth": {}, "edge_decisions_correct": 0,
        "edge_decisions_wrong": 0, "success": False, "wall_s": 60.0,
        "report_dir": "missions/M/run", "track_png": None,
        "stopped": "verdict: collision (1) at (59, 79)", "v": 1,
    }  # fmt: skip
    (tmp_path / RESULTS_FILE).write_text(json.dumps(rec) + "\n")
    out = write_report(tmp_path, [MissionRecord(**rec)])
    png = tmp_path / "report" / "tracks" / "M.closeup.png"
    assert out["closeup:M"] == png and png.read_bytes().startswith(b"\x89PNG")
    assert "[close-up](tracks/M.closeup.png)" in out["md"].read_text()
    passed = {**rec, "collisions": 0, "success": True, "stopped": "verdict: passed the rock"}
    write_report(tmp_path, [MissionRecord(**passed)])
    assert not png.exists()
