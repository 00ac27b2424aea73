"""Quick water segmentation: a small UNet trained only on real lake frames.

A stand-in for the project's perception model, used by ``bench/sim_realism.py`` to
measure how realistic the simulator's camera frames look: if a model that has only
ever seen real frames segments the rendered ones well, the renderer reproduces the
cues that matter for water detection.

Data: ``heron-water`` (``images/NNN.jpg`` 640×360 colour, ``masks/NNN.png`` 255 =
water). Frames are numbered in capture order with near-duplicate neighbours, so the
split is by contiguous block: train = frames ``< val_from``, validation = frames
``>= val_from`` (default 181, i.e. train 1–180, validation 181–225).

Model (:class:`QuickSegNet`): stride-2 conv stem, then a 4-level UNet at 1/2, 1/4,
1/8 and 1/16 of the input with 16/32/48/64 channels (two 3×3 conv + BatchNorm + ReLU
per level, max-pool down, bilinear up with skip concatenation, dilation 2 in the
bottleneck), 1×1 head giving one water logit per pixel at 1/2 resolution, upsampled
bilinearly. Input: RGB resized to 160×96 pixels (width × height), ImageNet-normalised.
About 0.23 M parameters; ~0.1 s per training step of 12 images on 2 CPU cores.

Training: BCE + soft dice, AdamW, one-cycle LR schedule, seeded augmentation
(horizontal flip, ±3° roll, 1–1.3× zoom crop, brightness/contrast/saturation/hue
jitter, Gaussian blur, sensor noise). ``torch.set_num_threads(2)``. The number of
epochs is fixed by the settings; ``seconds_budget`` only stops a slow machine early
(reported as ``stopped_early``), so on a normal 2-core machine results are
reproducible for a given seed (40 epochs take ~85–90 s on 2 cores).

As a script (``python bench/quickseg.py [--retrain]``): loads the cached model or
trains it, prints ``{"real_val_iou", "train_seconds", ...}`` as JSON on stdout.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
import os
import sys
import time
from collections.abc import Iterable
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

DATA_DIR = Path("/work/shared/data/heron-water")
CACHE = Path("~/.cache/asv-nav/quickseg.pt").expanduser()
#: Network input size in pixels, (width, height).
INPUT_W, INPUT_H = 160, 96
#: Bump when the model, augmentation or training code changes (invalidates caches).
CODE_VERSION = 1
_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
_STD = np.array([0.229, 0.224, 0.225], np.float32)
#: Training images are kept in memory at this size (2× the input) for crop augmentation.
_STORE_W, _STORE_H = 2 * INPUT_W, 2 * INPUT_H


def log(msg: str) -> None:
    """Print a progress line to stderr."""
    print(f"[quickseg] {msg}", file=sys.stderr, flush=True)


# --------------------------------------------------------------------------- model


def _block(cin: int, cout: int, dilation: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, padding=1, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
        nn.Conv2d(cout, cout, 3, padding=dilation, dilation=dilation, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class QuickSegNet(nn.Module):
    """Small UNet: (N, 3, H, W) normalised RGB → (N, 1, H, W) water logits.

    H and W must be multiples of 16 (the input is 96 × 160). ``width`` is the channel
    count of the first level; the four levels (1/2, 1/4, 1/8, 1/16 of the input) use
    width × (1, 2, 3, 4) channels. A stride-2 stem keeps CPU training fast; the
    decoder ends at 1/2 resolution and the logits are upsampled bilinearly.
    """

    def __init__(self, width: int = 16) -> None:
        super().__init__()
        c1, c2, c3, c4 = width, 2 * width, 3 * width, 4 * width
        self.stem = nn.Sequential(
            nn.Conv2d(3, c1, 3, stride=2, padding=1, bias=False),
            nn.BatchNorm2d(c1),
            nn.ReLU(inplace=True),
        )
        self.enc1 = _block(c1, c1)
        self.enc2 = _block(c1, c2)
        self.enc3 = _block(c2, c3)
        self.bott = _block(c3, c4, dilation=2)
        self.dec3 = _block(c4 + c3, c3)
        self.dec2 = _block(c3 + c2, c2)
        self.dec1 = _block(c2 + c1, c1)
        self.head = nn.Conv2d(c1, 1, 1)

    @staticmethod
    def _up(x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        x = F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False)
        return torch.cat([x, skip], dim=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        e1 = self.enc1(self.stem(x))
        e2 = self.enc2(F.max_pool2d(e1, 2))
        e3 = self.enc3(F.max_pool2d(e2, 2))
        b = self.bott(F.max_pool2d(e3, 2))
        d3 = self.dec3(self._up(b, e3))
        d2 = self.dec2(self._up(d3, e2))
        d1 = self.dec1(self._up(d2, e1))
        return F.interpolate(self.head(d1), size=x.shape[-2:], mode="bilinear", align_corners=False)


# --------------------------------------------------------------------------- settings


@dataclasses.dataclass(frozen=True)
class TrainSettings:
    """Everything that determines the trained weights (hashed into the cache key).

    ``seconds_budget`` is wall seconds of training after which it stops early.
    """

    val_from: int = 181
    epochs: int = 40
    seconds_budget: float = 120.0
    batch_size: int = 12
    lr: float = 4e-3
    weight_decay: float = 1e-4
    width: int = 16
    seed: int = 0
    input_w: int = INPUT_W
    input_h: int = INPUT_H


def _data_fingerprint(data_dir: Path) -> list[tuple[str, int]]:
    files = sorted((data_dir / "images").glob("*.jpg")) + sorted((data_dir / "masks").glob("*.png"))
    return [(f"{p.parent.name}/{p.name}", p.stat().st_size) for p in files]


def settings_key(settings: TrainSettings, data_dir: Path) -> str:
    """Hex digest of the settings, the code version and the data files' names/sizes."""
    blob = json.dumps(
        {
            "settings": dataclasses.asdict(settings),
            "code": CODE_VERSION,
            "data": _data_fingerprint(data_dir),
            "torch": torch.__version__.split("+")[0],
        },
        sort_keys=True,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


# --------------------------------------------------------------------------- data


def frame_ids(data_dir: Path = DATA_DIR) -> list[int]:
    """Frame numbers that have both an image and a mask, ascending."""
    ids = []
    for p in sorted((data_dir / "images").glob("*.jpg")):
        if p.stem.isdigit() and (data_dir / "masks" / f"{p.stem}.png").exists():
            ids.append(int(p.stem))
    return ids


def load_frame(data_dir: Path, i: int) -> tuple[np.ndarray, np.ndarray]:
    """Frame ``i`` at full size: (BGR uint8 (H, W, 3), water bool (H, W))."""
    img = cv2.imread(str(data_dir / "images" / f"{i:03d}.jpg"), cv2.IMREAD_COLOR)
    mask = cv2.imread(str(data_dir / "masks" / f"{i:03d}.png"), cv2.IMREAD_GRAYSCALE)
    if img is None or mask is None:
        raise FileNotFoundError(f"frame {i:03d} in {data_dir}")
    return img, mask > 127


def real_split(data_dir: Path = DATA_DIR, val_from: int = 181) -> tuple[list[int], list[int]]:
    """Contiguous-block split: (train ids < val_from, validation ids >= val_from)."""
    ids = frame_ids(data_dir)
    return [i for i in ids if i < val_from], [i for i in ids if i >= val_from]


def to_input(bgr: np.ndarray, size: tuple[int, int] = (INPUT_W, INPUT_H)) -> np.ndarray:
    """BGR uint8 (H, W, 3) → normalised RGB float32 (3, h, w) at ``size`` = (w, h)."""
    small = cv2.resize(bgr, size, interpolation=cv2.INTER_AREA)
    return _normalise(cv2.cvtColor(small, cv2.COLOR_BGR2RGB))


def _normalise(rgb: np.ndarray) -> np.ndarray:
    return ((rgb.astype(np.float32) / 255.0 - _MEAN) / _STD).transpose(2, 0, 1)


def _augment(
    rgb: np.ndarray, mask: np.ndarray, rng: np.random.Generator, out: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """One augmented sample from a stored (RGB uint8, mask float32) pair.

    Geometry: horizontal flip, roll ±3°, zoom 1–1.3× with a random crop. Photometric
    (lake light varies with sun, haze and camera exposure): brightness ×0.7–1.3,
    contrast ×0.7–1.3, saturation ×0.6–1.4, hue ±8° (of 360°), Gaussian blur
    (σ 0.3–1.2 px, p 0.3) and sensor noise (σ ≤ 6 grey levels, p 0.3).
    """
    h, w = rgb.shape[:2]
    ow, oh = out
    s = rng.uniform(1.0, 1.3)
    ang = rng.uniform(-3.0, 3.0)
    base = ow / w
    m = cv2.getRotationMatrix2D((w / 2, h / 2), ang, s * base)
    # Centre the rotated/zoomed source on the output, then shift within the zoom slack.
    m[0, 2] += ow / 2 - w / 2 + rng.uniform(-0.5, 0.5) * (s - 1) * ow
    m[1, 2] += oh / 2 - h / 2 + rng.uniform(-0.5, 0.5) * (s - 1) * oh
    if rng.random() < 0.5:
        m = np.array([[-1, 0, ow], [0, 1, 0]], np.float64) @ np.vstack([m, [0, 0, 1]])
    img = cv2.warpAffine(rgb, m, (ow, oh), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT101)
    msk = cv2.warpAffine(
        mask, m, (ow, oh), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT101
    )

    hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV).astype(np.float32)
    hsv[..., 0] = (hsv[..., 0] + rng.uniform(-4, 4)) % 180
    hsv[..., 1] = np.clip(hsv[..., 1] * rng.uniform(0.6, 1.4), 0, 255)
    img = cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2RGB).astype(np.float32)
    mean = img.mean()
    img = (img - mean) * rng.uniform(0.7, 1.3) + mean * rng.uniform(0.7, 1.3)
    if rng.random() < 0.3:
        img = cv2.GaussianBlur(img, (0, 0), rng.uniform(0.3, 1.2))
    if rng.random() < 0.3:
        img = img + rng.normal(0, rng.uniform(1, 6), img.shape).astype(np.float32)
    img = np.clip(img, 0, 255)
    x = ((img / 255.0 - _MEAN) / _STD).transpose(2, 0, 1)
    return np.ascontiguousarray(x, np.float32), (msk > 0.5).astype(np.float32)


