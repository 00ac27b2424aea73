"""``asv controller ...``: the controller's offline tools.

asv controller calibrate [--sim | --connect EP] [--vehicle-description NAME] [-o FILE]
                         [--force] [--settle S] [--measure S]

``calibrate`` (:mod:`offline.controller.calibrate`) never replaces an existing gains file
(the description's own, e.g. the committed ``heron-sim.gains.toml``, or ``-o FILE``)
unless ``--force`` is given: without it the command refuses (exit 2, one line) before any
stack starts or bus opens, and says how to write a new file instead. ``--settle`` and
``--measure`` must be finite numbers > 0.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from common.config import ConfigError, check_number

USAGE = (
    "usage: asv controller calibrate [--sim | --connect EP] [--vehicle-description NAME] "
    "[-o FILE] [--force] [--settle S] [--measure S] (see --help; --force: replace an "
    "existing gains file)"
)


def _calibrate_args(args: list[str]) -> argparse.Namespace:
    """The options of ``calibrate`` that decide where the gains go and how long it drives,
    plus ``--force`` (the rest is ``calibrate``'s own to parse). Exact spellings only: an
    abbreviation is not taken for one of these, so the check errs on the side of refusing."""
    ap = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    ap.add_argument("--force", action="store_true")
    ap.add_argument("--sim", action="store_true")
    ap.add_argument("--vehicle-description", default="")
    ap.add_argument("-o", "--output", type=Path, default=None)
    ap.add_argument("--settle", type=float, default=None)
    ap.add_argument("--measure", type=float, default=None)
    known, _ = ap.parse_known_args(args)
    return known


def check_calibrate(args: list[str]) -> list[str]:
    """Refuse (``ConfigError``) a calibration that would replace an existing gains file
    without ``--force``, or a ``--settle`` / ``--measure`` not > 0; the arguments for
    ``calibrate`` (``--force`` taken out)."""
    from offline.controller.calibrate import target

    a = _calibrate_args(args)
    for flag in ("--settle", "--measure"):
        value = getattr(a, flag[2:])
        if value is not None:
            check_number(flag, value, gt=0)
    v, out = target(a.vehicle_description, a.sim, a.output)
    if out.exists() and not a.force:
        own = v.gains_path is not None and v.gains_path.resolve() == out.resolve()
        whose = f" (the gains vehicle description {v.name} drives with)" if own else ""
        raise ConfigError(
            f"{out} exists{whose}; refusing to overwrite it: pass --force to replace it, "
            "or -o NEW.gains.toml to write a new file"
        )
    return [x for x in args if x != "--force"]


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print(USAGE)
        return 0 if args else 2
    if args[0] == "calibrate":
        from offline.controller.calibrate import main as calibrate

        rest = args[1:]
        if not {"-h", "--help"} & set(rest):
            try:
                rest = check_calibrate(rest)
            except ConfigError as e:
                print(f"asv controller calibrate: {e}", file=sys.stderr)
                return 2
        return calibrate(rest)
    print(f"asv controller: unknown command {args[0]!r}\n{USAGE}", file=sys.stderr)
    return 2
