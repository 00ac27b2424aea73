"""The ``asv`` subcommands of ``common/`` (DESIGN "Commands"): the supervisor and the bus
tools. The ``asv`` command itself is assembled in the top-level ``asv_cli`` module from
what each package offers; ``common/`` imports nothing above it.

    asv up --stack FILE [--host H] [--time-scale N] supervised stack with restart/backoff
    asv status [--once S]                           live table of health/*
    asv topic list|echo|hz|pub ...                  inspect the bus
    asv topic call KEY JSON                         ask a queryable, print its Reply
    asv topic graph [-o graph.png]                  who publishes and subscribes what
    asv systemd install --stack FILE [--host H]     the stack as systemd units (common.systemd)

Bus flags (``--vehicle``, ``--connect``, ``--wait``: ``common.bus.add_bus_args``)
default to ``$ASV_VEHICLE`` and ``$ASV_ZENOH_CONNECT`` or the local router
``tcp/127.0.0.1:7447``.

Bad input is refused before a file is read or a session opened, with one line on stderr
and exit code 2: every numeric flag against its bounds (:data:`FLAG_BOUNDS`,
:func:`check_flags` on ``common.config.check_number``), every key a tool is given
(``common.bustools.check_topic``), the fields of a message to publish or send.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from common.bus import BusError, add_bus_args, client_from_args
from common.config import ConfigError, check_number

Bounds = dict[str, Any]
"""Keyword arguments of ``common.config.check_number`` (gt, ge, le, integer)."""
FLAG_BOUNDS: dict[str, Bounds] = {
    "--wait": {"ge": 0},
    "--once": {"gt": 0},
    "--duration": {"gt": 0},
    "--timeout": {"gt": 0},
    "--window": {"gt": 0},
    "--rate": {"ge": 0},
    "--match-wait": {"ge": 0},
    "--count": {"ge": 0, "integer": True},
    "--time-scale": {"gt": 0},
}
"""The bounds of the numeric flags of ``up``, ``status`` and ``topic *`` (by flag name)."""
FLAG_BOUNDS_OF: dict[str, dict[str, Bounds]] = {
    "pub": {"--count": {"ge": 1, "integer": True}},
    "up": {"--duration": {"ge": 0}},
}
"""Where one command's flag differs from :data:`FLAG_BOUNDS` (``topic pub --count 0``
publishes nothing; ``up --duration 0`` stops the stack at once)."""

STACKS = Path(__file__).with_name("stacks")
COMMANDS = {
    "up": "start a supervised stack",
    "status": "live table of health/*",
    "topic": "inspect the bus: list, echo, hz, pub, graph",
    "systemd": "the stack as systemd units: install",
}


def check_flags(args: argparse.Namespace, bounds: dict[str, Bounds]) -> None:
    """Refuse (``ConfigError``, e.g. ``--once must be a finite number > 0, got -1.0``) the
    first flag of ``bounds`` (``--name`` → ``check_number`` bounds) that ``args`` holds
    (not None) out of its bounds."""
    for flag, b in bounds.items():
        value = getattr(args, flag.lstrip("-").replace("-", "_"), None)
        if value is not None:
            check_number(flag, value, **b)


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
    """Add ``up``, ``status``, ``topic`` and ``systemd`` to an ``asv`` subparser set."""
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
    tcall = tsub.add_parser("call", help="send a request to a queryable, print its reply")
    tcall.add_argument("topic", help="a queryable: vehicle/command, executor/command, ...")
    tcall.add_argument("fields", help='JSON object, e.g. \'{"op": "arm"}\'')
    tcall.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for a reply")
    for p in (tl, te, th, tpub, tcall):
        add_bus_args(p)
    tg = tsub.add_parser(
        "graph", help="who publishes and subscribes what (the services' declared ports)"
    )
    tg.add_argument("-o", "--output", type=Path, default=None, help="also draw it (PNG)")

    sd = sub.add_parser("systemd", help=COMMANDS["systemd"])
    sdsub = sd.add_subparsers(dest="systemd_cmd", required=True)
    si = sdsub.add_parser(
        "install",
        help="write one unit per process of the stack and asv.target",
        description="Write asv-<process>.service per process of the stack (of --host) and "
        "asv.target into --dest; files not written by this tool are never overwritten.",
    )
    si.add_argument("--stack", type=Path, required=True, help="stack TOML (or a bundled name)")
    si.add_argument("--host", default="", help="only the processes of this host")
    si.add_argument(
        "--dest", type=Path, default=None, help="folder for the units (default /etc/systemd/system)"
    )
    si.add_argument(
        "--asv",
        type=Path,
        default=None,
        help="the asv executable the units run (default: the one beside this Python)",
    )
    si.add_argument("--user", default="", help="run the services as this user (default root)")


def cmd_up(args: argparse.Namespace, nodes: Callable[[], list[Any]] | None = None) -> int:
    """``asv up``; ``nodes()`` gives the node classes, whose declared ports become the
    router's access control on a stack with ``auth = true`` (``common.acl``)."""
    from common.supervisor import StackRunningError, Supervisor, load_stack

    if args.sim and args.stack:
        print("asv up: --sim and --stack are exclusive", file=sys.stderr)
        return 2
    path = stack_path(STACKS / "sim.toml" if args.sim else args.stack or STACKS / "local.toml")
    try:
        check_flags(args, {**FLAG_BOUNDS, **FLAG_BOUNDS_OF["up"]})
        stack = load_stack(path)
    except ConfigError as e:
        print(f"asv up: {e}", file=sys.stderr)
        return 2
    if args.time_scale is not None:
        stack.stack.time_scale = args.time_scale
    ports = {c.name: c.ports() for c in nodes()} if stack.stack.auth and nodes else None
    sup = Supervisor(stack, host=args.host, ports=ports)
    try:
        return sup.run(duration=args.duration)
    except (StackRunningError, ConfigError, BusError) as e:
        print(f"asv up: {e}", file=sys.stderr)
        return 1


