"""The ``asv`` command (DESIGN "Commands").

    asv run router|<service>|sim [service flags]   one process (systemd units call this)
    asv up --stack FILE [--host H] [--time-scale N] supervised stack with restart/backoff
    asv status [--once S]                           live table of health/*
    asv topic list|echo|hz|pub ...                  inspect the bus
    asv mission solve|bench ...                     offline mission planning (PCCTP)
    asv demo                                        the main job (see README)

Bus flags (``--vehicle``, ``--connect``) default to ``$ASV_VEHICLE`` and
``$ASV_ZENOH_CONNECT`` or the local router ``tcp/127.0.0.1:7447``.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys
from collections.abc import Callable
from pathlib import Path

from common import clock

SERVICES = (
    "executor",
    "perception",
    "sonar",
    "mapper",
    "planner",
    "controller",
    "vehicle",
    "webui",
)
STACKS = Path(__file__).with_name("stacks")
TOOLS = {
    "mission": "mission.cli",
    "sim": "sim.cli",
    "controller": "services.controller.cli",
    "perception": "services.perception.cli",
    "map": "services.mapper.cli",
}  # `asv mission ...` → mission.cli.main


def entry_point(name: str) -> Callable[[list[str]], int] | None:
    """``main(argv)`` of ``asv run NAME``: router, sim, or services.NAME.node; None if absent."""
    if name == "router":
        module = "common.router"
    elif name == "sim":
        module = "sim.node"
    elif name in SERVICES:
        module = f"services.{name}.node"
    else:
        return None
    try:
        if importlib.util.find_spec(module) is None:
            return None
    except ModuleNotFoundError:
        return None
    return importlib.import_module(module).main


def available() -> list[str]:
    return [n for n in ("router", "sim", *SERVICES) if entry_point(n) is not None]


def bus_args(ap: argparse.ArgumentParser) -> None:
    """``--vehicle`` and ``--connect`` (repeatable) of a tool that joins the bus as a client."""
    ap.add_argument("--vehicle", default="", help="vehicle id (default $ASV_VEHICLE or heron)")
    ap.add_argument(
        "--connect",
        action="append",
        default=None,
        help="Zenoh endpoint (repeatable; default $ASV_ZENOH_CONNECT or the local "
        "router tcp/127.0.0.1:7447)",
    )
    ap.add_argument(
        "--wait",
        type=float,
        default=5.0,
        metavar="S",
        help="wait up to S seconds for the router, then say it is unreachable (exit 2)",
    )


def open_bus(args: argparse.Namespace):  # noqa: ANN201 - returns common.bus.Bus
    """A client :class:`~common.bus.Bus` from :func:`bus_args` options, connected to its
    router within ``--wait`` seconds; ``BusError`` naming the router otherwise."""
    from common.bus import Bus, BusConfig, BusError

    bus = Bus(BusConfig(mode="client", connect=args.connect or [], vehicle=args.vehicle))
    try:
        bus.require_connected(args.wait)
    except BusError:
        bus.close()
        raise
    return bus


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="asv", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = ap.add_subparsers(dest="cmd", required=True)

    run = sub.add_parser("run", help="run one process", add_help=False)
    run.add_argument("name", nargs="?", help="router, sim, or a service name")

    up = sub.add_parser("up", help="start a supervised stack")
    up.add_argument(
        "--stack",
        type=Path,
        default=None,
        help=f"stack TOML (bundled: {', '.join(sorted(p.stem for p in STACKS.glob('*.toml')))})",
    )
    up.add_argument("--sim", action="store_true", help="the bundled simulator stack (sim.toml)")
    up.add_argument("--host", default="", help="start only the processes of this host")
    up.add_argument("--time-scale", type=float, default=None, help="override stack.time_scale")
    up.add_argument(
        "--duration",
        type=float,
        default=None,
        help="stop the stack after this many seconds (default: until Ctrl-C)",
    )

    st = sub.add_parser("status", help="live table of health/*")
    bus_args(st)
    st.add_argument(
        "--once",
        type=float,
        default=None,
        metavar="S",
        help="listen S seconds, print the table once and exit",
    )

    tp = sub.add_parser("topic", help="inspect the bus")
    tsub = tp.add_subparsers(dest="topic_cmd", required=True)
    tl = tsub.add_parser("list", help="keys seen, their types and rates")
    tl.add_argument("--duration", type=float, default=2.0)
    te = tsub.add_parser("echo", help="print decoded messages")
    te.add_argument("topic")
    te.add_argument("--count", type=int, default=0, help="stop after N messages (0 = forever)")
    te.add_argument("--timeout", type=float, default=None)
    th = tsub.add_parser("hz", help="receive rate")
    th.add_argument("topic")
    th.add_argument("--window", type=float, default=5.0)
    th.add_argument("--duration", type=float, default=None)
    tpub = tsub.add_parser("pub", help="publish a message from JSON fields")
    tpub.add_argument("topic")
    tpub.add_argument("fields", help='JSON object, e.g. \'{"left": 0.2, "right": 0.2}\'')
    tpub.add_argument("--rate", type=float, default=0.0)
    tpub.add_argument("--count", type=int, default=1)
    tpub.add_argument(
        "--match-wait",
        type=float,
        default=2.0,
        metavar="S",
        help="wait up to S seconds for a subscriber of the topic before the first message",
    )
    for p in (tl, te, th, tpub):
        bus_args(p)

    sub.add_parser("mission", help="offline mission planning: solve, bench (asv mission -h)")
    demo = sub.add_parser("demo", help="the main job on embedded defaults")
    demo.add_argument(
        "--duration",
        type=float,
        default=15.0,
        help="seconds the stack runs before the status table is printed",
    )
    demo.add_argument("--out", default="out", help="folder for the demo's files (default out/)")
    demo.add_argument("--stack", default=None, help="stack file (default: the bundled sim.toml)")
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


def cmd_up(args: argparse.Namespace) -> int:
    from common.config import ConfigError
    from common.supervisor import Supervisor, load_stack

    if args.sim and args.stack:
        print("asv up: --sim and --stack are exclusive", file=sys.stderr)
        return 2
    path = STACKS / "sim.toml" if args.sim else args.stack or STACKS / "local.toml"
    if not path.exists() and (STACKS / f"{path}.toml").exists():
        path = STACKS / f"{path}.toml"
    try:
        stack = load_stack(path)
    except ConfigError as e:
        print(f"asv up: {e}", file=sys.stderr)
        return 2
    if args.time_scale is not None:
        stack.stack.time_scale = args.time_scale
    sup = Supervisor(stack, host=args.host)
    return sup.run(duration=args.duration)


def cmd_demo(args: argparse.Namespace) -> int:
    """The main job so far: the offline pipeline on the bundled example lake (probability
    raster → graph → exact policy → pictures, ``mission.demo``), then the bundled simulator
    stack (``stacks/sim.toml``: router, simulator, vehicle bridge, controller, perception,
    sonar, mapper) for ``--duration`` seconds, ``asv status`` and a map snapshot.

    The stack runs on free loopback ports with a random vehicle id (so the demo runs
    beside ``asv up --sim`` or another demo); ``--stack FILE`` runs that file as it is."""
    import time

    from common import bustools
    from common.bus import BusError
    from common.config import ConfigError
    from common.supervisor import RunningStack, load_stack
    from mission.demo import print_summary, run_offline
    from sim.stack import SimStack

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
    try:
        if args.stack:
            stack = load_stack(Path(args.stack))
            running: RunningStack | SimStack = RunningStack(stack)
        else:
            stack = load_stack(STACKS / "sim.toml")
            running = SimStack.like(stack, camera=True)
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
        time.sleep(args.duration)  # the demo's run time itself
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


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "run":
        return cmd_run(argv[1:])
    if argv and argv[0] in TOOLS:
        # Offline tool groups live beside common/ and are imported only when asked for.
        return int(importlib.import_module(TOOLS[argv[0]]).main(argv[1:]) or 0)
    args = build_parser().parse_args(argv)
    try:
        clock.configure()
    except clock.ClockError as e:
        print(f"asv: {e}", file=sys.stderr)
        return 2
    if args.cmd == "up":
        return cmd_up(args)
    if args.cmd == "demo":
        return cmd_demo(args)
    from common import bustools
    from common.bus import BusError

    try:
        bus = open_bus(args)
    except BusError as e:
        print(f"asv {args.cmd}: {e}", file=sys.stderr)
        return 2
    try:
        if args.cmd == "status":
            return bustools.status(bus, args.once)
        if args.topic_cmd == "list":
            return bustools.topic_list(bus, args.duration)
        if args.topic_cmd == "echo":
            return bustools.topic_echo(bus, args.topic, args.count, args.timeout)
        if args.topic_cmd == "hz":
            return bustools.topic_hz(bus, args.topic, args.window, args.duration)
        from common.messages import MessageError

        try:
            return bustools.topic_pub(
                bus, args.topic, args.fields, args.rate, args.count, args.match_wait
            )
        except MessageError as e:
            print(f"asv topic pub: {e}", file=sys.stderr)
            return 2
    finally:
        bus.close()


if __name__ == "__main__":
    sys.exit(main())
