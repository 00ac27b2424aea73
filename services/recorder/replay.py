"""``asv replay FILE.mcap``: put a recorded log's messages back on the bus with their
original spacing (scaled) and their stamps shifted to now, e.g. to re-run perception, the
mapper and the planner on a recorded mission.

    asv replay FILE.mcap [--scale N] [--topics KEY ...] [--start S] [--end S]
                         [--with-health] [--with-sim] [--with-thrust] [--salvage]
                         [--progress S] [--vehicle V] [--connect EP] [--wait S]

What is sent when, with which stamp, and what is left out (``<key>/meta`` channels ever;
``health/**``, ``sim/**`` and ``control/thrust`` unless asked for) is the pure
:mod:`services.recorder.schedule`; this module is the shell: it reads the file
(:mod:`services.recorder.mcapfile`, strictly unless ``--salvage``: the whole file is
checked before anything is published), publishes on the replaying bus (``Bus.publish_raw``
on the recorded key suffix, under *this* bus's vehicle id, ``--vehicle``, whatever vehicle
recorded it; the QoS of the key's message type) at the due times of the replay clock
(``common.clock``: ``ASV_TIME_SCALE`` applies, ``--scale`` on top of it), prints a
progress line to stderr every ``--progress`` clock seconds and a summary at the end.

``--topics``: key expressions under ``asv/<vehicle>/`` (``nav/odom sonar/* perception/*``);
``--start`` / ``--end``: seconds of log time from the log's first message.

Exit codes: 0 replayed; 2 bad flags (one line), a file that does not read (the
``McapFormatError`` message, naming the byte offset), or an unreachable router;
130 stopped by Ctrl-C or SIGTERM (what was sent so far is summarised).
"""

from __future__ import annotations

import argparse
import collections
import signal
import sys
import threading
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn, Protocol, TextIO

from common import clock
from services.recorder.schedule import NS, Scheduled, Selection, schedule

if TYPE_CHECKING:
    from services.recorder.mcapfile import FileInfo

PROG = "asv replay"
USAGE = (
    "usage: asv replay FILE.mcap [--scale N] [--topics KEY ...] [--start S --end S] "
    "(see asv replay --help)"
)


class ReplayClock(Protocol):
    """The replay's time source (clock seconds, ``common.clock``'s in use)."""

    def now(self) -> float:
        """Clock seconds now."""
        ...

    def wait_until(self, t: float) -> bool:
        """Block until clock time ``t`` (at once when it has passed); False when the replay
        was asked to stop meanwhile."""
        ...


class SystemClock:
    """:class:`ReplayClock` on ``common.clock`` (its time scale applies); ``stop`` ends a
    wait early."""

    def __init__(self, stop: threading.Event | None = None) -> None:
        self.stop = stop or threading.Event()

    def now(self) -> float:
        return clock.now()

    def wait_until(self, t: float) -> bool:
        while not self.stop.is_set():
            dt = t - clock.now()
            if dt <= 0:
                return True
            if self.stop.wait(clock.to_wall(dt)):
                break
        return False


@dataclass
class ReplayResult:
    """What a replay sent: ``published`` messages (per key suffix in ``per_topic``),
    ``log_s`` log seconds covered (the last sent message's, from the replay's origin),
    ``max_lag_s`` the latest a message went out after its due time (clock s),
    ``stopped`` True when asked to stop before the end, ``shift_s`` the stamp shift."""

    published: int = 0
    per_topic: collections.Counter[str] = field(default_factory=collections.Counter)
    log_s: float = 0.0
    max_lag_s: float = 0.0
    stopped: bool = False
    shift_s: float | None = None


def play(
    items: Iterable[Scheduled],
    publish: Callable[[str, bytes, str], None],
    rclock: ReplayClock,
    progress: Callable[[ReplayResult], None] | None = None,
    progress_s: float = 5.0,
    result: ReplayResult | None = None,
) -> ReplayResult:
    """Send each scheduled item with ``publish(suffix, payload, qos)`` at its due time on
    ``rclock``; ``progress(result)`` every ``progress_s`` clock seconds. Returns what was
    sent (``stopped`` when ``rclock.wait_until`` said stop), counted into ``result`` when
    given (so that an interrupted caller still has the counts)."""
    res = result if result is not None else ReplayResult()
    last_progress: float | None = None
    for it in items:
        if not rclock.wait_until(it.at_s):
            res.stopped = True
            break
        t = rclock.now()
        if res.shift_s is None:
            res.shift_s = it.shift_s
        publish(it.suffix, it.payload, it.qos)
        res.published += 1
        res.per_topic[it.suffix] += 1
        res.log_s = it.log_s
        res.max_lag_s = max(res.max_lag_s, t - it.at_s)
        if progress is not None:
            if last_progress is None:
                last_progress = t
            elif t - last_progress >= progress_s:
                last_progress = t
                progress(res)
    return res


