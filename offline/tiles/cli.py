"""``asv tiles ...``: offline map tiles for the web dashboard (MBTiles files).

    asv tiles build RASTER.tif -o lake.mbtiles [--zoom 12-18] [--bands B[,G,R]]
    asv tiles fetch --url TEMPLATE --bbox W,S,E,N --zoom 12-16 -o lake.mbtiles
                    [--rate 2] [--retries 3] [--user-agent UA] [--max-tiles N]

``build`` renders web-mercator PNG tiles (256 px) of a GeoTIFF in any CRS: a water
probability (e.g. the ``prob.tif`` of ``asv mission water``) blue over tan land, a colour
image (Sentinel-2 B04, B03, B02) with a 2-98 % stretch; transparent outside the raster.
Without ``--zoom`` the zooms run from 12 to the first whose pixel is no larger than the
raster's (at most 18). The file is replaced only when complete.

``fetch`` pre-downloads the tiles of a bbox from an XYZ server (``{z}``, ``{x}``, ``{y}``
in the template), at most ``--rate`` requests per second, retrying 429/5xx/timeouts with
backoff; a 404 is recorded as missing. It resumes: rerun the same command after an
interruption and only the tiles not yet in the file are requested. Respect the server's
usage policy (OpenStreetMap's forbids bulk downloads; name yourself in --user-agent).

Both print a one-line summary on stdout (``--json``: the summary object) and a progress
bar on stderr (``--quiet``: none). Exit status: 0 done, 1 some tiles failed to download,
2 bad input (the reason on stderr, nothing written), 130 interrupted (the file valid:
``fetch`` keeps what it fetched, ``build`` leaves the old file as it was).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from common.cli import parse_or_usage
from common.mbtiles import MBTilesError
from offline.tiles import TileError

PROG = "asv tiles"
USAGE = f"usage: {PROG} build|fetch ... (see {PROG} build --help, {PROG} fetch --help)"


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = ap.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("build", help="render MBTiles from a GeoTIFF (water probability or RGB)")
    b.add_argument("raster", type=Path, help="GeoTIFF with a CRS")
    b.add_argument(
        "-o", "--output", type=Path, default=None, help="MBTiles file (default RASTER.mbtiles)"
    )
    b.add_argument(
        "--zoom", default=None, help="zoom range, '12-18' or '15' (default: from the resolution)"
    )
    b.add_argument(
        "--bands",
        default=None,
        help="1-based bands: one (a probability in [0, 1]) or three R,G,B "
        "(default: from the band names, else 1,2,3 or 1)",
    )
    b.add_argument("--name", default=None, help="metadata name (default: the raster's stem)")
    b.add_argument("--attribution", default=None, help="metadata attribution")
    _common(b)
    b.set_defaults(fn=cmd_build)

    f = sub.add_parser("fetch", help="pre-download a bbox from an XYZ tile server")
    f.add_argument(
        "--url", required=True, help="tile template, e.g. https://tile.example/{z}/{x}/{y}.png"
    )
    f.add_argument("--bbox", required=True, help="W,S,E,N in degrees (lon, lat)")
    f.add_argument("--zoom", required=True, help="zoom range, '12-16' or '15'")
    f.add_argument("-o", "--output", type=Path, required=True, help="MBTiles file (resumed)")
    f.add_argument("--rate", type=float, default=2.0, help="max requests per second (default 2)")
    f.add_argument(
        "--retries", type=int, default=3, help="retries of a 429/5xx/timeout (default 3)"
    )
    f.add_argument("--user-agent", default=None, help="HTTP User-Agent (default: asv-nav/...)")
    f.add_argument("--timeout", type=float, default=20.0, help="seconds per request (default 20)")
    f.add_argument(
        "--max-tiles", type=int, default=20000, help="refuse more tiles than this (default 20000)"
    )
    f.add_argument("--retry-missing", action="store_true", help="ask again for tiles that were 404")
    f.add_argument("--name", default=None, help="metadata name (default: the output's stem)")
    f.add_argument("--attribution", default=None, help="metadata attribution (the server's)")
    _common(f)
    f.set_defaults(fn=cmd_fetch)
    return ap


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _bands(spec: str | None) -> list[int] | None:
    if spec is None:
        return None
    try:
        return [int(b) for b in spec.split(",")]
    except ValueError:
        raise TileError(f"bad --bands {spec!r}: expected e.g. '1' or '3,2,1'") from None


def cmd_build(args: argparse.Namespace) -> int:
    """``asv tiles build``."""
    from offline.tiles.build import build_tiles

    out = args.output or args.raster.with_suffix(".mbtiles")
    try:
        s = build_tiles(
            args.raster,
            out,
            args.zoom,
            bands=_bands(args.bands),
            name=args.name,
            attribution=args.attribution,
            progress=not args.quiet,
        )
    except (TileError, MBTilesError, OSError) as e:
        print(f"{PROG} build: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG} build: interrupted; {out} left as it was", file=sys.stderr)
        return 130
    _print(
        s,
        args.json,
        f"{s['tiles']} tiles ({s['empty']} empty) of {s['kind']} at zoom "
        f"{s['zooms'][0]}-{s['zooms'][1]}, {s['bytes'] / 1e6:.2f} MB in {s['seconds']:.1f} s "
        f"-> {s['path']}",
    )
    return 0


def cmd_fetch(args: argparse.Namespace) -> int:
    """``asv tiles fetch``."""
    from offline.tiles.fetch import DEFAULT_USER_AGENT, Interrupted, fetch_tiles, summary_line

    try:
        s = fetch_tiles(
            args.url,
            args.bbox,
            args.zoom,
            args.output,
            rate=args.rate,
            retries=args.retries,
            user_agent=args.user_agent or DEFAULT_USER_AGENT,
            timeout=args.timeout,
            max_tiles=args.max_tiles,
            retry_missing=args.retry_missing,
            name=args.name,
            attribution=args.attribution,
            progress=not args.quiet,
        )
    except (TileError, MBTilesError, OSError) as e:
        print(f"{PROG} fetch: {e}", file=sys.stderr)
        return 2
    except Interrupted as e:
        _print(e.summary, args.json, summary_line(e.summary) + " (rerun to resume)")
        return 130
    _print(s, args.json, summary_line(s))
    return 1 if s["failed"] else 0


def _print(summary: dict[str, Any], as_json: bool, line: str) -> None:
    print(json.dumps(summary) if as_json else line, flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    """``asv tiles ...``; returns the exit status."""
    args = parse_or_usage(_parser(), argv, USAGE)
    if args is None:
        return 2
    try:
        return int(args.fn(args))
    except TileError as e:  # from argument conversion inside a command
        print(f"{PROG} {args.cmd}: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
