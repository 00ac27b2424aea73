"""``asv camera ...``: the stereo camera's offline tools (``asv run camera`` is the service).

    asv camera calibrate IMAGES --board 9x6 --square 0.025 -o stereo.yaml
                         [--min-pairs N] [--every K] [--no-progress]

``IMAGES`` is one of

- a folder of pairs named ``left_<ID>.png`` / ``right_<ID>.png`` (or ``.jpg``/``.jpeg``),
  paired by ``<ID>``; a left image without its right one (or the reverse) is refused;
- a folder of side-by-side stereo images (``.png``/``.jpg``/``.jpeg``, each the left eye's
  image | the right eye's, as a ZED delivers them over UVC), in name order;
- a side-by-side video file (``.mp4``, ``.avi``, ``.mkv``, ``.mov``, ``.m4v``, ``.webm``).

``--every K`` uses every K-th pair or frame (default 1). ``--board COLSxROWS`` counts the
board's *inner* corners, ``--square`` is the side of a square in metres. The result
(:mod:`offline.camera.calibrate`) is written atomically as an OpenCV YAML file that
:func:`services.camera.calibration.load` reads, with the board, the pairs used and their
reprojection errors as extra nodes; stdout gets the RMS reprojection error (px), the
baseline (m), fx (px) and how many pairs were used; a progress bar goes to stderr.
Refusals (exit 2, one line on stderr): a missing input, no images, a malformed ``--board``
or ``--square``, the board found in too few pairs, images of different sizes, an ``-o``
that is not a ``.yaml`` / ``.yml`` file path (a folder, ...).
"""

from __future__ import annotations

import argparse
import math
import re
import shlex
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from common.fileio import NotRegularFileError, check_target

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov", ".m4v", ".webm")
PROG = "asv camera calibrate"


class InputError(ValueError):
    """An ``IMAGES`` argument that cannot be calibrated from (the message says why)."""


def _natural(name: str) -> list[object]:
    """Sort key: digit runs by value (``left_2`` before ``left_10``)."""
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name)]


@dataclass(frozen=True)
class Inputs:
    """What ``IMAGES`` holds: ``kind`` ``pairs`` (items: (ID, left path, right path)),
    ``side-by-side`` (items: (name, path, None)) or ``video`` (no items)."""

    path: Path
    kind: str
    items: tuple[tuple[str, Path, Path | None], ...] = ()
    ignored: int = 0

    def count(self, every: int = 1) -> int | None:
        """How many pairs :func:`iter_pairs` yields (None when a video does not say)."""
        if self.kind != "video":
            return math.ceil(len(self.items) / every)
        import cv2

        cap = cv2.VideoCapture(str(self.path))
        try:
            n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) if cap.isOpened() else 0
        finally:
            cap.release()
        return math.ceil(n / every) if n > 0 else None


def find_inputs(path: Path) -> Inputs:
    """Classify ``IMAGES`` (module docstring); InputError when it cannot be used."""
    if path.is_file():
        if path.suffix.lower() in VIDEO_SUFFIXES:
            return Inputs(path, "video")
        raise InputError(
            f"{path} is neither a folder of images nor a video file ({', '.join(VIDEO_SUFFIXES)})"
        )
    if not path.is_dir():
        raise InputError(f"no such folder or video file: {path}")
    images = sorted(
        (p for p in path.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES),
        key=lambda p: _natural(p.name),
    )
    left = {p.stem[len("left_") :]: p for p in images if p.stem.startswith("left_")}
    right = {p.stem[len("right_") :]: p for p in images if p.stem.startswith("right_")}
    if left or right:
        lonely = sorted(set(left) ^ set(right), key=_natural)
        if lonely:
            shown = ", ".join((left.get(i) or right[i]).name for i in lonely[:3]) + (
                " ..." if len(lonely) > 3 else ""
            )
            raise InputError(
                f"{path}: {len(lonely)} image(s) without their other eye ({shown}); "
                "left_<ID> pairs with right_<ID>"
            )
        ids = sorted(left, key=_natural)
        return Inputs(
            path,
            "pairs",
            tuple((i, left[i], right[i]) for i in ids),
            ignored=len(images) - 2 * len(ids),
        )
    if not images:
        raise InputError(
            f"no images in {path} (left_*/right_* pairs or side-by-side stereo images, "
            f"{'/'.join(IMAGE_SUFFIXES)})"
        )
    return Inputs(path, "side-by-side", tuple((p.stem, p, None) for p in images))


