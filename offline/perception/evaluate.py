"""Segmentation quality on labelled frames: water IoU per image and pooled (offline).

Source: the water-class IoU of maritime segmentation benchmarks (Bovcon, Muhovic, Vranac,
Mozetic, Pers, Kristan, "MODS - A USV-Oriented Object Detection and Obstacle Segmentation
Benchmark", IEEE T-ITS 2022), by which the paper's Sec. "Terrain Assessment with Stereo
Camera" model is judged. :func:`parity` compares two segmenters (the onnx backend against
the torch one) on the same frames.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from typing import Protocol

import cv2
import numpy as np

from offline.perception.dataset import Pair, load_pair
from services.perception.onnx_backend import PARITY_MAX_ABS, PARITY_MIN_IOU
from services.perception.segment import Segmenter


class ProbSegmenter(Protocol):
    def predict_prob(self, bgr: np.ndarray) -> np.ndarray: ...


def water_iou(pred: np.ndarray, true: np.ndarray) -> float:
    """Water IoU of two bool masks; 1.0 when neither has any water."""
    union = int(np.logical_or(pred, true).sum())
    if union == 0:
        return 1.0
    return float(np.logical_and(pred, true).sum() / union)


def evaluate(seg: Segmenter, pairs: Iterable[Pair], size: tuple[int, int] = (640, 360)) -> dict:
    """IoU of the water class at ``size`` (w, h) over image/mask pairs.

    Returns ``n``, ``iou_mean`` (per image; no water in both counts 1), ``iou_median``,
    ``iou_min``, ``iou_pooled`` (intersection and union summed over all pixels), ``fps``
    (end-to-end :meth:`Segmenter.predict` rate, disk reads excluded) and ``per_image``.
    """
    ious: dict[str, float] = {}
    inter = union = 0
    t_pred = 0.0
    for p in pairs:
        bgr, true = load_pair(p)
        if (bgr.shape[1], bgr.shape[0]) != tuple(size):
            bgr = cv2.resize(bgr, size, interpolation=cv2.INTER_AREA)
            true = cv2.resize(true.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST) > 0
        t0 = time.perf_counter()
        pred = seg.predict(bgr)
        t_pred += time.perf_counter() - t0
        ious[p.stem] = water_iou(pred, true)
        inter += int(np.logical_and(pred, true).sum())
        union += int(np.logical_or(pred, true).sum())
    if not ious:
        raise ValueError("no image/mask pairs to evaluate")
    v = np.array(list(ious.values()))
    return {
        "n": len(ious),
        "iou_mean": round(float(v.mean()), 4),
        "iou_pooled": round(inter / union if union else 1.0, 4),
        "iou_median": round(float(np.median(v)), 4),
        "iou_min": round(float(v.min()), 4),
        "fps": round(len(ious) / t_pred, 1) if t_pred > 0 else None,
        "per_image": {k: round(x, 4) for k, x in ious.items()},
    }


def parity(
    reference: ProbSegmenter,
    candidate: ProbSegmenter,
    images: Iterable[np.ndarray],
    min_iou: float = PARITY_MIN_IOU,
    abs_tol: float = PARITY_MAX_ABS,
) -> dict:
    """How closely ``candidate`` (e.g. the onnx backend) reproduces ``reference`` (the torch
    one) on BGR uint8 ``images``: ``n``; ``iou_pooled`` of the two water masks (p > 0.5;
    intersection and union summed over every frame) and ``iou_min`` (per frame, no water
    in both = 1); ``max_abs`` = max |p_candidate - p_reference| over every pixel;
    ``pixels_differ`` (mask pixels that disagree); ``ok`` = ``iou_pooled >= min_iou`` and
    ``max_abs < abs_tol`` (the stated tolerance, :mod:`services.perception.onnx_backend`).
    """
    n = inter = union = differ = 0
    worst = 0.0
    ious: list[float] = []
    for bgr in images:
        pr, pc = reference.predict_prob(bgr), candidate.predict_prob(bgr)
        if pr.shape != pc.shape:
            raise ValueError(f"probability shapes differ: {pr.shape} and {pc.shape}")
        a, b = pr > 0.5, pc > 0.5
        inter += int(np.logical_and(a, b).sum())
        union += int(np.logical_or(a, b).sum())
        differ += int(np.logical_xor(a, b).sum())
        ious.append(water_iou(b, a))
        worst = max(worst, float(np.abs(pc - pr).max()))
        n += 1
    if not n:
        raise ValueError("no frames to compare")
    iou = inter / union if union else 1.0
    return {
        "n": n,
        "iou_pooled": round(iou, 6),
        "iou_min": round(min(ious), 6),
        "max_abs": float(f"{worst:.3g}"),
        "pixels_differ": differ,
        "tolerance": {"iou_pooled_min": min_iou, "max_abs_below": abs_tol},
        "ok": bool(iou >= min_iou and worst < abs_tol),
    }
