"""``asv perception ...``: the water-segmentation model's offline tools.

    asv perception train [--data DIR] [--render DIR ...] [--val-from N --val-to M]
                         [--epochs E] [--seed S] [--exclude FRAMES|AUDIT.json]
                         [--hard-per-epoch N] [-o WEIGHTS]
    asv perception eval --images DIR [--masks DIR] [--from N --to M] [--weights W] [--json]
    asv perception export [--weights W] -o model.onnx
    asv perception parity --images DIR [--masks DIR] [--from N --to M] [--weights W]
                          [--onnx MODEL] [--cpu] [--json]
    asv perception audit [--data DIR] [--val-from N --val-to M] [--weights W]
                         [-o audit.json] [--sheet audit.png]

``eval`` pairs images and masks by stem after stripping ``left_`` / ``mask_`` (so both
heron-water's ``images/NNN.jpg`` + ``masks/NNN.png`` and a render directory's
``left_NNNN.png`` + ``mask_NNNN.png`` work) and reports water IoU at 640 x 360: ``n``,
``iou_mean`` (per image), ``iou_pooled`` (over all pixels) and ``fps``. ``export`` writes
an ONNX graph (opset 17, fixed input (1, 3, 180, 320) RGB in [0, 1], output water
probability (1, 1, 360, 640)) atomically; an ``--opset`` outside :func:`supported_opsets`
or an ``-o`` that is a folder (or anything but a regular file) is refused (exit 2) before
the model is loaded. ``parity`` runs the onnx backend (``--onnx``, default the cached
export of ``--weights``; on the best provider installed, or the CPU's with ``--cpu``) and
the torch one over the frames ``eval`` would pair and reports
:func:`offline.perception.evaluate.parity` (pooled mask IoU, max probability difference);
exit 1 when outside the stated tolerance (IoU >= 0.999, max |dp| < 1e-3). ``audit``
runs the model over the heron-water frames outside the validation block and flags the
masks that contradict it (:mod:`offline.perception.audit`); its JSON is what ``train
--exclude`` takes.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path

from common.fileio import NotRegularFileError
from services.perception.export import (  # noqa: F401 - re-exported (asv perception export)
    MIN_OPSET,
    check_export,
    export_onnx,
    supported_opsets,
)

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_DATA = ROOT.parent / "shared" / "data" / "heron-water"


def _size(text: str) -> tuple[int, int]:
    """``"320x180"`` -> (320, 180) (width, height in pixels)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size {text!r} is not WxH, e.g. 320x180") from None
    if w < 64 or h < 64:
        raise argparse.ArgumentTypeError(f"size {text!r}: width and height must be >= 64")
    return w, h


def _frames(text: str) -> list[int]:
    """``"7-9,34"`` -> [7, 8, 9, 34]; a path to a label-audit JSON -> its ``exclude`` list."""
    p = Path(text)
    if text.endswith(".json"):
        try:
            return sorted(int(n) for n in json.loads(p.read_text())["exclude"])
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise argparse.ArgumentTypeError(f"{text}: not a label-audit file ({e})") from None
    out: set[int] = set()
    for part in filter(None, (t.strip() for t in text.split(","))):
        try:
            lo, _, hi = part.partition("-")
            a, b = int(lo), int(hi or lo)
        except ValueError:
            raise argparse.ArgumentTypeError(f"frames {text!r}: {part!r} is not N or N-M") from None
        if b < a:
            raise argparse.ArgumentTypeError(f"frames {text!r}: range {part!r} runs backwards")
        out.update(range(a, b + 1))
    return sorted(out)


def _train(args: argparse.Namespace, argv: Sequence[str]) -> int:
    from offline.perception.train import TrainConfig, train

    if not args.data.is_dir():
        print(f"asv perception train: no data directory {args.data}", file=sys.stderr)
        return 2
    cfg = TrainConfig(
        data=args.data,
        out=args.out,
        render=list(args.render or []),
        val_from=args.val_from,
        val_to=args.val_to,
        epochs=args.epochs,
        seed=args.seed,
        batch_size=args.batch_size,
        lr=args.lr,
        render_per_epoch=args.render_per_epoch,
        max_steps=args.max_steps,
        loss=args.loss,
        ema=args.ema,
        input_size=args.input_size,
        exclude=args.exclude,
        hard_per_epoch=args.hard_per_epoch,
        threads=args.threads,
        progress=not args.no_progress,
        command=shlex.join(["asv", "perception", *argv]),
    )
    meta = train(cfg)
    print(
        json.dumps(
            {
                "weights": str(args.out),
                "val": meta.get("val"),
                "train_seconds": meta["train_seconds"],
            }
        )
    )
    return 0


