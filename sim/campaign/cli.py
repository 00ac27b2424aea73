"""``asv campaign ...``: randomized simulated missions and their report (issue 25).

    asv campaign run --missions N --seed S [--workers W | --ray ADDRESS]
                     [--scenario-set random] -o DIR [--time-scale 2] [--stall-s 180]
                     [--timeout-s S] [--record]
    asv campaign report DIR
    asv campaign mapcheck MISSION_DIR [--rescan] [--sonar TOML] [--mapper TOML]

``run`` draws missions ``0..N-1`` (world seeds ``S * 1000 + i``: a synthetic lake, its
exact policy, the true edge outcomes, unmapped obstacles, wind, GPS-degraded zones;
:mod:`sim.campaign.world`), runs each on its own isolated stack (:mod:`sim.campaign.runner`:
free loopback ports, a random vehicle id, ``W`` at a time, default one per two cores; or,
with ``--ray``, as Ray tasks of 2 CPUs each on the cluster at ``ADDRESS``: ``auto``,
``host:6379``, ``ray://host:10001``, or ``local`` for a loopback-only instance on this
machine, :mod:`sim.campaign.raypool`, the optional extra ``asv-nav[ray]``) and appends
one JSON line per finished mission to ``DIR/results.jsonl``; a rerun skips the finished
ones. ``--record``: each mission's whole bus is recorded into its ``run/log/`` (MCAP; the
recorder of ``asv mission run --record``). A line per mission goes to stderr as it
finishes, then the campaign's figures (:func:`sim.campaign.report.summarize`) as JSON on
stdout; the report is written (``DIR/report/``) at the end. ``report`` rewrites the report
from ``results.jsonl``.

``mapcheck`` replays a recorded mission's sensor inputs into a fresh mapper and prints, as
JSON, how much of the true rocks the map held (:mod:`sim.campaign.mapcheck`); ``--rescan``
makes the sonar's obstacles again from its recorded pings, ``--sonar`` / ``--mapper`` are
service config TOMLs (``[persistence]``, ``[map]`` ...) to try instead of the defaults.

Refusals (exit 2, one line): ``--missions`` < 1, ``--workers`` < 1, ``--ray`` with
``--workers`` or with an empty address, ``--ray`` without Ray installed, a
``--time-scale`` outside (0, 16], an unknown scenario set, ``-o`` that is a file.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence
from pathlib import Path

from sim.campaign import hardcases

SCENARIO_SETS = tuple(hardcases.SCENARIO_SETS)
"""The scenario sets ``run`` draws from (the hard cases come with their generators)."""


def _run(a: argparse.Namespace) -> int:
    from sim.campaign.report import Refused, summarize, write_report
    from sim.campaign.results import ResultsLog
    from sim.campaign.runner import RunConfig, print_record, run_campaign

    why = None
    if a.missions < 1:
        why = f"--missions must be >= 1, got {a.missions}"
    elif a.workers is not None and a.workers < 1:
        why = f"--workers must be >= 1, got {a.workers}"
    elif a.ray is not None and a.workers is not None:
        why = "--ray and --workers exclude each other (Ray places the missions by their CPUs)"
    elif a.ray is not None and not a.ray.strip():
        why = "--ray needs an address: auto, HOST:PORT, ray://HOST:PORT or local"
    elif not 0 < a.time_scale <= 16:
        why = f"--time-scale must be in (0, 16], got {a.time_scale}"
    elif a.scenario_set not in SCENARIO_SETS:
        why = f"--scenario-set {a.scenario_set!r}: not one of {', '.join(SCENARIO_SETS)}"
    elif a.out.exists() and not a.out.is_dir():
        why = f"-o {a.out}: exists and is not a folder"
    elif not a.stall_s > 0 or (a.timeout_s is not None and not a.timeout_s > 0):
        why = "--stall-s and --timeout-s must be > 0"
    executor = None
    if not why and a.ray is not None:
        from sim.campaign.raypool import RayExecutor, RayMissingError

        try:
            executor = RayExecutor(a.ray.strip())
        except RayMissingError as e:
            why = str(e)
    if why:
        print(f"asv campaign run: {why}", file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(name)s: %(message)s")
    cfg = RunConfig(
        time_scale=a.time_scale, stall_s=a.stall_s, timeout_s=a.timeout_s, record=a.record
    )
    run_campaign(
        a.out,
        a.missions,
        a.seed,
        a.workers,
        a.scenario_set,
        cfg=cfg,
        on_record=print_record,
        executor=executor,
    )
    records = ResultsLog(a.out).records()
    print(json.dumps(summarize(records)))
    try:
        files = write_report(a.out, records)
    except Refused as e:  # the missions are recorded; `asv campaign report` writes it later
        print(f"asv campaign run: report not written: {e}", file=sys.stderr)
        return 2
    print(f"report: {files['md']}", file=sys.stderr)
    return 0


def _mapcheck(a: argparse.Namespace) -> int:
    from common import config, vehicle
    from services.mapper.node import MapperConfig
    from services.sonar.node import SonarConfig
    from sim.campaign import mapcheck as mc

    try:
        mcap, rocks = mc.mission_log(a.mission)
        desc = vehicle.load(a.vehicle_description)
        mapper = config.load(MapperConfig, a.mapper, {"vehicle_description": str(desc.path)})
        sonar = config.load(SonarConfig, a.sonar)
    except (mc.MapcheckError, config.ConfigError, OSError) as e:
        print(f"asv campaign mapcheck: {e}", file=sys.stderr)
        return 2
    records = mc.read_log(mcap)
    if a.rescan:
        records = mc.rescan(records, sonar, (desc.ping360.forward_m, desc.ping360.left_m))
    params = mc.CheckParams()
    steps = mc.replay(records, mapper, params.memory_s, params.occupied_level)
    print(
        json.dumps(
            {"mission": str(a.mission), "rescan": a.rescan, **mc.check(steps, rocks, params)}
        )
    )
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="asv campaign", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run randomized simulated missions")
    r.add_argument("--missions", type=int, required=True, help="number of missions")
    r.add_argument("--seed", type=int, default=0, help="campaign seed (world seeds S*1000+i)")
    r.add_argument("--workers", type=int, default=None, help="parallel stacks (default cores/2)")
    r.add_argument(
        "--ray",
        metavar="ADDRESS",
        default=None,
        help="run the missions as Ray tasks of 2 CPUs: auto, HOST:PORT, ray://HOST:PORT, local",
    )
    r.add_argument("--scenario-set", default="random", help=f"one of {', '.join(SCENARIO_SETS)}")
    r.add_argument("-o", "--out", type=Path, required=True, help="campaign folder")
    r.add_argument("--time-scale", type=float, default=2.0, help="clock s per wall s (2)")
    r.add_argument("--stall-s", type=float, default=180.0, help="clock s without progress")
    r.add_argument("--timeout-s", type=float, default=None, help="wall-clock cap per mission")
    r.add_argument("--record", action="store_true", help="record each mission's bus (MCAP)")
    rep = sub.add_parser("report", help="write DIR/report/ from DIR/results.jsonl")
    rep.add_argument("dir", help="campaign folder")
    chk = sub.add_parser("mapcheck", help="how much of the true rocks a recorded run's map held")
    chk.add_argument("mission", type=Path, help="mission folder run with --record")
    chk.add_argument("--rescan", action="store_true", help="sonar obstacles again from the pings")
    chk.add_argument("--sonar", type=Path, default=None, help="sonar service config TOML")
    chk.add_argument("--mapper", type=Path, default=None, help="mapper service config TOML")
    chk.add_argument(
        "--vehicle-description", default="heron-sim", help="the run's (default heron-sim)"
    )
    a, rest = ap.parse_known_args(argv)
    if a.cmd == "mapcheck":
        if rest:
            ap.error(f"unrecognized arguments: {' '.join(rest)}")
        return _mapcheck(a)
    if a.cmd == "report":
        from sim.campaign.report import main as report_main

        return report_main([a.dir, *rest])
    if rest:
        ap.error(f"unrecognized arguments: {' '.join(rest)}")
    return _run(a)


if __name__ == "__main__":
    sys.exit(main())
