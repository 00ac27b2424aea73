"""Simulator camera realism: does a water segmenter trained on real frames work on rendered ones?

No arguments required; JSON on stdout, logs on stderr. Loads the quick water
segmentation model of ``bench/quickseg.py`` (trained only on the real
``heron-water`` frames 1–180; cached in ``~/.cache/asv-nav/quickseg.pt`` keyed by
its training settings; the first run, or any change of settings or data, trains it
first, ~1.5 min on 2 cores) and evaluates it on

- the real validation block (frames 181–225): ``real_val_iou`` (mean per-frame water
  IoU), ``real_val_iou_min``, ``real_val_n``;
- rendered simulator frames, by default ``sim.camera.render_dataset(scenario, n, seed)``
  (left camera BGR uint8 (360, 640, 3) and water mask bool (360, 640) per pose along
  the example lake): ``sim_iou`` (mean per-frame water IoU), ``sim_iou_min``,
  ``sim_iou_median``, ``n_frames``, ``sim_per_frame``, and pixel-pooled
  ``sim_precision`` (low: shore/sky rendered so it looks like water) and
  ``sim_recall`` (low: rendered water does not look like water), with the mean water
  fraction of the frame predicted vs true.

Target: ``sim_iou >= 0.85`` (``sim_pass``). For scale, ``prior_*_iou`` are the IoUs
of a fixed mask (the mean training mask thresholded at 0.5, i.e. "water is the
lower part of the frame"), which any frame with a typical horizon gets for free;
a renderer should beat it clearly, not just reach 0.85.

Options: ``--frames DIR`` evaluates frames written by ``asv sim render``
(``left_NNNN.png`` with ``mask_NNNN.png``, 255 = water) instead of calling the
renderer; ``--picture [PATH]`` writes a comparison figure (default
``docs/img/sim-vs-real.png``): 4 real validation and 4 rendered frames with the
predicted water tinted blue, the true waterline in yellow and the IoU in each title;
``--selftest`` feeds real validation frames through the "rendered" path (checks the
pipeline; ``sim_iou`` then equals ``real_val_iou``). ``--scenario``, ``--n``,
``--seed`` are passed to ``render_dataset``. Under 2 minutes with a cached model
(plus the renderer's own time).

Exit status: 0 on success (also when ``../shared`` data is missing: ``{"skipped"}``),
2 when ``sim.camera`` cannot be imported or the frames are malformed.
"""

from __future__ import annotations

import argparse
import importlib.util
import io
import json
import sys
import time
from collections.abc import Iterable, Iterator
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common.fileio import atomic_write_bytes  # noqa: E402


