"""How far ahead the sonar service, at its default settings, finds a rock that only the sonar
can see (issue 25's campaign: rock-garden-01016 hit it).

The rock and the water are rock-garden-01016's (docs/campaign/missions/rock-garden-01016:
the submerged rock the boat hit, radius 0.67 m, top 0.24 m under the surface, in 2.1 m of
water); the pings are the simulator's echo model at the service's ping settings, the
detector the service's. At normal gain (the default before) this rock was found from 11 m
in 3 of 20 pings and from 12 m in none (in the campaign's recording its echo peaked at
32-44 counts at 11-14 m, under the 50-count threshold), too late for the boat at 1 m/s to
be steered round it once the persistence filter and the mapper had it; at high gain every
ping finds it out to 14 m (``bench/sonar_range.py`` for the other rocks and depths).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mission.graph import MissionGraph
from services.sonar.angles import sector_angles
from services.sonar.detect import detect
from services.sonar.device import ping_settings
from services.sonar.node import SonarConfig
from sim.sonar_model import SonarModelConfig, bearing_to_grad, ping360_profile, sonar_position
from sim.world import Grid, Origin, Rock, World

POSE = (0.0, 0.0, 0.0)


def lake(depth: float, rocks: list[Rock]) -> World:
    n = 80
    grid = Grid(-40.0, -40.0, 1.0, np.ones((n, n), bool), np.full((n, n), depth, np.float32))
    graph = MissionGraph(n_nodes=1, start=0, targets=(), edges=(), stochastic_edges=())
    return World(graph=graph, origin=Origin(46.96, 9.01), grid=grid, blocked={}, rocks=rocks)


def pings(world: World, angle_grad: int, n: int, seed: int) -> list[np.ndarray]:
    cfg = SonarConfig()
    s = ping_settings(cfg.range_m, cfg.n_samples, cfg.gain_setting)
    rng = np.random.default_rng(seed)
    return [
        ping360_profile(
            world,
            POSE,
            angle_grad,
            s.n_samples,
            s.sample_period,
            s.transmit_duration,
            s.gain_setting,
            SonarModelConfig(),
            rng,
        )  # fmt: skip
        for _ in range(n)
    ]


@pytest.mark.parametrize("centre_range_m", [6.0, 10.0, 12.0, 14.0])
def test_submerged_rock_of_rock_garden_01016_found_from_14_m(centre_range_m: float) -> None:
    sx, sy = sonar_position(POSE, SonarModelConfig())
    rock = Rock(sx + centre_range_m, sy, radius=0.67, top=-0.24)
    world = lake(2.08, [rock])
    a = 2 * round(bearing_to_grad(math.atan2(rock.y - sy, rock.x - sx), POSE[2]) / 2)
    face = centre_range_m - rock.radius
    found = 0
    for p in pings(world, a, 20, seed=int(centre_range_m)):
        det = detect(p, SonarConfig().range_m).detection
        found += det is not None and abs(det.range_m - face) <= 1.0
    assert found >= 18, f"{found}/20 pings found the rock at {centre_range_m} m"


def test_open_water_gives_no_detection_at_the_default_gain() -> None:
    world = lake(2.08, [])
    cfg = SonarConfig()
    false = 0
    for a in sector_angles(cfg.sector_deg, cfg.step_deg):
        found = [detect(p, cfg.range_m).detection for p in pings(world, a % 400, 2, a)]
        false += sum(d is not None for d in found)
    assert false == 0
