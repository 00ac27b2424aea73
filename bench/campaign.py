"""The autonomy campaign's benchmark (issue 25): JSON on stdout, logs on stderr.

    python bench/campaign.py --quick          # 4 hard-case missions (482 s here on 2 cores)
    python bench/campaign.py                  # the full campaign (150 missions: many hours)

Runs :func:`sim.campaign.runner.run_campaign` into ``out/campaign-quick`` (or
``out/campaign``; a rerun skips the finished missions) and prints
:func:`sim.campaign.report.summarize`'s keys: ``missions``, ``completed_rate``,
``interventions_per_mission``, ``collisions``, ``rock_garden_success`` (None until the
rock-garden scenario set runs), ``edge_decisions_correct_rate``, plus ``wall_s``.
``--quick`` runs :data:`QUICK`: the two hard cases whose run ends on an early verdict
(:mod:`sim.campaign.hardcases`: the boat past the rock garden or the log, or its first
collision), two missions each, to keep four missions under ten minutes (a random mission
on the smallest lake the issue allows takes 3.5-5 min: sailing out, sampling and home;
these four took 50-230 s each, 482 s in all on 6ea1127, the time varying with where and
how each run ends);
its ``completed_rate`` is 0 (a mission ended on a verdict is not completed) and its
``edge_decisions_correct_rate`` None (no stochastic edge is decided before the verdict).
The full run draws :data:`FULL` missions per scenario set (``random`` and the hard cases)
at the default :class:`~sim.campaign.world.WorldConfig`.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

QUICK = {"rock-garden": 2, "log": 2}
"""``--quick``: missions per scenario set (the issue asks 4 missions in < 10 minutes)."""
FULL = {"random": 50, "rock-garden": 20, "log": 20, "weeds": 20, "canopy": 20, "gusts": 20}
"""The full campaign: missions per scenario set (issue 25: >= 50 random + 20 per hard case)."""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help=f"{sum(QUICK.values())} missions")
    ap.add_argument("--out", type=Path, default=None, help="campaign folder")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(name)s: %(message)s")
    from sim.campaign.report import summarize, write_report
    from sim.campaign.results import ResultsLog
    from sim.campaign.runner import RunConfig, print_record, run_campaign
    from sim.campaign.world import WorldConfig

    out = a.out or ROOT / "out" / ("campaign-quick" if a.quick else "campaign")
    plan = QUICK if a.quick else FULL
    wcfg = WorldConfig()
    t0 = time.monotonic()
    for scenario_set, n in plan.items():
        run_campaign(out, n, a.seed, workers=1, scenario_set=scenario_set, wcfg=wcfg,
                     cfg=RunConfig(), on_record=print_record)  # fmt: skip
    records = ResultsLog(out).records()
    write_report(out, records)
    s = summarize(records)
    keys = ("missions", "completed_rate", "interventions_per_mission", "collisions",
            "rock_garden_success", "edge_decisions_correct_rate")  # fmt: skip
    print(json.dumps({**{k: s.get(k) for k in keys}, "wall_s": round(time.monotonic() - t0)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