def _load_quickseg():
    spec = importlib.util.spec_from_file_location("quickseg", ROOT / "bench" / "quickseg.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("quickseg", mod)
    spec.loader.exec_module(mod)
    return mod


qs = _load_quickseg()

DEFAULT_PICTURE = ROOT / "docs" / "img" / "sim-vs-real.png"
THRESHOLD = 0.85
MAX_PNG_BYTES = 600_000

Frame = tuple[np.ndarray, np.ndarray]


class FrameError(RuntimeError):
    """The frame source is missing or yields malformed frames."""


def log(msg: str) -> None:
    """Print a progress line to stderr."""
    print(f"[sim_realism] {msg}", file=sys.stderr, flush=True)


# --------------------------------------------------------------------------- frame sources


def _check(i: int, img: np.ndarray, mask: np.ndarray, where: str) -> Frame:
    """Validate one (BGR uint8 (H, W, 3), water mask (H, W)) pair; mask → bool."""
    img = np.asarray(img)
    mask = np.asarray(mask)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise FrameError(
            f"{where} frame {i}: image must be BGR uint8 (H, W, 3), got {img.dtype} {img.shape}"
        )
    if mask.shape != img.shape[:2]:
        raise FrameError(f"{where} frame {i}: mask shape {mask.shape} != image {img.shape[:2]}")
    if mask.dtype != bool:
        mask = mask > (127 if mask.dtype == np.uint8 else 0.5)
    return img, mask


def renderer_frames(scenario: str | None, n: int, seed: int) -> Iterator[Frame]:
    """Frames from ``sim.camera.render_dataset`` (raises FrameError if not importable)."""
    try:
        from sim.camera import render_dataset
    except ImportError as e:
        raise FrameError(
            "cannot import sim.camera.render_dataset "
            f"({type(e).__name__}: {e}). The simulator camera (sim/camera.py, "
            "render_dataset(scenario=None, n=40, seed=0) -> iterator of (left_bgr uint8 "
            "(360, 640, 3), water_mask bool (360, 640))) is not available yet; use "
            "--frames DIR for frames from `asv sim render`, or --selftest."
        ) from e
    for i, (img, mask) in enumerate(render_dataset(scenario=scenario, n=n, seed=seed)):
        yield _check(i, img, mask, "render_dataset")


def directory_frames(d: Path) -> Iterator[Frame]:
    """``left_NNNN.png`` / ``mask_NNNN.png`` pairs from ``asv sim render`` (255 = water)."""
    lefts = sorted(d.glob("left_*.png"))
    if not lefts:
        raise FrameError(f"no left_*.png frames in {d}")
    for p in lefts:
        mp = d / p.name.replace("left_", "mask_", 1)
        img = cv2.imread(str(p), cv2.IMREAD_COLOR)
        mask = cv2.imread(str(mp), cv2.IMREAD_GRAYSCALE)
        if img is None or mask is None:
            raise FrameError(f"cannot read {p} or its mask {mp}")
        yield _check(int(p.stem.split("_")[-1]), img, mask > 127, str(d))


def real_frames(data_dir: Path, ids: Iterable[int]) -> list[Frame]:
    """Real heron-water frames (BGR uint8, water bool) for these ids."""
    return [qs.load_frame(data_dir, i) for i in ids]


# --------------------------------------------------------------------------- metrics


def prior_mask(data_dir: Path, train_ids: list[int]) -> np.ndarray:
    """Fixed baseline: mean training mask (full size) thresholded at 0.5 → bool (H, W)."""
    acc = None
    for i in train_ids:
        m = cv2.imread(str(data_dir / "masks" / f"{i:03d}.png"), cv2.IMREAD_GRAYSCALE) > 127
        acc = m.astype(np.float64) if acc is None else acc + m
    return acc / len(train_ids) > 0.5


def prior_iou(prior: np.ndarray, frames: list[Frame]) -> float:
    """Mean per-frame IoU of the fixed prior mask (resized to each frame)."""
    ious = []
    for img, true in frames:
        h, w = img.shape[:2]
        p = prior
        if p.shape != (h, w):
            p = cv2.resize(p.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0
        ious.append(qs.water_iou(p, true))
    return float(np.mean(ious))


# --------------------------------------------------------------------------- picture


def _overlay(img: np.ndarray, pred: np.ndarray, true: np.ndarray, width: int = 320) -> np.ndarray:
    """RGB panel: predicted water tinted blue, true water boundary in yellow."""
    out = img.copy()
    tint = np.array([255, 90, 0], np.float32)  # BGR blue
    out[pred] = (0.55 * out[pred] + 0.45 * tint).astype(np.uint8)
    cs, _ = cv2.findContours(true.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    thick = max(2, img.shape[1] // 200)
    cv2.drawContours(out, cs, -1, (0, 230, 255), thick, lineType=cv2.LINE_AA)
    h = round(img.shape[0] * width / img.shape[1])
    out = cv2.resize(out, (width, h), interpolation=cv2.INTER_AREA)
    return cv2.cvtColor(out, cv2.COLOR_BGR2RGB)


def _pick(n: int, k: int = 4) -> list[int]:
    return sorted({round(x) for x in np.linspace(0, n - 1, min(k, n))})


def write_picture(
    path: Path,
    model,
    real: list[Frame],
    real_names: list[str],
    sim: list[Frame],
    sim_names: list[str],
) -> int:
    """Write the real-vs-simulator grid PNG; returns its size in bytes (≤ ~600 kB)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    rows = [
        ("real (heron-water)", real, real_names, False),
        ("real: model's water", real, real_names, True),
        ("simulator", sim, sim_names, False),
        ("simulator: model's water", sim, sim_names, True),
    ]
    fig, axes = plt.subplots(4, 4, figsize=(13.2, 8.6), dpi=100, squeeze=False)
    for r, (label, frames, names, overlay) in enumerate(rows):
        idx = _pick(len(frames))
        for c in range(4):
            ax = axes[r][c]
            ax.set_xticks([])
            ax.set_yticks([])
            if c >= len(idx):
                ax.axis("off")
                continue
            img, true = frames[idx[c]]
            if overlay:
                pred = qs.predict(model, img)
                ax.imshow(_overlay(img, pred, true))
                ax.set_title(f"{names[idx[c]]}  IoU {qs.water_iou(pred, true):.3f}", fontsize=9)
            else:
                small = cv2.resize(img, (320, 180), interpolation=cv2.INTER_AREA)
                ax.imshow(cv2.cvtColor(small, cv2.COLOR_BGR2RGB))
                ax.set_title(str(names[idx[c]]), fontsize=9)
            if c == 0:
                ax.set_ylabel(label, fontsize=10)
    fig.suptitle(
        "quickseg water segmentation (trained on real frames only): "
        "blue = predicted water, yellow = true waterline",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0, 1, 0.95), h_pad=1.5)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    data = buf.getvalue()
    if len(data) > MAX_PNG_BYTES:
        im = Image.open(io.BytesIO(data)).convert("RGB").quantize(256, dither=Image.Dither.NONE)
        buf = io.BytesIO()
        im.save(buf, format="PNG", optimize=True)
        data = buf.getvalue()
    atomic_write_bytes(path, data)
    return len(data)


# --------------------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    src = ap.add_mutually_exclusive_group()
    src.add_argument("--frames", type=Path, help="directory of left_NNNN.png / mask_NNNN.png")
    src.add_argument(
        "--selftest", action="store_true", help="use real validation frames as 'rendered' ones"
    )
    ap.add_argument(
        "--picture",
        type=Path,
        nargs="?",
        const=DEFAULT_PICTURE,
        help=f"write the comparison figure (default {DEFAULT_PICTURE.relative_to(ROOT)})",
    )
    ap.add_argument("--scenario", default=None, help="render_dataset scenario (default: example)")
    ap.add_argument("--n", type=int, default=40, help="rendered frames (default 40)")
    ap.add_argument("--seed", type=int, default=0, help="render_dataset seed")
    ap.add_argument("--data", type=Path, default=qs.DATA_DIR, help="heron-water directory")
    ap.add_argument("--cache", type=Path, default=qs.CACHE, help="model weights cache")
    ap.add_argument("--retrain", action="store_true", help="retrain the model")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()

    if not (args.data / "images").is_dir():
        log(f"{args.data} not found (../shared beside a checkout)")
        print(json.dumps({"skipped": f"missing {args.data}"}))
        return 0

    st = qs.TrainSettings()
    train_ids, val_ids = qs.real_split(args.data, st.val_from)
    real = real_frames(args.data, val_ids)
    real_names = [f"{i:03d}" for i in val_ids]

    # Frames first, so a missing renderer fails before any training.
    try:
        if args.selftest:
            source = "selftest (real validation frames)"
            sim = list(real)
            sim_names = [f"val {n}" for n in real_names]
        elif args.frames is not None:
            source = f"frames {args.frames}"
            sim = list(directory_frames(args.frames))
            sim_names = [p.stem for p in sorted(args.frames.glob("left_*.png"))]
        else:
            source = (
                f"sim.camera.render_dataset(scenario={args.scenario!r}, n={args.n}, "
                f"seed={args.seed})"
            )
            t_r = time.perf_counter()
            sim = list(renderer_frames(args.scenario, args.n, args.seed))
            log(f"rendered {len(sim)} frames in {time.perf_counter() - t_r:.1f} s")
            sim_names = [f"pose {i}" for i in range(len(sim))]
        if not sim:
            raise FrameError(f"{source} yielded no frames")
    except FrameError as e:
        log(f"error: {e}")
        print(json.dumps({"error": str(e)}))
        return 2

    model, mmetrics = qs.load_or_train(args.cache, args.data, st, retrain=args.retrain)
    ev_real = qs.evaluate(model, real)
    ev_sim = qs.evaluate(model, sim)
    prior = prior_mask(args.data, train_ids)
    out = {
        "source": source,
        "threshold": THRESHOLD,
        "sim_pass": ev_sim["iou"] >= THRESHOLD,
        "real_val_iou": round(ev_real["iou"], 4),
        "real_val_iou_min": round(ev_real["iou_min"], 4),
        "real_val_iou_median": round(ev_real["iou_median"], 4),
        "real_val_n": ev_real["n_frames"],
        "real_val_frames": f"{val_ids[0]}-{val_ids[-1]}",
        "sim_iou": round(ev_sim["iou"], 4),
        "sim_iou_min": round(ev_sim["iou_min"], 4),
        "sim_iou_median": round(ev_sim["iou_median"], 4),
        "n_frames": ev_sim["n_frames"],
        "sim_precision": round(ev_sim["precision"], 4),
        "sim_recall": round(ev_sim["recall"], 4),
        "sim_pred_water_frac": round(ev_sim["pred_water_frac"], 4),
        "sim_true_water_frac": round(ev_sim["true_water_frac"], 4),
        "prior_real_val_iou": round(prior_iou(prior, real), 4),
        "prior_sim_iou": round(prior_iou(prior, sim), 4),
        "sim_per_frame": ev_sim["per_frame"],
        "model": {
            k: mmetrics.get(k)
            for k in ("key", "cached", "train_seconds", "epochs_done", "stopped_early")
        },
    }
    log(
        f"real val IoU {out['real_val_iou']:.3f} (min {out['real_val_iou_min']:.3f}); "
        f"sim IoU {out['sim_iou']:.3f} (min {out['sim_iou_min']:.3f}, n {out['n_frames']}); "
        f"fixed-prior IoU real {out['prior_real_val_iou']:.3f} sim {out['prior_sim_iou']:.3f}"
    )
    if args.picture is not None:
        size = write_picture(args.picture, model, real, real_names, sim, sim_names)
        out["picture"] = str(args.picture)
        log(f"wrote {args.picture} ({size / 1000:.0f} kB)")
    out["seconds"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
