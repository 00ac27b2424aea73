"""Camera-side perception benchmark (no arguments): JSON on stdout, logs on stderr.

One section per function (``SECTIONS``), each returning its keys; :func:`main` merges them
(a section that raises reports ``<section>_error`` instead) and adds ``seconds``.

:func:`seg_section` -- water segmentation, the onnx backend against the torch one, on the
CPU, 2 threads, batch 1, the whole ``predict_prob`` (BGR 640 x 360 → resize, RGB, model,
probability at 640 x 360):

* ``onnx_seg_fps`` / ``torch_seg_fps`` -- 1 / the median time of one ``predict_prob`` of
  :class:`~services.perception.onnx_backend.OnnxSegmenter` on onnxruntime's CPU execution
  provider and of :class:`~services.perception.segment.Segmenter`, after a warm-up, the two
  timed in alternating blocks (4 of 1 s each, so a change in load falls on both);
  ``*_seg_ms_p50`` / ``*_seg_ms_p90`` the times. Target: ``onnx_seg_fps >= torch_seg_fps``.
* ``onnx_providers`` -- the providers the timed session ran on; ``onnx_providers_auto``
  -- what the node's ``backend = "onnx"`` would choose on this machine.
* ``onnx_torch_iou`` / ``onnx_torch_max_abs`` -- pooled IoU of the two backends' water
  masks and max |p_onnx - p_torch| (:func:`offline.perception.evaluate.parity`) on the
  heron-water validation block recorded in the weights' metadata (181-225) when
  ``../shared/data/heron-water`` exists, else on frames rendered from the example lake
  (``parity_frames`` says which; the timings use the same frames). Tolerance: IoU >=
  0.999 and max_abs < 1e-3.
* ``onnx_export_s`` -- the export of the default weights (into a temporary folder, so the
  user's cache is left alone).

:func:`sgbm_section` -- the camera service's stereo depth
(:class:`~services.camera.stereo.StereoMatcher`, default settings) on 12 near-shore pairs
rendered from the example lake at 640 x 360 (the simulator's camera with its stereo noise
on), OpenCV on one thread:

* ``sgbm_ms_p50`` / ``sgbm_ms_p90`` -- one whole depth image (SGBM with its checks, the
  sub-pixel refinement, the finer horizon band). Target: <= 60 ms.
  ``sgbm_single_pass_ms_p50`` -- without the horizon band; ``sgbm_raw_ms_p50`` -- OpenCV's
  SGBM call alone.
* ``sgbm_shore_rel_err_p50`` -- median |Z / Z_true - 1| on shore pixels 10-25 m away (the
  renderer's exact depth), ``sgbm_shore_bias`` the signed median; the same for the single
  pass and for SGBM without the refinement; ``sgbm_valid_shore_fraction`` -- the shore
  pixels with depth. Target: <= 0.10.

About a minute on 2 cores.
"""

from __future__ import annotations

import json
import logging
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
HERON = ROOT.parent / "shared" / "data" / "heron-water"
THREADS = 2
WARMUP = 5
ROUNDS = 4
BLOCK_S = 1.0
BLOCK_CALLS = 15
RENDER_N, RENDER_SEED = 16, 99
SGBM_FRAMES, SGBM_SEED = 12, 5

log = logging.getLogger("bench.camera")


def _frames() -> tuple[list, str]:
    """(BGR 640 x 360 frames, what they are): heron-water's validation block, else renders."""
    import cv2

    if (HERON / "images").is_dir():
        from offline.perception.dataset import find_pairs
        from services.perception.model import DEFAULT_WEIGHTS, metadata_path

        meta = json.loads(metadata_path(DEFAULT_WEIGHTS).read_text())
        lo, hi = meta.get("val_block", [181, 225])
        frames = []
        for p in find_pairs(HERON, lo=lo, hi=hi):
            bgr = cv2.imread(str(p.image), cv2.IMREAD_COLOR)
            if bgr.shape[:2] != (360, 640):
                bgr = cv2.resize(bgr, (640, 360), interpolation=cv2.INTER_AREA)
            frames.append(bgr)
        return frames, f"heron-water validation {lo}-{hi}"
    from sim.camera import render_dataset

    frames = [left for left, _ in render_dataset(n=RENDER_N, seed=RENDER_SEED)]
    return (
        frames,
        f"rendered example lake (sim.camera.render_dataset n={RENDER_N} seed={RENDER_SEED})",
    )


def _time(fns: dict[str, Callable], frames: list) -> dict[str, list[float]]:
    """Seconds per call of each ``fn(frame)``, cycling over ``frames``: after a warm-up,
    ``ROUNDS`` rounds in which each function runs alone for ``BLOCK_S`` (at least
    ``BLOCK_CALLS`` calls), so that a change in the machine's load falls on all alike."""
    for fn in fns.values():
        for f in frames[:WARMUP]:
            fn(f)
    out: dict[str, list[float]] = {k: [] for k in fns}
    i = 0
    for _ in range(ROUNDS):
        for name, fn in fns.items():
            t_end, n = time.perf_counter() + BLOCK_S, 0
            while n < BLOCK_CALLS or time.perf_counter() < t_end:
                f = frames[i % len(frames)]
                t0 = time.perf_counter()
                fn(f)
                out[name].append(time.perf_counter() - t0)
                i, n = i + 1, n + 1
    return out


def _stats(prefix: str, times: list[float]) -> dict:
    import numpy as np

    p50, p90 = (float(np.percentile(times, q)) for q in (50, 90))
    return {
        f"{prefix}_seg_fps": round(1.0 / p50, 1),
        f"{prefix}_seg_ms_p50": round(p50 * 1e3, 2),
        f"{prefix}_seg_ms_p90": round(p90 * 1e3, 2),
        f"{prefix}_seg_calls": len(times),
    }


