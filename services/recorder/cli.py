"""``asv log ...``: read the recorder's MCAP logs.

    asv log summary FILE [--json | --markdown] [--salvage]
    asv log track FILE -o OUT.{gpx,geojson,png} [--policy FILE] [--tiles FILE.mbtiles] [--salvage]
    asv log export FILE --foxglove -o OUT.mcap [--policy FILE] [--salvage]

``summary`` prints the log's duration, per topic count, mean rate, largest gap and gaps, the
mission events, samples and health degradations, and whether the file was finished
(:mod:`services.recorder.summary`); ``--json`` prints it as one JSON object instead,
``--markdown`` as Markdown.

``track`` writes the boat's track with its targets and samples
(:mod:`services.recorder.track`); the extension of ``-o`` picks the format: ``.gpx`` (GPX
1.1), ``.geojson`` / ``.json`` (RFC 7946) or ``.png`` (a picture over ENU metres, over the
``--tiles`` MBTiles base map when given). ``--policy`` (a ``*.policy.json`` or
``*.graph.json``) gives the targets (else: the executor's sampling holds in the log).

``export --foxglove`` writes the log with Foxglove's well-known schemas, JSON-encoded, into
a new MCAP (zstd), so it opens in Foxglove with no plugin (:mod:`services.recorder.foxglove`:
``nav/odom`` as LocationFix and FrameTransform, camera frames as CompressedImage,
``map/occupancy`` as Grid, the paths (and the ``--policy`` graph) as SceneUpdate, events and
health changes as Log).

Reading is strict: a malformed file, or one whose last record is cut short, is refused
naming the byte offset; ``--salvage`` reads a cut file up to its last complete record. A file
without footer that ends on a record boundary (a recorder that was killed) reads as
"unfinished". Outputs are written atomically.

Exit status: 0 on success; 2 for a refused input (missing, malformed or truncated log, bad
policy or tiles, unknown output extension), with one line on stderr and nothing written.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from common.cli import parse_or_usage
from common.fileio import NotRegularFileError, atomic_target, atomic_write_text, check_target
from common.plotting import save_png
from services.recorder import foxglove, summary, track
from services.recorder.mcapfile import McapFormatError, info, iter_records

PROG = "asv log"
USAGE = f"usage: {PROG} {{summary,track,export}} FILE ... (see {PROG} -h)"
TRACK_FORMATS = {".gpx": "gpx", ".geojson": "geojson", ".json": "geojson", ".png": "png"}


class Refused(Exception):
    """A refused input: the message is the one stderr line (after ``asv log CMD: refused:``)."""


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = ap.add_subparsers(dest="cmd", required=True)

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("file", type=Path, help="the log (*.mcap, or *.mcap.part)")
        p.add_argument(
            "--salvage",
            action="store_true",
            help="read a cut-short file up to its last complete record",
        )

    s = sub.add_parser("summary", help="duration, topics, rates, gaps, events, samples, health")
    common(s)
    fmt = s.add_mutually_exclusive_group()
    fmt.add_argument("--json", action="store_true", help="one JSON object on stdout")
    fmt.add_argument("--markdown", action="store_true", help="Markdown on stdout")

    t = sub.add_parser("track", help="the boat's track, targets and samples: GPX, GeoJSON, PNG")
    common(t)
    t.add_argument("-o", "--out", type=Path, required=True, help="OUT.gpx | .geojson | .png")
    t.add_argument("--policy", type=Path, default=None, help="a *.policy.json or *.graph.json")
    t.add_argument("--tiles", type=Path, default=None, help="an MBTiles base map for the PNG")

    e = sub.add_parser("export", help="the log with Foxglove's schemas (JSON) as a new MCAP")
    common(e)
    e.add_argument("--foxglove", action="store_true", required=True, help="Foxglove schemas")
    e.add_argument("-o", "--out", type=Path, required=True, help="OUT.mcap")
    e.add_argument("--policy", type=Path, default=None, help="draw this policy's graph too")
    return ap


# --------------------------------------------------------------------------- checks


def _check_log(path: Path) -> None:
    if not path.exists():
        raise Refused(f"{path}: no such file")
    if not path.is_file():
        raise Refused(f"{path}: not a regular file")


def _check_out(out: Path, src: Path, suffixes: Sequence[str]) -> None:
    ext = out.suffix.lower()
    if ext not in suffixes:
        raise Refused(
            f"-o {out}: unknown extension {ext or '(none)'!r}; use one of {', '.join(suffixes)}"
        )
    try:
        check_target(out)
    except NotRegularFileError as e:
        raise Refused(str(e)) from None
    if out.exists() and src.exists() and out.resolve() == src.resolve():
        raise Refused(f"-o {out}: is the input file")


def _format_error(e: McapFormatError) -> str:
    text = str(e)
    if str(e.offset) not in text:
        text += f" (at byte {e.offset})"
    if getattr(e, "truncated", False):
        text += "; --salvage reads it up to the last complete record"
    return text


def _load_policy(path: Path | None) -> Any:
    if path is None:
        return None
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise Refused(f"--policy {path}: no such file") from None
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise Refused(f"--policy {path}: not readable JSON: {e}") from None
    try:
        track.graph_of(doc)
    except track.TrackError as e:
        raise Refused(f"--policy {path}: {e}") from None
    return doc


# --------------------------------------------------------------------------- commands


def cmd_summary(args: argparse.Namespace) -> int:
    """``asv log summary``."""
    _check_log(args.file)
    fi = info(args.file, salvage=args.salvage)
    s = summary.summarise(
        iter_records(args.file, salvage=args.salvage),
        fi,
        path=str(args.file),
        salvaged=args.salvage,
    )
    if args.json:
        print(json.dumps(s.to_dict(), indent=1, allow_nan=False))
    elif args.markdown:
        print(summary.format_markdown(s), end="")
    else:
        print(summary.format_text(s), end="")
    return 0


def cmd_track(args: argparse.Namespace) -> int:
    """``asv log track``."""
    from common.tilemap import TileMapError, open_tiles

    _check_out(args.out, args.file, list(TRACK_FORMATS))
    fmt = TRACK_FORMATS[args.out.suffix.lower()]
    if args.tiles is not None and fmt != "png":
        raise Refused(f"--tiles is only for a .png output, not {args.out.suffix}")
    _check_log(args.file)
    policy = _load_policy(args.policy)
    tiles = None
    if args.tiles is not None:
        try:
            tiles = open_tiles(args.tiles)
        except TileMapError as e:
            raise Refused(f"--tiles {e}") from None
    try:
        try:
            tr = track.build_track(iter_records(args.file, salvage=args.salvage), policy)
        except track.TrackError as e:
            raise Refused(f"{args.file}: {e}") from None
        if fmt == "gpx":
            atomic_write_text(args.out, track.to_gpx(tr))
        elif fmt == "geojson":
            atomic_write_text(args.out, json.dumps(track.to_geojson(tr), allow_nan=False) + "\n")
        else:
            save_png(track.figure(tr, tiles), args.out, track.DPI)
    finally:
        if tiles is not None:
            tiles.close()
    print(
        f"{args.out}: {len(tr.fixes)} fixes ({tr.length_m():,.0f} m), "
        f"{len(tr.targets)} target(s), {len(tr.samples)} sample(s)"
    )
    return 0


def write_foxglove(
    src: Path, out: Path, *, salvage: bool = False, policy: Any = None
) -> Counter[str]:
    """Export ``src`` to ``out`` (Foxglove schemas, JSON, zstd chunks), atomically; returns
    the counts of :func:`services.recorder.foxglove.convert`. McapFormatError (nothing
    written) on a bad ``src``."""
    from mcap.writer import CompressionType, Writer

    graph = track.graph_of(policy) if policy is not None else None
    stats: Counter[str] = Counter()
    with atomic_target(out, suffix=".mcap") as tmp, tmp.open("wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="", library="asv-nav asv log export --foxglove")
        w.add_metadata("asv", {"source": src.name, "exported_by": "asv log export --foxglove"})
        schema_ids: dict[str, int] = {}
        channels: dict[str, int] = {}
        seqs: Counter[str] = Counter()
        records = iter_records(src, salvage=salvage)
        for m in foxglove.convert(records, graph=graph, stats=stats):
            cid = channels.get(m.topic)
            if cid is None:
                sid = schema_ids.get(m.schema_name)
                if sid is None:
                    sid = schema_ids[m.schema_name] = w.register_schema(
                        m.schema_name, "jsonschema", foxglove.schema_bytes(m.schema_name)
                    )
                cid = channels[m.topic] = w.register_channel(m.topic, "json", sid)
            seqs[m.topic] += 1
            w.add_message(cid, m.log_time_ns, m.encode(), m.publish_time_ns, seqs[m.topic])
        w.finish()
    return stats


def cmd_export(args: argparse.Namespace) -> int:
    """``asv log export --foxglove``."""
    _check_out(args.out, args.file, [".mcap"])
    _check_log(args.file)
    policy = _load_policy(args.policy)
    stats = write_foxglove(args.file, args.out, salvage=args.salvage, policy=policy)
    written = sum(v for k, v in stats.items() if ":" not in k)
    skipped = sum(v for k, v in stats.items() if k.startswith("skipped:"))
    bad = sum(v for k, v in stats.items() if k.startswith("undecodable:"))
    topics = len([k for k in stats if ":" not in k])
    print(
        f"{args.out}: {written} Foxglove messages on {topics} topics "
        f"({skipped} records without a Foxglove form left out"
        + (f", {bad} undecodable" if bad else "")
        + ")"
    )
    return 0


COMMANDS = {"summary": cmd_summary, "track": cmd_track, "export": cmd_export}


def main(argv: Sequence[str] | None = None) -> int:
    """``asv log ...``; returns the exit status (module docstring)."""
    args = parse_or_usage(_parser(), argv, USAGE)
    if args is None:
        return 2
    try:
        return COMMANDS[args.cmd](args)
    except Refused as e:
        print(f"{PROG} {args.cmd}: refused: {e}", file=sys.stderr)
    except McapFormatError as e:
        print(f"{PROG} {args.cmd}: refused: {_format_error(e)}", file=sys.stderr)
    except OSError as e:
        print(f"{PROG} {args.cmd}: refused: {e}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
