"""bench/quickseg.py and bench/sim_realism.py on synthetic frames (no ../shared needed)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

BENCH = Path(__file__).resolve().parents[2] / "bench"


def _load(name: str):
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, BENCH / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


qs = _load("quickseg")


def _lake(h: int = 360, w: int = 640, line: int = 180, seed: int = 0):
    """A crude lake frame: sky and trees above ``line``, dark rippled water below."""
    rng = np.random.default_rng(seed)
    img = np.zeros((h, w, 3), np.uint8)
    img[:line] = (200, 170, 120)  # BGR sky
    img[line - 40 : line] = (40, 110, 50)  # tree band
    img[line:] = (90, 70, 40)
    img = np.clip(img + rng.normal(0, 8, img.shape), 0, 255).astype(np.uint8)
    mask = np.zeros((h, w), bool)
    mask[line:] = True
    return img, mask


def test_forward_shape():
    model = qs.QuickSegNet(8).eval()
    with torch.no_grad():
        out = model(torch.zeros(2, 3, qs.INPUT_H, qs.INPUT_W))
    assert out.shape == (2, 1, qs.INPUT_H, qs.INPUT_W)


def test_water_iou():
    a = np.zeros((4, 4), bool)
    b = np.zeros((4, 4), bool)
    assert qs.water_iou(a, b) == 1.0
    a[:2] = True
    assert qs.water_iou(a, b) == 0.0
    b[1:3] = True
    assert qs.water_iou(a, b) == pytest.approx(4 / 12)
    assert qs.water_iou(a, a) == 1.0
    with pytest.raises(ValueError):
        qs.water_iou(a, np.zeros((3, 4), bool))


def test_predict_upsamples_to_input_size():
    torch.manual_seed(0)
    model = qs.QuickSegNet(8).eval()
    img, _ = _lake(h=101, w=203)
    pred = qs.predict(model, img)
    assert pred.shape == (101, 203) and pred.dtype == bool
    with pytest.raises(ValueError):
        qs.predict(model, img.astype(np.float32))


def test_augment_shapes_and_binary_mask():
    img, mask = _lake(h=2 * qs.INPUT_H, w=2 * qs.INPUT_W, line=qs.INPUT_H)
    rng = np.random.default_rng(1)
    x, y = qs._augment(img[..., ::-1].copy(), mask.astype(np.float32), rng, (160, 96))
    assert x.shape == (3, 96, 160) and x.dtype == np.float32
    assert y.shape == (96, 160) and set(np.unique(y)) <= {0.0, 1.0}
    assert 0.3 < y.mean() < 0.7


def test_train_and_cache_on_synthetic_data(tmp_path: Path):
    data = tmp_path / "data"
    (data / "images").mkdir(parents=True)
    (data / "masks").mkdir()
    for i in range(1, 9):
        img, mask = _lake(line=150 + 10 * i, seed=i)
        cv2.imwrite(str(data / "images" / f"{i:03d}.jpg"), img)
        cv2.imwrite(str(data / "masks" / f"{i:03d}.png"), mask.astype(np.uint8) * 255)
    st = qs.TrainSettings(val_from=7, epochs=2, batch_size=6, width=8)
    cache = tmp_path / "qs.pt"
    model, m = qs.load_or_train(cache, data, st, progress=False)
    assert not m["cached"] and m["n_train"] == 6 and m["n_val"] == 2
    assert 0.0 <= m["real_val_iou"] <= 1.0
    again, m2 = qs.load_or_train(cache, data, st, progress=False)
    assert m2["cached"] and m2["key"] == m["key"]
    img, _ = _lake()
    assert np.array_equal(qs.predict(model, img), qs.predict(again, img))
    assert qs.settings_key(st, data) != qs.settings_key(qs.TrainSettings(), data)


def test_sim_realism_frame_sources(tmp_path: Path):
    sr = _load("sim_realism")
    for i in range(3):
        img, mask = _lake(seed=i)
        cv2.imwrite(str(tmp_path / f"left_{i:04d}.png"), img)
        cv2.imwrite(str(tmp_path / f"mask_{i:04d}.png"), mask.astype(np.uint8) * 255)
    frames = list(sr.directory_frames(tmp_path))
    assert len(frames) == 3
    assert frames[0][1].dtype == bool and frames[0][1][-1].all() and not frames[0][1][0].any()
    with pytest.raises(sr.FrameError):
        sr._check(0, np.zeros((10, 10, 3), np.uint8), np.zeros((9, 10), bool), "t")
    with pytest.raises(sr.FrameError):
        list(sr.directory_frames(tmp_path / "empty"))
    prior = np.zeros((36, 64), bool)
    prior[18:] = True
    assert sr.prior_iou(prior, frames) == pytest.approx(1.0)
    out = tmp_path / "pic.png"
    model = qs.QuickSegNet(8).eval()
    names = ["a", "b", "c"]
    size = sr.write_picture(out, model, frames, names, frames[:2], names[:2])
    assert out.exists() and 0 < size <= sr.MAX_PNG_BYTES
