"""``asv executor ...``: the executor's offline tools.

    asv executor report STATE_DIR [--policy FILE] [--tiles FILE.mbtiles] [--no-png] [--json]

``report`` renders the mission report of an executor state folder again
(:mod:`services.executor.report`): it reads ``state.json``, ``samples.jsonl`` and, when
present, ``events.jsonl`` and ``track.csv``, and writes ``report.json``, ``report.md`` and
``report.png`` into the folder (atomically). ``--policy`` names the policy file when the
state's path to it no longer resolves (its SHA-256 must still be the state's). ``--tiles``
draws that MBTiles base map (e.g. ``out/lake.mbtiles``) under ``report.png``'s track. It prints
one line (with ``--json`` the whole ``report.json`` object instead).

Exit status: 0 when the report was written, 2 for a refused state folder or a ``--tiles``
file that is missing or not a readable MBTiles (the reason on stderr, nothing written).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from common.cli import parse_or_usage
from common.tilemap import TileMapError, open_tiles
from services.executor.report import REPORT_JSON, ReportError, write_report

PROG = "asv executor"
USAGE = f"usage: {PROG} report STATE_DIR [--policy FILE] (see {PROG} report --help)"


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("report", help="render the mission report of a state folder again")
    r.add_argument("state_dir", type=Path, help="the executor's --state-dir")
    r.add_argument("--policy", type=Path, default=None, help="the policy file (default: state's)")
    r.add_argument(
        "--tiles", type=Path, default=None, help="an MBTiles base map to draw under report.png"
    )
    r.add_argument("--no-png", action="store_true", help="skip report.png")
    r.add_argument("--json", action="store_true", help="print report.json on stdout")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_or_usage(_parser(), argv, USAGE)
    if args is None:
        return 2
    try:
        tiles = None if args.tiles is None else open_tiles(args.tiles)
    except TileMapError as e:
        print(f"{PROG} report: refused: --tiles {e}", file=sys.stderr)
        return 2
    try:
        out = write_report(args.state_dir, args.policy, png=not args.no_png, tiles=tiles)
    except ReportError as e:
        print(f"{PROG} report: refused: {e}", file=sys.stderr)
        return 2
    finally:
        if tiles is not None:
            tiles.close()
    if args.json:
        print(Path(out["json"]).read_text(encoding="utf-8"), end="")
    else:
        rep = json.loads((Path(args.state_dir) / REPORT_JSON).read_text(encoding="utf-8"))
        dist = rep["distance_m"]
        print(
            f"{rep['status']}: {len(rep['targets_sampled'])}/{len(rep['targets_reachable'])} "
            f"targets sampled, "
            + ("distance unknown" if dist is None else f"{dist:.0f} m travelled")
            + f" (expected {rep['expected_cost_m']:.0f} m) -> "
            + ", ".join(str(p) for p in out.values())
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
