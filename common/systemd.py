"""``asv systemd install``: a stack file as systemd units (one per process, and ``asv.target``).

The units run what ``asv up`` would run, from the one definition of it
(``common.supervisor.launches``: the command line, the stack's environment), so a stack
behaves the same under the supervisor and under systemd:

- ``asv-<process>.service`` per process of the stack (of ``--host`` and the host-less
  ones), ``asv-router.service`` when the stack starts the router: ``Type=notify``
  (``READY=1`` from the service runtime, ``common.sdnotify``), ``WatchdogSec=`` 10 s (the
  1 Hz heartbeat x10: a service whose heartbeat stops is killed and restarted),
  ``NotifyAccess=main``, ``Restart=`` from the process's ``restart`` (always, on-failure,
  never = no), ``RestartSec=`` the stack's ``backoff_s`` (systemd restarts at that fixed
  delay; ``StartLimitIntervalSec=0``: it never gives up, as the supervisor),
  ``TimeoutStopSec=`` its ``stop_timeout_s`` (SIGTERM to the unit's control group, then
  SIGKILL), ``WorkingDirectory=`` the stack file's folder, ``Environment=`` the stack's.
- The services are ordered ``After=`` and ``Wants=`` the router's unit (not ``PartOf=``
  it: services ride out a router restart on their own, as under ``asv up``, and a
  router crash must not restart the vehicle bridge) and are ``PartOf=asv.target``, so
  ``systemctl stop|restart asv.target`` acts on them all. Every unit is ordered after
  ``network-online.target`` (the router and the dashboard bind the boat's addresses).
- ``asv.target`` ``Wants=`` every unit and is ``WantedBy=multi-user.target``:
  ``systemctl enable --now asv.target`` starts the stack now and at every boot.

The clock runs at real time under systemd (no shared ``ASV_EPOCH``): a stack with
``time_scale`` other than 1 is refused. Every file written starts with :data:`HEADER`;
:func:`install` refuses to overwrite a file without it (one this tool did not write).
Everything here is pure text generation but :func:`install`'s final write.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from common.fileio import atomic_write_text
from common.supervisor import Launch, Stack, launches

HEADER = "# Written by `asv systemd install` (asv-nav)"
"""The first line of every file this tool writes (what :func:`install` may overwrite)."""
TARGET = "asv.target"
UNIT_PREFIX = "asv-"
DEFAULT_DEST = Path("/etc/systemd/system")
WATCHDOG_S = 10.0
"""``WatchdogSec=`` (s): ten beats of the 1 Hz ``health/*`` heartbeat."""
RESTART = {"always": "always", "on-failure": "on-failure", "never": "no"}
_UNIT_NAME = re.compile(r"^[A-Za-z0-9_.:-]+$")


class SystemdError(ValueError):
    """The stack cannot be written as units, or a file in the way is not ours."""


def unit_name(process: str) -> str:
    """``asv-<process>.service``; SystemdError when the name is not a valid unit name."""
    if not _UNIT_NAME.match(process):
        raise SystemdError(f"process name {process!r} is not usable in a systemd unit name")
    return f"{UNIT_PREFIX}{process}.service"


def _specifiers(text: str) -> str:
    """Escape systemd's ``%`` specifiers (``%%``)."""
    return text.replace("%", "%%")


def _quoted(text: str) -> str:
    """A double-quoted systemd word (C escapes for backslash, quote and control chars)."""
    esc = text.replace("\\", "\\\\").replace('"', '\\"')
    esc = esc.replace("\n", "\\n").replace("\t", "\\t").replace("\r", "\\r")
    return f'"{esc}"'


def exec_word(arg: str) -> str:
    """One ``ExecStart=`` argument: ``%`` and ``$`` escaped (no specifier or variable
    expansion), quoted when it holds whitespace, quotes, backslashes or ``;``."""
    out = _specifiers(arg).replace("$", "$$")
    if out and all(c.isprintable() and c not in " \"'\\;" for c in out):
        return out
    return _quoted(out)


def exec_line(argv: list[str]) -> str:
    """The ``ExecStart=`` value of a command line."""
    return " ".join(exec_word(a) for a in argv)


def env_line(key: str, value: str) -> str:
    """One ``Environment=`` assignment (quoted, ``%`` escaped; ``$`` is literal there)."""
    if not re.match(r"^[A-Za-z_][A-Za-z0-9_]*$", key):
        raise SystemdError(f"environment variable name {key!r} is not valid")
    return f"Environment={_quoted(_specifiers(f'{key}={value}'))}"


@dataclass(frozen=True)
class UnitSet:
    """The unit files of one stack: file name → text (``asv.target`` last)."""

    files: dict[str, str]
    launches: list[Launch]

    def argv(self, process: str) -> list[str]:
        """The command line ``ExecStart=`` runs for ``process``."""
        return next(ln.argv for ln in self.launches if ln.spec.name == process)


def render(stack: Stack, stack_path: Path, asv: Path, host: str = "", user: str = "") -> UnitSet:
    """The units of ``stack`` (read from ``stack_path``) for ``host`` ("" = every process),
    running the ``asv`` executable (an absolute path) as ``user`` ("" = root)."""
    s = stack.stack
    if s.time_scale != 1.0:
        raise SystemdError(
            f"stack.time_scale = {s.time_scale:g}: units run at real time (1), "
            "use `asv up` for a scaled clock"
        )
    if not asv.is_absolute():
        raise SystemdError(f"the asv executable must be an absolute path, got {asv}")
    lns = launches(stack, host=host, epoch=None, asv=[str(asv)])
    if not lns:
        raise SystemdError(f"no process of {stack_path} runs on host {host!r}")
    source = f"{HEADER} from {stack_path}: rerun it rather than edit this file."
    router = unit_name("router") if s.start_router else ""
    files: dict[str, str] = {}
    for ln in lns:
        name = unit_name(ln.spec.name)
        after = ["network-online.target"]
        if router and name != router:
            after.append(router)
        lines = [
            source,
            "[Unit]",
            "Description="
            + _specifiers(f"asv-nav {ln.spec.name} (vehicle {s.vehicle}, stack {stack_path.name})"),
            f"After={' '.join(after)}",
            f"Wants={' '.join(after)}",
            f"PartOf={TARGET}",
            "StartLimitIntervalSec=0",
            "",
            "[Service]",
            "Type=notify",
            "NotifyAccess=main",
            f"ExecStart={exec_line(ln.argv)}",
            f"WorkingDirectory={_specifiers(str(stack.base))}",
            *(env_line(k, v) for k, v in sorted(ln.env.items())),
            *([f"User={_specifiers(user)}"] if user else []),
            f"Restart={RESTART[ln.spec.restart]}",
            f"RestartSec={_ms(s.backoff_s)}",
            f"WatchdogSec={_ms(WATCHDOG_S)}",
            f"TimeoutStopSec={_ms(s.stop_timeout_s)}",
            "",
        ]
        files[name] = "\n".join(lines)
    wants = " ".join(files)
    files[TARGET] = "\n".join(
        [
            source,
            "[Unit]",
            f"Description={_specifiers(f'asv-nav stack {stack_path.name} (vehicle {s.vehicle})')}",
            f"Wants={wants}",
            "After=network-online.target",
            "",
            "[Install]",
            "WantedBy=multi-user.target",
            "",
        ]
    )
    return UnitSet(files, lns)


def _ms(seconds: float) -> str:
    """A systemd time span (``10s``, ``500ms``: whole milliseconds)."""
    ms = max(0, round(seconds * 1000))
    return f"{ms // 1000}s" if ms % 1000 == 0 else f"{ms}ms"


def is_ours(path: Path) -> bool:
    """True when ``path`` starts with :data:`HEADER` (written by this tool)."""
    try:
        with path.open(encoding="utf-8", errors="replace") as f:
            return f.readline().startswith(HEADER)
    except OSError:
        return False


def install(units: UnitSet, dest: Path) -> tuple[list[Path], list[Path]]:
    """Write ``units`` into ``dest`` (created if missing), each file atomically, mode 0644.

    Returns (written, stale): the files written, and the ``asv-*.service`` files of an
    earlier install in ``dest`` that this stack no longer has (left in place). Refuses,
    before writing anything, when a file to be replaced was not written by this tool."""
    foreign = [dest / n for n in units.files if (dest / n).exists() and not is_ours(dest / n)]
    if foreign:
        raise SystemdError(
            "refusing to overwrite files not written by asv systemd install: "
            + ", ".join(str(p) for p in foreign)
        )
    dest.mkdir(parents=True, exist_ok=True)
    written = [atomic_write_text(dest / n, text, mode=0o644) for n, text in units.files.items()]
    stale = sorted(
        p for p in dest.glob(f"{UNIT_PREFIX}*.service") if p.name not in units.files and is_ours(p)
    )
    return written, stale
