"""``asv campaign mapcheck`` (sim/campaign/mapcheck.py): a recorded run's inputs replayed
into a fresh mapper, and how much of the true rocks the map held.

The records are made here: a boat driving east along y = 0 past a submerged rock whose
near face it "sees" (sonar points placed on the true outline from the true pose), or
does not; the figures are compared between such runs, never with numbers the code under
test produced."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from support.sonar_synthetic import RANGE, open_water, rock

from common import messages as M
from services.mapper.node import MapperConfig
from services.recorder.mcapfile import McapLog
from services.sonar.angles import grad_to_boat_rad
from services.sonar.node import SonarConfig
from services.sonar.persistence import PersistenceConfig
from sim.campaign import mapcheck as mc

ROCK = mc.Rock(6.0, 1.6, 1.0, -0.2)  # its surface 0.6 m from the boat's line
T0 = 1000.0


def odom(t: float, x: float, y: float, v: float) -> M.Odom:
    """Odometry heading east (yaw 0) at ``v`` m/s."""
    return M.Odom(lat=0.0, lon=0.0, x=x, y=y, yaw=0.0, v=v, omega=0.0, fix_ok=True, hdop=0.8,
                  stamp=t)  # fmt: skip


def drive(seen: bool, odom_offset: tuple[float, float] = (0.0, 0.0), secs: float = 16.0):
    """Records of a 0.5 m/s drive east from (0, 0): truth, odometry (truth + offset),
    sonar points on the rock's face toward the boat (when ``seen``, beyond the 2.5 m blind zone)
    and a grid stamp every 0.1 s."""
    out = []
    for k in range(int(secs * 10)):
        t = T0 + 0.1 * k
        x = 0.5 * (t - T0)
        out.append((t, M.SimTruth.TOPIC, M.SimTruth(x=x, y=0.0, yaw=0.0, v=0.5, collisions=0,
                                                    in_contact=False, stamp=t)))  # fmt: skip
        ox, oy = x + odom_offset[0], odom_offset[1]
        out.append((t, M.Odom.TOPIC, odom(t, ox, oy, 0.5)))
        pts = np.zeros((0, 2))
        if seen:
            a = np.linspace(-math.pi, 0.0, 40)  # the rock's half facing the line (south)
            face = np.column_stack(
                (ROCK.x + ROCK.radius_m * np.cos(a), ROCK.y + ROCK.radius_m * np.sin(a))
            )
            face = face[(np.hypot(face[:, 0] - x, face[:, 1]) > 2.5) & (face[:, 0] > x + 0.6)]
            pts = face - np.array([x, 0.0])  # boat FLU (yaw 0)
        obs = M.SonarObstacles(points=pts.astype(np.float32), clear_angles=np.zeros(0, np.float32),
                               clear_range_m=0.0, stamp=t)  # fmt: skip
        out.append((t, M.SonarObstacles.TOPIC, obs))
        grid = M.OccupancyGrid(origin_x=0.0, origin_y=0.0, resolution=0.5, width=1, height=1,
                               prob=np.zeros((1, 1), np.uint8), stamp=t)  # fmt: skip
        out.append((t, M.OccupancyGrid.TOPIC, grid))
    return out


def figures(records) -> dict:  # noqa: ANN001
    p = mc.CheckParams()
    steps = mc.replay(records, MapperConfig(vehicle_description="heron-sim"), p.memory_s, 166)
    return mc.check(steps, [ROCK], p)


def test_a_rock_the_sonar_saw_is_on_the_map_and_one_it_did_not_is_not() -> None:
    seen, blind = figures(drive(True)), figures(drive(False))
    assert seen["steps"] == blind["steps"] == 160
    assert blind["submerged_surface_mapped"] == 0.0
    assert seen["submerged_surface_mapped"] > 0.4
    # Passing 0.6 m from its surface: unmapped within 1 m of the boat in many grids blind.
    assert blind["unmapped_close_steps"] > 10
    assert seen["unmapped_close_steps"] < blind["unmapped_close_steps"]


def test_the_rocks_are_checked_in_the_odometry_frame() -> None:
    """Odometry 1.5 m east of the truth: the map is built there, and the check moves the
    true rock with it, so the figure is the same as without the error."""
    plain = figures(drive(True))
    off = figures(drive(True, odom_offset=(1.5, 0.0)))
    assert off["submerged_surface_mapped"] == pytest.approx(
        plain["submerged_surface_mapped"], abs=0.05
    )
    # Taken in the true frame instead (no odometry error known), most of it would be missed:
    steps = list(
        mc.replay(
            drive(True, odom_offset=(1.5, 0.0)),
            MapperConfig(vehicle_description="heron-sim"),
            30.0,
            166,
        )
    )
    for s in steps:
        s.odom = s.truth  # type: ignore[assignment]
    wrong = mc.check(steps, [ROCK])
    assert wrong["submerged_surface_mapped"] < plain["submerged_surface_mapped"] - 0.2


def test_openings_between_rocks() -> None:
    a, b = mc.Rock(0.0, 0.0, 1.0, 0.1), mc.Rock(6.0, 0.0, 1.0, -0.1)  # 4 m apart
    far, near = mc.Rock(0.0, 20.0, 1.0, 0.1), mc.Rock(2.5, 0.0, 1.0, 0.1)  # 8 m; 0.5 m
    got = mc.openings([a, b], 2.0, 6.0)
    assert len(got) == 1
    assert np.allclose(got[0][0], [1.0, 0.0]) and np.allclose(got[0][1], [5.0, 0.0])
    assert mc.openings([a, far], 2.0, 6.0) == [] and mc.openings([a, near], 2.0, 6.0) == []


def test_rescan_makes_the_obstacles_again_from_the_pings() -> None:
    """One sweep over a face 5 m ahead of a still boat: the default filter (two scans)
    confirms nothing from it, the arc rule (4 pings) confirms the face."""
    recs = []
    for k in range(40):
        t = T0 + 0.04 * k
        recs.append((t, M.Odom.TOPIC, odom(t, 0.0, 0.0, 0.0)))
        grad = (360 + 2 * k) % 400  # -36 deg .. +34 deg, one sweep
        b = float(grad_to_boat_rad(grad))
        r = 5.0 / math.cos(b)
        x = rock(r, seed=k) if abs(math.degrees(b)) < 20 else open_water(k)
        recs.append(
            (t, M.SonarScan.TOPIC, M.SonarScan(angle=b, range_m=RANGE, intensities=x, stamp=t))
        )
    default = mc.rescan(recs, SonarConfig(), (0.6, 0.0))
    arc = mc.rescan(recs, SonarConfig(persistence=PersistenceConfig(arc_pings=4)), (0.6, 0.0))

    def points(rs) -> np.ndarray:  # noqa: ANN001
        ps = [m.points for _, t, m in rs if t == M.SonarObstacles.TOPIC and len(m.points)]
        return np.concatenate(ps) if ps else np.zeros((0, 2))

    assert len([1 for _, t, _ in default if t == M.SonarObstacles.TOPIC]) == 40
    assert len(points(default)) == 0
    got = points(arc)
    assert len(got) >= 15  # the face spans 40 deg: ~22 pings
    assert np.allclose(got[:, 0], 5.6, atol=0.1)  # on the face (mount 0.6 m + 5 m)


def test_the_cli_reads_a_recorded_mission(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from sim.campaign.cli import main

    d = tmp_path / "rock-garden-09999"
    (d / "run" / "log").mkdir(parents=True)
    assert main(["mapcheck", str(d)]) == 2
    assert "no scenario.toml" in capsys.readouterr().err
    (d / "scenario.toml").write_text(
        f'[[obstacle]]\nkind = "rock"\nx = {ROCK.x}\ny = {ROCK.y}\nradius_m = {ROCK.radius_m}\n'
        f"top_m = {ROCK.top_m}\n"
    )
    assert main(["mapcheck", str(d)]) == 2
    assert "--record" in capsys.readouterr().err
    with McapLog(d / "run" / "log" / "x.mcap", "x") as log:
        for t, topic, m in drive(True):
            log.write(f"asv/x/{topic}", m.encode(), int(t * 1e9))
    assert main(["mapcheck", str(d)]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["steps"] == 160 and out["submerged_surface_mapped"] > 0.4
