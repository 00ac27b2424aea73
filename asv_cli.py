"""The ``asv`` command (DESIGN "Commands"), assembled from the subcommands each package
offers; the one module above every package (``common/`` imports nothing above it).

    asv run router|sim|<service> [flags]   one process (systemd units call this)
    asv up --stack FILE [--host H] ...     supervised stack              (common.cli)
    asv status [--once S]                  live table of health/*        (common.cli)
    asv topic list|echo|hz|pub|graph ...   inspect the bus               (common.cli)
    asv mission ...                        offline mission planning      (mission.cli)
    asv sim ...                            simulator tools               (sim.cli)
    asv perception ...                     train, eval, audit, export    (offline.perception.cli)
    asv controller ...                     thrust-model calibration      (offline.controller.cli)
    asv camera calibrate IMAGES ...        stereo calibration            (offline.camera.cli)
    asv campaign run|report ...            simulated mission campaigns   (sim.campaign.cli)
    asv map ...                            occupancy grid: PNG and .npz  (services.mapper.cli)
    asv planner ...                        one offline local plan        (services.planner.cli)
    asv executor report STATE_DIR          the mission report            (services.executor.cli)
    asv tiles build|fetch ...              dashboard base-map tiles      (offline.tiles.cli)
    asv record [-o DIR] [--topics K...]    the bus into MCAP (= asv run recorder)
    asv replay FILE.mcap [--scale N] ...   a log back onto the bus       (services.recorder.replay)
    asv log summary|track|export ...       recorded logs                 (services.recorder.cli)
    asv mission report STATE_DIR           the same (the issue's name; ALIASES)
    asv mission run POLICY --sim ...       a whole mission against the sim (sim.mission)
    asv demo                               the main job (see README)

Bus flags (``--vehicle``, ``--connect``, ``--wait``) default to ``$ASV_VEHICLE`` and
``$ASV_ZENOH_CONNECT`` or the local router ``tcp/127.0.0.1:7447``.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys
from collections.abc import Callable
from pathlib import Path

SERVICES = (
    "executor",
    "perception",
    "sonar",
    "mapper",
    "planner",
    "controller",
    "vehicle",
    "webui",
    "recorder",
    "camera",
)
# `asv GROUP ...` → MODULE.main(argv) (or MODULE:FUNCTION(argv)): each package's own tool
# group, imported when asked for.
GROUPS = {
    "mission": ("mission.cli", "offline mission planning: water, build, solve, show, bench, eval"),
    "sim": ("sim.cli", "simulator tools: render frames; run a mission (asv mission run)"),
    "perception": ("offline.perception.cli", "water segmentation: train, eval, audit, export"),
    "camera": ("offline.camera.cli", "stereo camera: calibrate from checkerboard pairs"),
    "campaign": ("sim.campaign.cli", "randomized simulated missions and their report"),
    "controller": ("offline.controller.cli", "thrust-model calibration against a boat or the sim"),
    "map": ("services.mapper.cli", "occupancy grid: snapshot to PNG and .npz"),
    "planner": ("services.planner.cli", "local planner: one offline plan"),
    "executor": ("services.executor.cli", "policy executor: the mission report of a state dir"),
    "tiles": ("offline.tiles.cli", "base-map tiles for the dashboard: build from a GeoTIFF, fetch"),
    "record": (
        "services.recorder.node:record_main",
        "record the bus into MCAP files (asv run recorder)",
    ),
    "replay": ("services.recorder.replay", "put a recorded MCAP log back onto the bus"),
    "log": ("services.recorder.cli", "recorded logs: summary, track (GPX/GeoJSON/PNG), Foxglove"),
}

# `asv GROUP SUB ...` served by another group's module: `mission/` may not import a service
# or the simulator, so the mission report (the executor's) and the mission run (the
# simulator's) are routed here, above every package.
ALIASES = {("mission", "report"): "executor", ("mission", "run"): "sim"}


def entry_point(name: str) -> Callable[[list[str]], int] | None:
    """``main(argv)`` of ``asv run NAME``: router, sim, or services.NAME.node; None if absent."""
    if name not in ("router", "sim", *SERVICES):
        return None
    module = node_module(name)
    try:
        if importlib.util.find_spec(module) is None:
            return None
    except ModuleNotFoundError:
        return None
    return importlib.import_module(module).main


def available() -> list[str]:
    return [n for n in ("router", "sim", *SERVICES) if entry_point(n) is not None]


def node_module(name: str) -> str:
    """The module of process ``name`` (router, sim or a service)."""
    return {"router": "common.router", "sim": "sim.node"}.get(name, f"services.{name}.node")


def node_classes() -> list[type]:
    """The ``Service`` class of every built process (for ``asv topic graph`` and tests):
    the one whose ``name`` is the process name, in its node module."""
    from common.service import Service

    out: list[type] = []
    for name in available():
        module = importlib.import_module(node_module(name))
        out += [
            c
            for c in vars(module).values()
            if isinstance(c, type) and issubclass(c, Service) and c.name == name
        ]
    return out


def build_parser() -> argparse.ArgumentParser:
    from common.cli import add_commands

    ap = argparse.ArgumentParser(
        prog="asv", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = ap.add_subparsers(dest="cmd", required=True)
    run = sub.add_parser("run", help="run one process (router, sim or a service)", add_help=False)
    run.add_argument("name", nargs="?", help="router, sim, or a service name")
    add_commands(sub)
    for name, (_module, text) in GROUPS.items():
        sub.add_parser(name, help=f"{text} (asv {name} -h)", add_help=False)
    demo = sub.add_parser("demo", help="the main job on embedded defaults")
    demo.add_argument(
        "--duration",
        type=float,
        default=15.0,
        help="seconds the stack runs before the status table is printed",
    )
    demo.add_argument("--out", default="out", help="folder for the demo's files (default out/)")
    demo.add_argument("--stack", default=None, help="stack file (default: the bundled sim.toml)")
    demo.add_argument(
        "--mission",
        choices=("quick", "full", "none"),
        default="quick",
        help="the mission the demo runs against the simulator: quick (start to T4 and back, "
        "~7.5 min at 2x), full (the whole example lake, about an hour at 2x) or none (the stack "
        "for --duration s)",
    )
    demo.add_argument(
        "--time-scale", type=float, default=2.0, help="clock s per wall s of the mission (2)"
    )
    return ap


def cmd_run(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print(f"usage: asv run NAME [flags]; NAME in {', '.join(available())}")
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    main = entry_point(name)
    if main is None:
        print(
            f"asv run: unknown or not yet built process {name!r}; "
            f"available: {', '.join(available())}",
            file=sys.stderr,
        )
        return 2
    return int(main(rest) or 0)


def cmd_demo(args: argparse.Namespace) -> int:
    """The main job: the offline pipeline on the bundled example lake (probability raster
    → graph → exact policy → pictures, ``mission.demo``) and its base-map tiles, then a
    mission against the simulator (``--mission quick``, the default, or ``full``: see
    :func:`_demo_mission`), or with ``--mission none`` the bundled simulator stack
    (``stacks/sim.toml``) for ``--duration`` seconds, ``asv status`` and a map snapshot.

    The stack runs on free loopback ports with a random vehicle id (so the demo runs
    beside ``asv up --sim`` or another demo); ``--stack FILE`` runs that file as it is.
    Bad input (a flag out of bounds, a ``--stack`` file that does not load) is refused,
    exit 2, before anything is written."""
    import time

    from common import bustools
    from common.bus import BusError
    from common.cli import STACKS, check_flags
    from common.config import ConfigError
    from common.supervisor import RunningStack, Stack, load_stack
    from mission.demo import print_summary, run_offline
    from sim.cli import MISSION_FLAGS
    from sim.stack import SimStack

    try:
        check_flags(args, {**MISSION_FLAGS, "--duration": {"ge": 0}})
        given: Stack | None = load_stack(Path(args.stack)) if args.stack else None
    except ConfigError as e:
        print(f"asv demo: {e}", file=sys.stderr)
        return 2
    out = Path(args.out)
    print(
        "== 1/2 offline: example lake, water probability -> graph -> exact policy -> pictures",
        flush=True,
    )
    try:
        res = run_offline(out)
    except (ValueError, OSError) as e:  # LakeGraphError, GraphError, SolverError
        print(f"asv demo: offline pipeline failed: {e}", file=sys.stderr)
        return 2
    print_summary(res)
    tiles = _demo_tiles(out)
    if args.mission != "none" and not args.stack:
        return _demo_mission(args, out, res.policy, tiles)
    try:
        if given is not None:
            stack = given
            running: RunningStack | SimStack = RunningStack(stack)
        else:
            stack = load_stack(STACKS / "sim.toml")
            running = SimStack.like(stack, camera=True)
            if "webui" in running.services:  # the dashboard shows the demo's policy and tiles
                extra = ["--policy", str(res.policy), "--state-dir", str(out / "webui")]
                running.args["webui"] = extra + (["--tiles", str(tiles)] if tiles else [])
    except ConfigError as e:
        print(f"asv demo: {e}", file=sys.stderr)
        return 2
    print(
        f"== 2/2 onboard: the simulator stack for {args.duration:g} s "
        f"(router {running.router}, vehicle {running.vehicle}), then asv status "
        f"and {out / 'map.png'}",
        flush=True,
    )
    with running:
        try:
            bus = running.client()
        except BusError as e:
            print(f"asv demo: {e}", file=sys.stderr)
            return 1
        names = {p.run for p in stack.process if p.run}
        names |= {"router"} if stack.stack.start_router else set()
        silent = bustools.wait_for_health(bus, names, timeout=120.0)
        if silent:
            print(f"asv demo: no health after 120 s from {', '.join(sorted(silent))}", flush=True)
        else:
            print(f"   all {len(names)} processes report health; running", flush=True)
        if isinstance(running, SimStack) and "webui" in running.services:
            print(
                f"   dashboard  http://127.0.0.1:{running.ports['webui']}/?vehicle="
                f"{running.vehicle} (operator token in {out / 'webui' / 'operator-token'})",
                flush=True,
            )
        time.sleep(args.duration)  # the demo's run time itself, once everything is up
        rc = bustools.status(bus, once=2.5)
        if any(p.run == "mapper" for p in stack.process):
            from services.mapper.cli import NoGrid, snapshot, summary

            try:
                snap = snapshot(bus, out / "map.png", timeout=5.0)
                print(summary(snap, out / "map.png"))
            except NoGrid as e:
                print(f"asv demo: {e}", file=sys.stderr)
                rc = rc or 1
        return rc


def _demo_mission(args: argparse.Namespace, out: Path, full: Path, tiles: Path | None) -> int:
    """The demo's second half: ``asv mission run`` of the example lake's policy (``full``)
    or of its quick lake (start → T4 → start) against the bundled scenario (rocks, a log,
    weeds, wind, tree cover at the launch); the report in ``out/mission``."""
    from mission.demo import quick_policy
    from sim.mission import MissionRunError, run_mission, summary

    policy = full if args.mission == "full" else quick_policy(out)
    print(
        f"== 2/2 onboard: the {args.mission} mission ({policy.name}) against the simulator "
        f"at {args.time_scale:g}x, report in {out / 'mission'}",
        flush=True,
    )
    try:
        run = run_mission(
            policy,
            out / "mission",
            scenario="example",
            time_scale=args.time_scale,
            tiles=tiles,
            out=sys.stdout,
        )
    except MissionRunError as e:
        print(f"asv demo: {e}", file=sys.stderr)
        return 1
    print(summary(run), flush=True)
    return 0 if run.report.get("completed") else 1


def _demo_tiles(out: Path) -> Path | None:
    """The example lake's base-map tiles (its water probability as web-mercator tiles,
    ``out/lake.mbtiles``) for the dashboard; None (and why, on stderr) when they cannot be
    built: the demo goes on without a base map."""
    from mission.demo import EXAMPLE
    from offline.tiles import TileError
    from offline.tiles.build import DEMO_ZOOMS, build_tiles

    try:
        s = build_tiles(EXAMPLE / "prob.tif", out / "lake.mbtiles", DEMO_ZOOMS, progress=False)
    except (TileError, OSError) as e:
        print(f"asv demo: no base-map tiles: {e}", file=sys.stderr)
        return None
    print(
        f"   tiles      {s['tiles']} tiles, zoom {s['zooms'][0]}-{s['zooms'][1]}, "
        f"{s['bytes'] / 1e6:.1f} MB in {s['seconds']:.1f} s -> {s['path']}",
        flush=True,
    )
    return Path(s["path"])


def main(argv: list[str] | None = None) -> int:
    from common import clock

    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "run":
        return cmd_run(argv[1:])
    if len(argv) >= 2 and (argv[0], argv[1]) in ALIASES:
        argv = [ALIASES[(argv[0], argv[1])], *argv[1:]]
    if argv and argv[0] in GROUPS:
        module, _, fn = GROUPS[argv[0]][0].partition(":")
        return int(getattr(importlib.import_module(module), fn or "main")(argv[1:]) or 0)
    args = build_parser().parse_args(argv)
    try:
        clock.configure()
    except clock.ClockError as e:
        print(f"asv: {e}", file=sys.stderr)
        return 2
    if args.cmd == "demo":
        return cmd_demo(args)
    from common.cli import run_command

    return run_command(args, node_classes)


if __name__ == "__main__":
    sys.exit(main())
