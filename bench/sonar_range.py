"""Sonar detection-range benchmark (no arguments; JSON on stdout, logs on stderr; ~20 s).

What it measures
    How far ahead the sonar service's per-ping detector (``services.sonar.detect``: the
    paper's threshold + acoustic-shadow rule, Sec. "Obstacle Detection with Sonar") finds a
    rock in the simulator's Ping360 echo model (``sim.sonar_model.ping360_profile``), at
    each of the Ping360's gain settings (0 low, 1 normal, 2 high), and how often it reports
    an obstacle in open water (false detections). Both decide how early the mapper hears
    of a rock only the sonar can see (a submerged one): the autonomy campaign's
    rock-garden failures rock-garden-01014/-01015/-01016 hit such rocks (issue 25).

    Scene (synthetic): a flat-bottomed lake, depth 1.0, 1.5 or 2.5 m; one rock (radius
    0.7 or 1.2 m; top 0.25 m or 0.10 m under the surface, or 0.2 m above it) dead ahead
    of the head at centre ranges 4-20 m (1 m steps; the near face past the 2.5 m blind
    zone); per case 10 pings (own speckle and noise) at the service's settings (20 m
    range, 1200 samples, ``ping_settings``) on the head angle of the service's 2-gradian
    grid nearest the rock. ``detected``: a ping's detection lies within 1 m of the rock's
    near face. Open water: the same depths without a rock, the service's 120 deg sector
    (67 head angles) x 10 sweeps.

Output: per gain (``gain_0``, ``gain_1``, ``gain_2``): ``detect_range_m`` {submerged,
breaking} (the largest centre range up to which every range from 4 m has P(detect) >= 0.8,
the median over the rock cases), ``p_detect_by_range`` (submerged, mean over cases),
``false_per_ping`` (open water); and ``n_pings``, ``seconds``.
"""

from __future__ import annotations

import json
import logging
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT)]

from mission.graph import MissionGraph  # noqa: E402
from services.sonar.angles import sector_angles  # noqa: E402
from services.sonar.detect import detect  # noqa: E402
from services.sonar.device import ping_settings  # noqa: E402
from sim.sonar_model import SonarModelConfig, bearing_to_grad, ping360_profile, sonar_position  # noqa: E402
from sim.world import Grid, Origin, Rock, World  # noqa: E402

log = logging.getLogger("bench.sonar_range")

DEPTHS = (1.0, 1.5, 2.5)
ROCKS = ((0.7, -0.25), (1.2, -0.25), (0.7, -0.10), (1.2, -0.10), (0.7, 0.2), (1.2, 0.2))
RANGES = np.arange(4.0, 21.0, 1.0)
PINGS = 10
POSE = (0.0, 0.0, 0.0)


def world(depth: float, rocks: list[Rock]) -> World:
    n = 120
    grid = Grid(-60.0, -60.0, 1.0, np.ones((n, n), bool), np.full((n, n), depth, np.float32))
    graph = MissionGraph(n_nodes=1, start=0, targets=(), edges=(), stochastic_edges=())
    return World(graph=graph, origin=Origin(46.96, 9.01), grid=grid, blocked={}, rocks=rocks)


def detect_range(p: np.ndarray, threshold: float = 0.8) -> float:
    """The largest range of RANGES up to which every range has p >= threshold (0 if none)."""
    ok = p >= threshold
    if not ok[0]:
        return 0.0
    k = int(np.argmin(ok)) if not ok.all() else len(ok)
    return float(RANGES[k - 1])


def main() -> int:
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(message)s")
    t0 = time.perf_counter()
    cfg = SonarModelConfig()
    sx, sy = sonar_position(POSE, cfg)
    rng = np.random.default_rng(0)
    sector = sector_angles(120.0, 1.8)
    out: dict = {}
    n_pings = 0
    for gain in (0, 1, 2):
        s = ping_settings(20.0, 1200, gain)

        def ping(w: World, a: int, s=s) -> np.ndarray:  # noqa: ANN001
            return ping360_profile(
                w, POSE, a, s.n_samples, s.sample_period, s.transmit_duration, s.gain_setting,
                cfg, rng,
            )  # fmt: skip

        per_case: dict[str, list[np.ndarray]] = {"submerged": [], "breaking": []}
        for depth in DEPTHS:
            for radius, top in ROCKS:
                p = np.zeros(len(RANGES))
                for i, r in enumerate(RANGES):
                    rock = Rock(sx + r, sy, radius, top)
                    w = world(depth, [rock])
                    a = 2 * round(bearing_to_grad(math.atan2(rock.y - sy, rock.x - sx), 0.0) / 2)
                    face = r - radius
                    hits = 0
                    for _ in range(PINGS):
                        det = detect(ping(w, a), s.range_m).detection
                        hits += det is not None and abs(det.range_m - face) <= 1.0
                    p[i] = hits / PINGS
                    n_pings += PINGS
                per_case["submerged" if top < 0 else "breaking"].append(p)
        false = 0
        total = 0
        for depth in DEPTHS:
            w = world(depth, [])
            for _ in range(PINGS):
                for g in sector:
                    false += detect(ping(w, g % 400), s.range_m).detection is not None
                    total += 1
        n_pings += total
        sub = np.array(per_case["submerged"])
        out[f"gain_{gain}"] = {
            "detect_range_m": {
                k: float(np.median([detect_range(p) for p in v])) for k, v in per_case.items()
            },
            "p_detect_by_range": {
                f"{r:g}": round(float(v), 2) for r, v in zip(RANGES, sub.mean(0), strict=True)
            },
            "false_per_ping": false / total,
        }
        log.info("gain %d: %s", gain, out[f"gain_{gain}"]["detect_range_m"])
    out["n_pings"] = n_pings
    out["seconds"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