def replay_file(
    path: str | Path,
    publish: Callable[[str, bytes, str], None],
    selection: Selection | None = None,
    scale: float = 1.0,
    rclock: ReplayClock | None = None,
    salvage: bool = False,
    out: TextIO | None = None,
    progress_s: float = 5.0,
    file_info: FileInfo | None = None,
    result: ReplayResult | None = None,
) -> ReplayResult:
    """Replay one MCAP file through ``publish`` (see the module docstring). The file is
    checked whole first (``mcapfile.info``, raising ``McapFormatError``; ``file_info``: that
    already done), so a bad file publishes nothing. Progress lines go to ``out`` (None:
    none). ``ReplayResult.shift_s``: the stamp shift (``t0`` minus the first kept record's
    log time, s). ``result``: counted into (see :func:`play`)."""
    from services.recorder import mcapfile

    sel = selection or Selection()
    rclock = rclock or SystemClock()
    fi = file_info or mcapfile.info(path, salvage=salvage)
    res = result if result is not None else ReplayResult()
    if fi.start_ns is None:
        return res
    start_ns, end_ns = sel.window_ns(fi.start_ns)
    last_ns = fi.end_ns if fi.end_ns is not None else fi.start_ns
    if end_ns is not None:
        last_ns = min(end_ns, last_ns)
    total_s = max(0.0, (last_ns - (start_ns or fi.start_ns)) / NS)
    records = mcapfile.iter_records(
        path, keys=sel.keys(), start_ns=start_ns, end_ns=end_ns, salvage=salvage
    )
    t0 = rclock.now()
    items = schedule(records, t0, scale, sel)

    def report(r: ReplayResult) -> None:
        if out is not None:
            print(
                f"{PROG}: {r.log_s:7.1f} / {total_s:.1f} s of the log, {r.published} "
                f"messages, lag {r.max_lag_s:.2f} s",
                file=out,
                flush=True,
            )

    return play(items, publish, rclock, report, progress_s, res)


def summary(res: ReplayResult, path: str | Path) -> str:
    """One line: what was replayed from ``path``."""
    top = ", ".join(f"{k} {n}" for k, n in res.per_topic.most_common(6))
    more = f" (+{len(res.per_topic) - 6} keys)" if len(res.per_topic) > 6 else ""
    how = "stopped after" if res.stopped else "replayed"
    shift = f", stamps {res.shift_s:+.6f} s" if res.shift_s is not None else ""
    return (
        f"{PROG}: {how} {res.published} messages, {res.log_s:.1f} s of {Path(path).name} "
        f"(max lag {res.max_lag_s:.2f} s{shift}): {top or 'nothing selected'}{more}"
    )


# -- the command ------------------------------------------------------------------------
class _Parser(argparse.ArgumentParser):
    """argparse with one-line refusals (``asv replay: ...``, exit 2)."""

    def error(self, message: str) -> NoReturn:
        print(f"{PROG}: {message}", file=sys.stderr)
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    from common.bus import add_bus_args

    ap = _Parser(
        prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "file", type=Path, help="the .mcap (or unfinished .mcap.part) to replay (put it first)"
    )
    ap.add_argument(
        "--scale",
        type=float,
        default=1.0,
        help="log seconds per clock second (2 = twice as fast; default 1)",
    )
    ap.add_argument(
        "--topics",
        nargs="+",
        action="extend",
        default=[],
        metavar="KEY",
        help="only these key expressions under asv/<vehicle>/ (nav/odom sonar/*; default all)",
    )
    ap.add_argument("--start", type=float, default=None, metavar="S", help="from S s of log time")
    ap.add_argument("--end", type=float, default=None, metavar="S", help="to S s of log time")
    ap.add_argument("--with-health", action="store_true", help="also replay health/**")
    ap.add_argument("--with-sim", action="store_true", help="also replay sim/** (sim/truth)")
    ap.add_argument("--with-thrust", action="store_true", help="also replay control/thrust")
    ap.add_argument(
        "--salvage", action="store_true", help="read a cut file up to its last complete record"
    )
    ap.add_argument(
        "--progress",
        type=float,
        default=5.0,
        metavar="S",
        help="a progress line every S clock seconds (default 5)",
    )
    add_bus_args(ap)
    return ap