def _loss(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """BCE + (1 − soft dice of the water class), averaged over the batch."""
    bce = F.binary_cross_entropy_with_logits(logits, target)
    p = torch.sigmoid(logits)
    inter = (p * target).sum(dim=(1, 2, 3))
    denom = p.sum(dim=(1, 2, 3)) + target.sum(dim=(1, 2, 3))
    dice = (2 * inter + 1.0) / (denom + 1.0)
    return bce + (1 - dice).mean()


# --------------------------------------------------------------------------- metrics


def water_iou(pred: np.ndarray, true: np.ndarray) -> float:
    """Water-class IoU of two bool masks of the same shape (1.0 if both are empty)."""
    pred = np.asarray(pred, bool)
    true = np.asarray(true, bool)
    if pred.shape != true.shape:
        raise ValueError(f"mask shapes differ: {pred.shape} vs {true.shape}")
    union = np.logical_or(pred, true).sum()
    if union == 0:
        return 1.0
    return float(np.logical_and(pred, true).sum() / union)


@torch.no_grad()
def predict_logits(model: nn.Module, bgr: np.ndarray) -> torch.Tensor:
    """Water logits (H, W) float32 for one BGR uint8 image of any size (H, W, 3)."""
    if bgr.ndim != 3 or bgr.shape[2] != 3 or bgr.dtype != np.uint8:
        raise ValueError(f"expected BGR uint8 (H, W, 3), got {bgr.dtype} {bgr.shape}")
    p = next(model.parameters())
    size = (getattr(model, "input_w", INPUT_W), getattr(model, "input_h", INPUT_H))
    x = torch.from_numpy(to_input(bgr, size))[None].to(p.device)
    was_training = model.training
    model.eval()
    logits = model(x)
    model.train(was_training)
    up = F.interpolate(logits, size=bgr.shape[:2], mode="bilinear", align_corners=False)
    return up[0, 0]


def predict(model: nn.Module, bgr: np.ndarray) -> np.ndarray:
    """Water mask bool (H, W) for a BGR uint8 image (H, W, 3), at the input's size."""
    return (predict_logits(model, bgr) > 0).numpy()


def evaluate(
    model: nn.Module, frames: Iterable[tuple[np.ndarray, np.ndarray]]
) -> dict[str, float | int | list[float]]:
    """Per-frame water IoU over (BGR uint8, water bool) pairs.

    Returns ``iou`` (mean over frames), ``iou_min``, ``iou_median``, ``n_frames``,
    ``per_frame`` and pixel-pooled ``precision`` / ``recall`` of the water class
    (low precision: land or sky called water; low recall: water missed) and the
    mean ``pred_water_frac`` / ``true_water_frac`` (fraction of the frame's pixels).
    """
    ious, tp, fp, fn, pf, tf = [], 0, 0, 0, [], []
    for bgr, true in frames:
        true = np.asarray(true, bool)
        pred = predict(model, bgr)
        ious.append(water_iou(pred, true))
        tp += int(np.logical_and(pred, true).sum())
        fp += int(np.logical_and(pred, ~true).sum())
        fn += int(np.logical_and(~pred, true).sum())
        pf.append(float(pred.mean()))
        tf.append(float(true.mean()))
    if not ious:
        raise ValueError("no frames to evaluate")
    return {
        "iou": float(np.mean(ious)),
        "iou_min": float(np.min(ious)),
        "iou_median": float(np.median(ious)),
        "n_frames": len(ious),
        "precision": tp / max(tp + fp, 1),
        "recall": tp / max(tp + fn, 1),
        "pred_water_frac": float(np.mean(pf)),
        "true_water_frac": float(np.mean(tf)),
        "per_frame": [round(v, 4) for v in ious],
    }


# --------------------------------------------------------------------------- training


def _seed_all(seed: int) -> None:
    torch.manual_seed(seed)
    np.random.seed(seed)
    torch.use_deterministic_algorithms(True, warn_only=True)


def train(
    data_dir: Path = DATA_DIR,
    val_from: int = 181,
    epochs: int | None = None,
    seconds_budget: float | None = None,
    settings: TrainSettings | None = None,
    progress: bool = True,
) -> tuple[QuickSegNet, dict]:
    """Train on real frames ``< val_from``; evaluate on frames ``>= val_from``.

    ``epochs`` / ``seconds_budget`` (wall seconds) override those of ``settings``.
    Returns (model in eval mode, metrics) with metrics ``train_seconds``,
    ``epochs_done``, ``stopped_early``, ``n_train``, ``n_val``, ``real_val_iou``
    (mean per-frame water IoU on the validation block), ``real_val_iou_min``,
    ``final_loss`` and ``settings``.
    """
    st = settings or TrainSettings()
    overrides = {"val_from": val_from}
    if epochs is not None:
        overrides["epochs"] = epochs
    if seconds_budget is not None:
        overrides["seconds_budget"] = seconds_budget
    st = dataclasses.replace(st, **overrides)
    torch.set_num_threads(2)
    _seed_all(st.seed)
    rng = np.random.default_rng(st.seed)

    train_ids, val_ids = real_split(data_dir, st.val_from)
    if not train_ids:
        raise FileNotFoundError(f"no training frames below {st.val_from} in {data_dir}")
    store_size = (2 * st.input_w, 2 * st.input_h)
    imgs, masks = [], []
    for i in train_ids:
        bgr, m = load_frame(data_dir, i)
        small = cv2.resize(bgr, store_size, interpolation=cv2.INTER_AREA)
        imgs.append(cv2.cvtColor(small, cv2.COLOR_BGR2RGB))
        masks.append(cv2.resize(m.astype(np.float32), store_size, interpolation=cv2.INTER_AREA))
    log(f"training on {len(train_ids)} real frames ({train_ids[0]}–{train_ids[-1]}), {st}")

    model = QuickSegNet(st.width)
    model.input_w, model.input_h = st.input_w, st.input_h
    model.train()
    opt = torch.optim.AdamW(model.parameters(), lr=st.lr, weight_decay=st.weight_decay)
    steps_per_epoch = math.ceil(len(train_ids) / st.batch_size)
    sched = torch.optim.lr_scheduler.OneCycleLR(
        opt, max_lr=st.lr, total_steps=st.epochs * steps_per_epoch, pct_start=0.15
    )
    try:
        from tqdm import tqdm

        bar = tqdm(total=st.epochs, desc="quickseg", file=sys.stderr, disable=not progress)
    except ImportError:  # pragma: no cover - tqdm is a project dependency
        bar = None
    t0 = time.perf_counter()
    epochs_done, stopped, loss_ema = 0, False, float("nan")
    for _ in range(st.epochs):
        order = rng.permutation(len(train_ids))
        for b in range(steps_per_epoch):
            idx = order[b * st.batch_size : (b + 1) * st.batch_size]
            xs, ys = zip(
                *(_augment(imgs[k], masks[k], rng, (st.input_w, st.input_h)) for k in idx),
                strict=True,
            )
            x = torch.from_numpy(np.stack(xs))
            y = torch.from_numpy(np.stack(ys))[:, None]
            loss = _loss(model(x), y)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            v = loss.detach().item()
            loss_ema = v if math.isnan(loss_ema) else 0.9 * loss_ema + 0.1 * v
        epochs_done += 1
        if bar is not None:
            bar.set_postfix(loss=f"{loss_ema:.3f}")
            bar.update(1)
        if time.perf_counter() - t0 > st.seconds_budget and epochs_done < st.epochs:
            stopped = True
            log(f"seconds_budget {st.seconds_budget:.0f} s reached after {epochs_done} epochs")
            break
    if bar is not None:
        bar.close()
    train_s = time.perf_counter() - t0
    model.eval()
    metrics = {
        "train_seconds": round(train_s, 1),
        "epochs_done": epochs_done,
        "stopped_early": stopped,
        "n_train": len(train_ids),
        "n_val": len(val_ids),
        "final_loss": round(loss_ema, 4),
        "settings": dataclasses.asdict(st),
    }
    if val_ids:
        ev = evaluate(model, (load_frame(data_dir, i) for i in val_ids))
        metrics["real_val_iou"] = ev["iou"]
        metrics["real_val_iou_min"] = ev["iou_min"]
        log(
            f"trained in {train_s:.0f} s ({epochs_done} epochs); real validation "
            f"{val_ids[0]}–{val_ids[-1]}: IoU {ev['iou']:.3f} (min {ev['iou_min']:.3f})"
        )
    return model, metrics


def load_or_train(
    cache: Path = CACHE,
    data_dir: Path = DATA_DIR,
    settings: TrainSettings | None = None,
    retrain: bool = False,
    progress: bool = True,
) -> tuple[QuickSegNet, dict]:
    """The cached model for these settings and data, else train it and cache it.

    The cache file holds one model; its key is :func:`settings_key` (settings, code
    version, data file names and sizes). A missing or mismatched cache, or
    ``retrain``, trains anew (~1–2 min on 2 cores) and overwrites the file.
    Returns (model in eval mode, metrics as from :func:`train` plus ``cached``).
    """
    st = settings or TrainSettings()
    key = settings_key(st, data_dir)
    cache = Path(cache).expanduser()
    if cache.exists() and not retrain:
        try:
            blob = torch.load(cache, map_location="cpu", weights_only=False)
        except Exception as e:  # corrupt or incompatible file: retrain
            log(f"ignoring unreadable cache {cache}: {e}")
            blob = None
        if blob is not None and blob.get("key") == key:
            model = QuickSegNet(blob["settings"]["width"])
            model.input_w = blob["settings"]["input_w"]
            model.input_h = blob["settings"]["input_h"]
            model.load_state_dict(blob["state_dict"])
            model.eval()
            log(f"loaded cached model {cache} (key {key})")
            return model, {**blob["metrics"], "cached": True, "key": key}
        if blob is not None:
            log(f"cache {cache} is for other settings; retraining")
    model, metrics = train(data_dir, st.val_from, settings=st, progress=progress)
    cache.parent.mkdir(parents=True, exist_ok=True)
    tmp = cache.with_suffix(f".tmp{os.getpid()}")
    torch.save(
        {
            "key": key,
            "settings": dataclasses.asdict(st),
            "state_dict": model.state_dict(),
            "metrics": metrics,
        },
        tmp,
    )
    os.replace(tmp, cache)
    log(f"cached model at {cache}")
    return model, {**metrics, "cached": False, "key": key}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=DATA_DIR, help="heron-water directory")
    ap.add_argument("--cache", type=Path, default=CACHE, help="weights cache file")
    ap.add_argument("--retrain", action="store_true", help="ignore the cache")
    ap.add_argument("--epochs", type=int, default=None, help="override TrainSettings.epochs")
    args = ap.parse_args(argv)
    if not (args.data / "images").is_dir():
        log(f"{args.data} not found (../shared beside a checkout)")
        print(json.dumps({"skipped": f"missing {args.data}"}))
        return 0
    st = TrainSettings()
    if args.epochs is not None:
        st = dataclasses.replace(st, epochs=args.epochs)
    _, metrics = load_or_train(args.cache, args.data, st, retrain=args.retrain)
    print(json.dumps(metrics))
    return 0


if __name__ == "__main__":
    sys.exit(main())
