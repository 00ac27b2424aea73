"""The ``asv`` subcommands of ``common/`` (DESIGN "Commands"): the supervisor and the bus
tools. The ``asv`` command itself is assembled in the top-level ``asv_cli`` module from
what each package offers; ``common/`` imports nothing above it.

    asv up --stack FILE [--host H] [--time-scale N] supervised stack with restart/backoff
    asv status [--once S]                           live table of health/*
    asv topic list|echo|hz|pub ...                  inspect the bus
    asv topic graph [-o graph.png]                  who publishes and subscribes what

Bus flags (``--vehicle``, ``--connect``, ``--wait``: ``common.bus.add_bus_args``)
default to ``$ASV_VEHICLE`` and ``$ASV_ZENOH_CONNECT`` or the local router
``tcp/127.0.0.1:7447``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from common.bus import BusError, add_bus_args, client_from_args

STACKS = Path(__file__).with_name("stacks")
COMMANDS = {
    "up": "start a supervised stack",
    "status": "live table of health/*",
    "topic": "inspect the bus: list, echo, hz, pub, graph",
}


def parse_or_usage(
    parser: argparse.ArgumentParser, argv: Sequence[str] | None, usage: str
) -> argparse.Namespace | None:
    """``parser.parse_args`` of ``argv`` (``sys.argv[1:]`` when None); None, with ``usage``
    on stderr, when there are no arguments at all (the tool groups exit 2 then)."""
    args_in = list(sys.argv[1:] if argv is None else argv)
    if not args_in:
        print(usage, file=sys.stderr)
        return None
    return parser.parse_args(args_in)


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Add ``up``, ``status`` and ``topic`` to an ``asv`` subparser set."""
    up = sub.add_parser("up", help=COMMANDS["up"])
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

    st = sub.add_parser("status", help=COMMANDS["status"])
    add_bus_args(st)
    st.add_argument(
        "--once",
        type=float,
        default=None,
        metavar="S",
        help="listen S seconds, print the table once and exit",
    )

    tp = sub.add_parser("topic", help=COMMANDS["topic"])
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
        add_bus_args(p)
    tg = tsub.add_parser(
        "graph", help="who publishes and subscribes what (the services' declared ports)"
    )
    tg.add_argument("-o", "--output", type=Path, default=None, help="also draw it (PNG)")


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


def cmd_graph(args: argparse.Namespace, nodes: Callable[[], list[Any]]) -> int:
    """``asv topic graph``: print (and with ``-o`` draw) the declared-port graph."""
    from common.portgraph import draw_graph, format_graph, key_graph

    rows = key_graph(nodes())
    print(format_graph(rows))
    if args.output is not None:
        print(f"drawn to {draw_graph(rows, args.output)}")
    return 0


def run_command(args: argparse.Namespace, nodes: Callable[[], list[Any]] = list) -> int:
    """Run a parsed ``up``, ``status`` or ``topic`` command; the process exit code.
    ``nodes()`` gives the node classes for ``topic graph`` (the ``asv`` module knows them)."""
    from common import bustools

    if args.cmd == "up":
        return cmd_up(args)
    if args.cmd == "topic" and args.topic_cmd == "graph":
        return cmd_graph(args, nodes)
    try:
        bus = client_from_args(args)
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