def parse(argv: Sequence[str] | None) -> tuple[argparse.Namespace, Selection]:
    """Parse and check the flags (one-line ``SystemExit(2)`` on bad ones, before any file is
    read or session opened); the options and the :class:`Selection`."""
    from common import bustools
    from common.config import ConfigError, check_number

    args_in = list(sys.argv[1:] if argv is None else argv)
    if not args_in:
        print(USAGE, file=sys.stderr)
        raise SystemExit(2)
    ap = build_parser()
    args = ap.parse_args(args_in)
    try:
        check_number("--scale", args.scale, gt=0)
        check_number("--progress", args.progress, gt=0)
        check_number("--wait", args.wait, ge=0)
        for flag in ("start", "end"):
            if getattr(args, flag) is not None:
                check_number(f"--{flag}", getattr(args, flag), ge=0)
        for t in args.topics:
            bustools.check_topic("hz", t)
        sel = Selection(
            topics=tuple(args.topics),
            start_s=args.start,
            end_s=args.end,
            with_health=args.with_health,
            with_sim=args.with_sim,
            with_thrust=args.with_thrust,
        )
    except (ConfigError, bustools.TopicError) as e:
        ap.error(str(e))
    except ValueError as e:  # Selection: --end not after --start
        ap.error(str(e).replace("end_s", "--end").replace("start_s", "--start"))
    if not args.file.is_file():
        ap.error(f"{args.file}: no such file")
    return args, sel


def main(argv: Sequence[str] | None = None) -> int:
    """``asv replay``; the exit code (see the module docstring)."""
    try:
        args, sel = parse(argv)
    except SystemExit as e:
        return int(e.code or 0)
    from common.bus import BusError, client_from_args
    from services.recorder import mcapfile
    from services.recorder.mcapfile import McapFormatError

    try:
        clock.configure()
        fi = mcapfile.info(args.file, salvage=args.salvage)
    except clock.ClockError as e:
        print(f"{PROG}: {e}", file=sys.stderr)
        return 2
    except McapFormatError as e:
        print(f"{PROG}: {e}", file=sys.stderr)
        return 2
    try:
        bus = client_from_args(args)
    except BusError as e:
        print(f"{PROG}: {e}", file=sys.stderr)
        return 2
    stop = threading.Event()
    old = _on_sigterm(stop)
    rclock = SystemClock(stop)
    excluded = ", ".join(sel.excluded())
    print(
        f"{PROG}: {args.file.name}: {describe(fi)} onto asv/{bus.vehicle}/ at {args.scale:g}x "
        f"(left out: <key>/meta{', ' + excluded if excluded else ''})",
        file=sys.stderr,
        flush=True,
    )
    res = ReplayResult()
    try:
        replay_file(
            args.file,
            bus.publish_raw,
            sel,
            args.scale,
            rclock,
            args.salvage,
            sys.stderr,
            args.progress,
            fi,
            res,
        )
    except KeyboardInterrupt:
        stop.set()
        res.stopped = True
    except McapFormatError as e:  # changed under us after the check
        print(f"{PROG}: {e}", file=sys.stderr)
        return 2
    finally:
        _restore(old)
        bus.close()
    print(summary(res, args.file), file=sys.stderr, flush=True)
    return 130 if res.stopped or stop.is_set() else 0


def describe(fi: FileInfo) -> str:
    """A file's ``info`` in a few words: messages, channels, duration, state."""
    dur = (fi.end_ns - fi.start_ns) / NS if fi.start_ns is not None and fi.end_ns else 0.0
    state = "finished" if fi.finished else "unfinished"
    if fi.truncated_at is not None:
        state += f", cut at byte {fi.truncated_at}"
    return f"{fi.messages} messages, {len(fi.channels)} channels, {dur:.1f} s ({state})"


def _on_sigterm(stop: threading.Event) -> dict[int, object] | None:
    """SIGINT and SIGTERM set ``stop`` (main thread only); the previous handlers, to
    restore. Both explicitly: a process started in the background by a shell inherits
    SIGINT ignored, and Python then raises no KeyboardInterrupt."""
    if threading.current_thread() is not threading.main_thread():
        return None
    return {
        sig: signal.signal(sig, lambda _s, _f: stop.set())
        for sig in (signal.SIGINT, signal.SIGTERM)
    }


def _restore(old: dict[int, object] | None) -> None:
    if old is not None and threading.current_thread() is threading.main_thread():
        for sig, handler in old.items():
            signal.signal(sig, handler)  # type: ignore[arg-type]


if __name__ == "__main__":
    sys.exit(main())


__all__ = [
    "ReplayClock",
    "ReplayResult",
    "SystemClock",
    "build_parser",
    "describe",
    "main",
    "play",
    "replay_file",
    "summary",
]