def seg_section() -> dict:
    """The segmentation keys (module docstring)."""
    import onnxruntime as ort

    from offline.perception.evaluate import parity
    from services.perception.model import DEFAULT_WEIGHTS
    from services.perception.onnx_backend import (
        CPU,
        OnnxSegmenter,
        choose_providers,
        default_model,
    )
    from services.perception.segment import Segmenter

    frames, what = _frames()
    log.info("%d frames: %s", len(frames), what)
    torch_seg = Segmenter.load(DEFAULT_WEIGHTS, threads=THREADS)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        path = default_model(DEFAULT_WEIGHTS, Path(tmp))
        export_s = time.perf_counter() - t0
        onnx_seg = OnnxSegmenter.load(path, providers=[CPU], threads=THREADS)
    out: dict = {}
    log.info("timing")
    times = _time({"torch": torch_seg.predict_prob, "onnx": onnx_seg.predict_prob}, frames)
    for name, t in times.items():
        out.update(_stats(name, t))
    log.info("parity")
    par = parity(torch_seg, onnx_seg, frames)
    out.update(
        onnx_providers=onnx_seg.providers,
        onnx_providers_auto=choose_providers(ort.get_available_providers()),
        onnxruntime=ort.__version__,
        threads=THREADS,
        frame_size=[640, 360],
        parity_frames=what,
        parity_n=par["n"],
        onnx_torch_iou=par["iou_pooled"],
        onnx_torch_iou_min=par["iou_min"],
        onnx_torch_max_abs=par["max_abs"],
        onnx_torch_pixels_differ=par["pixels_differ"],
        onnx_export_s=round(export_s, 1),
    )
    out["seg_targets_met"] = bool(out["onnx_seg_fps"] >= out["torch_seg_fps"] and par["ok"])
    return out


def sgbm_section() -> dict:
    """The stereo keys (module docstring): one core, the Heron's 640 x 360."""
    import cv2
    import numpy as np

    from services.camera.stereo import StereoConfig, StereoMatcher
    from sim.camera import CameraConfig, StereoCamera, poses_near_shore
    from sim.scenario import load_scenario
    from sim.world import build_world

    cv2.setNumThreads(1)
    world = build_world(load_scenario(None))
    cam = StereoCamera(world)  # as the simulator publishes (its stereo noise on)
    exact = StereoCamera(world, CameraConfig(disparity_sigma_px=0.0))
    poses = poses_near_shore(world, SGBM_FRAMES, SGBM_SEED)
    log.info("rendering %d near-shore pairs", len(poses))
    frames = [(cam.render(*p), exact.render(*p)) for p in poses]
    c = cam.cfg
    full = StereoMatcher(c.fx, c.baseline_m)
    single = StereoMatcher(c.fx, c.baseline_m, StereoConfig(upsample=1))
    pairs = [(f.left, f.right) for f, _ in frames]
    log.info("timing SGBM")
    times = _time(
        {
            "sgbm": lambda p: full.depth(*p, c.cy),
            "single": lambda p: single.depth(*p, c.cy),
            "raw": lambda p: full.sgbm_disparity(*p),
        },
        pairs,
    )
    rel: dict[str, list] = {"full": [], "single": [], "raw": []}
    valid = [0, 0]  # shore pixels with depth, shore pixels
    for f, ex in frames:
        shore = ~ex.water & (ex.depth >= 10) & (ex.depth <= 25)
        z = {
            "full": full.depth(f.left, f.right, c.cy),
            "single": single.depth(f.left, f.right, c.cy),
            "raw": full.to_depth(full.sgbm_disparity(f.left, f.right)),
        }
        ok = shore & np.isfinite(z["full"])
        valid[0], valid[1] = valid[0] + int(ok.sum()), valid[1] + int(shore.sum())
        for k, v in z.items():
            m = ok & np.isfinite(v)
            rel[k].append(v[m] / ex.depth[m] - 1)
    err = {k: np.concatenate(v) for k, v in rel.items()}
    out = {
        "sgbm_ms_p50": round(float(np.median(times["sgbm"])) * 1e3, 1),
        "sgbm_ms_p90": round(float(np.percentile(times["sgbm"], 90)) * 1e3, 1),
        "sgbm_single_pass_ms_p50": round(float(np.median(times["single"])) * 1e3, 1),
        "sgbm_raw_ms_p50": round(float(np.median(times["raw"])) * 1e3, 1),
        "sgbm_frames": len(frames),
        "sgbm_shore_pixels": int(err["full"].size),
        "sgbm_shore_rel_err_p50": round(float(np.median(np.abs(err["full"]))), 4),
        "sgbm_shore_bias": round(float(np.median(err["full"])), 4),
        "sgbm_single_pass_rel_err_p50": round(float(np.median(np.abs(err["single"]))), 4),
        "sgbm_unrefined_rel_err_p50": round(float(np.median(np.abs(err["raw"]))), 4),
        "sgbm_valid_shore_fraction": round(valid[0] / max(valid[1], 1), 3),
    }
    out["sgbm_targets_met"] = bool(
        out["sgbm_ms_p50"] <= 60 and out["sgbm_shore_rel_err_p50"] <= 0.1
    )
    return out


SECTIONS: list[Callable[[], dict]] = [seg_section, sgbm_section]


def main() -> int:
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(name)s: %(message)s")
    t0 = time.perf_counter()
    out: dict = {}
    for section in SECTIONS:
        name = section.__name__.removesuffix("_section")
        try:
            out.update(section())
        except Exception as e:  # noqa: BLE001 - one section's failure is reported, not fatal
            log.exception("section %s failed", name)
            out[f"{name}_error"] = f"{type(e).__name__}: {e}"
    out["seconds"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