def stack_path(path: Path) -> Path:
    """``path``, or the bundled stack of that name (``atom`` → ``common/stacks/atom.toml``)."""
    if not path.exists() and (STACKS / f"{path}.toml").exists():
        return STACKS / f"{path}.toml"
    return path


def default_asv() -> Path:
    """The ``asv`` executable beside this interpreter (a venv's), else the one on PATH."""
    import shutil

    beside = Path(sys.executable).parent / "asv"
    if beside.is_file():
        return beside.absolute()
    found = shutil.which("asv")
    return Path(found).absolute() if found else beside.absolute()


def cmd_systemd(args: argparse.Namespace, nodes: Callable[[], list[Any]] | None = None) -> int:
    """``asv systemd install``: write the units, say what was written and what to run (on
    a stack with ``auth = true`` also its credentials and access control, as ``asv up``)."""
    from common import systemd
    from common.supervisor import load_stack, prepare_auth

    path = stack_path(args.stack)
    asv = (args.asv or default_asv()).absolute()
    dest = args.dest or systemd.DEFAULT_DEST
    try:
        stack = load_stack(path)
        if not asv.is_file():
            raise systemd.SystemdError(f"the asv executable {asv} does not exist (--asv)")
        if stack.stack.auth and nodes is not None:
            try:
                prepare_auth(stack, {c.name: c.ports() for c in nodes()})
            except ConfigError as e:  # a host without the router: the units need a copy
                if stack.stack.start_router:
                    raise
                print(f"asv systemd install: warning: {e}", file=sys.stderr)
        units = systemd.render(stack, path.resolve(), asv, host=args.host, user=args.user)
        written, stale = systemd.install(units, dest)
    except (ConfigError, systemd.SystemdError) as e:
        print(f"asv systemd install: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"asv systemd install: cannot write to {dest}: {e}", file=sys.stderr)
        return 1
    for p in written:
        print(f"wrote {p}")
    for p in stale:
        print(f"stale (no longer in the stack, remove it): {p}")
    if dest.resolve() != systemd.DEFAULT_DEST:
        print(f"(the units are in {dest}: copy or link them to {systemd.DEFAULT_DEST})")
    print("now run (as root):")
    print(f"  systemctl daemon-reload && systemctl enable --now {systemd.TARGET}")
    return 0


def cmd_graph(args: argparse.Namespace, nodes: Callable[[], list[Any]]) -> int:
    """``asv topic graph``: print (and with ``-o`` draw) the declared-port graph."""
    from common.portgraph import draw_graph, format_graph, key_graph

    rows = key_graph(nodes())
    print(format_graph(rows))
    if args.output is not None:
        print(f"drawn to {draw_graph(rows, args.output)}")
    return 0


def check_tool_args(args: argparse.Namespace) -> None:
    """Refuse bad input to a bus tool (``status``, ``topic list|echo|hz|pub|call``) before
    its session opens: ``ConfigError`` for a flag out of bounds, ``bustools.TopicError``
    for a key the command cannot use, ``MessageError`` for the fields of ``pub``/``call``."""
    from common import bustools

    command = getattr(args, "topic_cmd", None) or args.cmd
    check_flags(args, {**FLAG_BOUNDS, **FLAG_BOUNDS_OF.get(command, {})})
    if getattr(args, "topic", None) is not None:
        bustools.check_topic(command, args.topic, getattr(args, "fields", "<JSON>"))
    if command in ("pub", "call"):
        bustools.parse_pub_fields(args.topic, args.fields)


def run_command(args: argparse.Namespace, nodes: Callable[[], list[Any]] = list) -> int:
    """Run a parsed ``up``, ``status``, ``topic`` or ``systemd`` command; the exit code.
    ``nodes()`` gives the node classes for ``topic graph`` (the ``asv`` module knows them)."""
    from common import bustools
    from common.messages import MessageError

    if args.cmd == "up":
        return cmd_up(args, nodes)
    if args.cmd == "systemd":
        return cmd_systemd(args, nodes)
    if args.cmd == "topic" and args.topic_cmd == "graph":
        return cmd_graph(args, nodes)
    name = f"topic {args.topic_cmd}" if args.cmd == "topic" else args.cmd
    try:
        check_tool_args(args)
    except (ConfigError, bustools.TopicError, MessageError) as e:
        print(f"asv {name}: {e}", file=sys.stderr)
        return 2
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
        if args.topic_cmd == "call":
            return bustools.topic_call(bus, args.topic, args.fields, args.timeout)
        return bustools.topic_pub(
            bus, args.topic, args.fields, args.rate, args.count, args.match_wait
        )
    finally:
        bus.close()