def _eval(args: argparse.Namespace) -> int:
    from offline.perception.dataset import find_pairs
    from offline.perception.evaluate import evaluate
    from services.perception.segment import Segmenter

    pairs = find_pairs(args.images, args.masks, args.lo, args.hi)
    res = evaluate(Segmenter.load(args.weights), pairs)
    if not args.per_image:
        res.pop("per_image")
    if args.json:
        print(json.dumps(res))
    else:
        print(
            f"{res['n']} images: water IoU mean {res['iou_mean']:.4f} "
            f"(median {res['iou_median']:.4f}, min {res['iou_min']:.4f}), "
            f"pooled {res['iou_pooled']:.4f}; {res['fps']} fps"
        )
    return 0


def _audit(args: argparse.Namespace) -> int:
    from offline.perception.audit import AuditConfig, audit, contact_sheet, write_report
    from offline.perception.train import split_heron
    from services.perception.segment import Segmenter

    pairs, _ = split_heron(args.data, args.val_from, args.val_to)
    cfg = AuditConfig(max_error=args.max_error)
    audits, preds = audit(Segmenter.load(args.weights), pairs, cfg, progress=not args.no_progress)
    info = {
        "weights": str(args.weights),
        "weights_sha256": hashlib.sha256(args.weights.read_bytes()).hexdigest()[:16],
        "data": str(args.data),
        "val_block": [args.val_from, args.val_to],
    }
    write_report(args.out, audits, cfg, info)
    flagged = [a for a in audits if a.flagged]
    for a in flagged:
        print(f"frame {a.num:>4}: " + "; ".join(a.reasons))
    print(f"{len(flagged)} of {len(audits)} training frames flagged; wrote {args.out}")
    if args.sheet is not None:
        import cv2

        args.sheet.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(args.sheet), contact_sheet(audits, pairs, preds))
        print(f"wrote {args.sheet}")
    return 0


def _parity(args: argparse.Namespace) -> int:
    from offline.perception.dataset import find_pairs, load_pair
    from offline.perception.evaluate import parity
    from services.perception.onnx_backend import CPU, OnnxSegmenter
    from services.perception.segment import Segmenter

    pairs = find_pairs(args.images, args.masks, args.lo, args.hi)
    torch_seg = Segmenter.load(args.weights)
    onnx_seg = OnnxSegmenter.load(
        args.onnx, providers=[CPU] if args.cpu else None, weights=args.weights
    )
    res = parity(torch_seg, onnx_seg, (load_pair(p)[0] for p in pairs))
    res.update(onnx=str(onnx_seg.path), providers=onnx_seg.providers)
    if args.json:
        print(json.dumps(res))
    else:
        print(
            f"{res['n']} frames on {', '.join(res['providers'])}: mask IoU (pooled) "
            f"{res['iou_pooled']:.6f}, min {res['iou_min']:.6f}, max |dp| {res['max_abs']:.3g}: "
            + ("within" if res["ok"] else "OUTSIDE")
            + " the tolerance (IoU >= 0.999, max |dp| < 1e-3)"
        )
    return 0 if res["ok"] else 1