def split_side_by_side(img: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    """(left half, right half) of a side-by-side stereo image; InputError for an odd width."""
    w = img.shape[1]
    if w % 2:
        raise InputError(f"{name}: {w} px wide is not a side-by-side stereo image (odd width)")
    return img[:, : w // 2], img[:, w // 2 :]


def _read(p: Path) -> np.ndarray:
    import cv2

    img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise InputError(f"{p}: cannot be read as an image")
    return img


def iter_pairs(inputs: Inputs, every: int = 1) -> Iterator[tuple[str, np.ndarray, np.ndarray]]:
    """``(name, left, right)`` grey pairs of every ``every``-th pair or frame, read lazily."""
    if inputs.kind == "video":
        import cv2

        cap = cv2.VideoCapture(str(inputs.path))
        if not cap.isOpened():
            cap.release()
            raise InputError(f"{inputs.path}: cannot be opened as a video")
        try:
            i = 0
            while True:
                ok, frame = cap.read()
                if not ok or frame is None:
                    break
                if i % every == 0:
                    name = f"frame {i}"
                    grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame
                    yield (name, *split_side_by_side(grey, name))
                i += 1
        finally:
            cap.release()
        if i == 0:
            raise InputError(f"{inputs.path}: no frames could be read from the video")
        return
    for name, a, b in inputs.items[::every]:
        if b is None:
            yield (name, *split_side_by_side(_read(a), a.name))
        else:
            yield name, _read(a), _read(b)


def parse_board(text: str) -> tuple[int, int]:
    """``"9x6"`` -> (9, 6): inner corners (cols, rows); ValueError saying what is wanted."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m:
        raise ValueError(f"--board {text!r} is not COLSxROWS inner corners, e.g. 9x6")
    return int(m.group(1)), int(m.group(2))


def _calibrate(args: argparse.Namespace, argv: Sequence[str]) -> int:
    from tqdm import tqdm

    from offline.camera.calibrate import Board, calibrate
    from services.camera.calibration import save_yaml

    cols, rows = parse_board(args.board)
    if not (math.isfinite(args.square) and args.square > 0):
        raise ValueError(f"--square must be a side length > 0 m, got {args.square}")
    board = Board(cols, rows, args.square)
    if args.min_pairs < 3:
        raise ValueError(f"--min-pairs must be >= 3, got {args.min_pairs}")
    if args.every < 1:
        raise ValueError(f"--every must be >= 1, got {args.every}")
    out: Path = args.out
    check_target(out)
    if out.suffix.lower() not in (".yaml", ".yml"):
        raise ValueError(f"-o {out}: the calibration is written as .yaml or .yml")
    inputs = find_inputs(args.images)
    if inputs.ignored:
        print(
            f"{PROG}: ignoring {inputs.ignored} image(s) in {inputs.path} that are not "
            "left_*/right_* pairs",
            file=sys.stderr,
        )
    pairs = tqdm(
        iter_pairs(inputs, args.every),
        total=inputs.count(args.every),
        desc="pairs",
        unit="pair",
        file=sys.stderr,
        disable=args.no_progress,
    )
    try:
        res = calibrate(
            pairs,
            board,
            min_pairs=args.min_pairs,
            source=f"asv camera calibrate {inputs.path.name} ({inputs.kind})",
        )
    finally:
        pairs.close()
    cal = res.calibration
    used = [p for p in res.pairs if p.used]
    extra = {
        "board_cols": cols,
        "board_rows": rows,
        "square_m": args.square,
        "pairs_used": res.used,
        "pairs_total": res.total,
        "rms_left_px": res.rms_left_px,
        "rms_right_px": res.rms_right_px,
        "pair_names": [p.name for p in used],
        "pair_errors_px": np.array([[p.error_left_px, p.error_right_px] for p in used]),
        "command": shlex.join(["asv", "camera", *argv]),
        "created_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }
    save_yaml(cal, out, extra=extra)
    k1, k2 = cal.K1, cal.K2
    print(
        f"board {cols}x{rows} ({args.square} m squares) found in {res.used} of {res.total} "
        f"pairs; {cal.width}x{cal.height} per eye"
    )
    print(
        f"RMS reprojection error {cal.rms_px:.3f} px (stereo; per eye alone: left "
        f"{res.rms_left_px:.3f}, right {res.rms_right_px:.3f})"
    )
    print(
        f"baseline {cal.baseline_m:.4f} m; fx {k1[0, 0]:.2f} px, fy {k1[1, 1]:.2f} px "
        f"(left), fx {k2[0, 0]:.2f} px (right)"
    )
    if cal.rms_px is not None and cal.rms_px > 1.0:
        print(f"warning: an RMS error of {cal.rms_px:.2f} px is high (blur? a bent board?)")
    print(f"wrote {out}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    from services.camera.calibration import CalibrationError

    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(prog="asv camera", description="stereo camera tools")
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser(
        "calibrate",
        help="stereo calibration from checkerboard pairs",
        description="Stereo calibration from checkerboard image pairs (or a side-by-side "
        "video) into an OpenCV YAML file for the camera service.",
    )
    c.add_argument(
        "images",
        type=Path,
        metavar="IMAGES",
        help="folder of left_*/right_* pairs or side-by-side images, or a side-by-side video",
    )
    c.add_argument("--board", required=True, metavar="COLSxROWS", help="inner corners, e.g. 9x6")
    c.add_argument("--square", type=float, required=True, metavar="M", help="square side (m)")
    c.add_argument("-o", "--out", type=Path, required=True, help="output .yaml")
    c.add_argument(
        "--min-pairs",
        type=int,
        default=10,
        metavar="N",
        help="refuse with fewer usable pairs (default 10)",
    )
    c.add_argument("--every", type=int, default=1, metavar="K", help="use every K-th pair or frame")
    c.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    try:
        return _calibrate(args, argv)
    except (CalibrationError, InputError, NotRegularFileError, ValueError) as err:
        print(f"{PROG}: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