def _export(args: argparse.Namespace) -> int:
    out = export_onnx(args.weights, args.out, args.opset)
    print(f"wrote {out}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    from services.perception.model import DEFAULT_WEIGHTS

    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(prog="asv perception", description="water segmentation tools")
    sub = ap.add_subparsers(dest="cmd", required=True)

    t = sub.add_parser("train", help="train the eWaSR-style model")
    t.add_argument("--data", type=Path, default=DEFAULT_DATA, help="heron-water directory")
    t.add_argument("--render", type=Path, action="append", help="asv sim render output dir")
    t.add_argument("--val-from", type=int, default=181, help="first validation frame")
    t.add_argument("--val-to", type=int, default=225, help="last validation frame")
    t.add_argument("--epochs", type=int, default=60)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--batch-size", type=int, default=12)
    t.add_argument("--lr", type=float, default=3e-3)
    t.add_argument("--render-per-epoch", type=int, default=120)
    t.add_argument("--loss", choices=("bce+dice", "bce+lovasz"), default="bce+dice")
    t.add_argument(
        "--input-size",
        type=_size,
        default=(320, 180),
        metavar="WxH",
        help="model input size in pixels (default 320x180)",
    )
    t.add_argument(
        "--ema", type=float, default=0.0, help="weight-average decay per step, e.g. 0.99 (0 = off)"
    )
    t.add_argument(
        "--exclude",
        type=_frames,
        default=[],
        metavar="FRAMES",
        help="heron-water frames to leave out: a list like 7-9,34 or an audit JSON file",
    )
    t.add_argument(
        "--hard-per-epoch",
        type=int,
        default=0,
        metavar="N",
        help="extra real-frame visits per epoch, drawn in proportion to their loss (0 = off)",
    )
    t.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    t.add_argument("--max-steps", type=int, default=None, help="stop after N steps (smoke)")
    t.add_argument("--no-progress", action="store_true", help="no tqdm bar")
    t.add_argument("-o", "--out", type=Path, default=DEFAULT_WEIGHTS, help="weights file")

    e = sub.add_parser("eval", help="water IoU on image/mask pairs")
    e.add_argument("--images", type=Path, required=True)
    e.add_argument("--masks", type=Path, default=None, help="default: --images")
    e.add_argument("--from", dest="lo", type=int, default=None, help="first numeric stem")
    e.add_argument("--to", dest="hi", type=int, default=None, help="last numeric stem")
    e.add_argument("--weights", type=Path, default=DEFAULT_WEIGHTS)
    e.add_argument("--json", action="store_true", help="print JSON")
    e.add_argument("--per-image", action="store_true", help="include per-image IoUs")

    x = sub.add_parser("export", help="export to ONNX")
    x.add_argument("--weights", type=Path, default=DEFAULT_WEIGHTS)
    x.add_argument("--opset", type=int, default=17)
    x.add_argument("-o", "--out", type=Path, required=True)

    q = sub.add_parser("parity", help="onnx backend against torch on image frames")
    q.add_argument("--images", type=Path, required=True)
    q.add_argument("--masks", type=Path, default=None, help="default: --images")
    q.add_argument("--from", dest="lo", type=int, default=None, help="first numeric stem")
    q.add_argument("--to", dest="hi", type=int, default=None, help="last numeric stem")
    q.add_argument("--weights", type=Path, default=DEFAULT_WEIGHTS)
    q.add_argument("--onnx", type=Path, default=None, help="default: the export of --weights")
    q.add_argument("--cpu", action="store_true", help="CPU execution provider only")
    q.add_argument("--json", action="store_true", help="print JSON")

    a = sub.add_parser("audit", help="flag training masks that contradict the model")
    a.add_argument("--data", type=Path, default=DEFAULT_DATA, help="heron-water directory")
    a.add_argument("--val-from", type=int, default=181, help="first validation frame (skipped)")
    a.add_argument("--val-to", type=int, default=225, help="last validation frame (skipped)")
    a.add_argument("--weights", type=Path, default=DEFAULT_WEIGHTS)
    a.add_argument("--max-error", type=float, default=0.10, help="gross-disagreement fraction")
    a.add_argument("--no-progress", action="store_true", help="no tqdm bar")
    a.add_argument("-o", "--out", type=Path, default=Path("label-audit.json"))
    a.add_argument("--sheet", type=Path, default=None, help="PNG of the flagged frames")

    args = ap.parse_args(argv)
    from services.perception.model import WeightsError

    try:
        if args.cmd == "train":
            return _train(args, argv)
        if args.cmd == "eval":
            return _eval(args)
        if args.cmd == "audit":
            return _audit(args)
        if args.cmd == "parity":
            return _parity(args)
        return _export(args)
    except (WeightsError, FileNotFoundError, NotRegularFileError, ValueError) as err:
        print(f"asv perception {args.cmd}: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
