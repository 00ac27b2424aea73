"""Water-segmentation benchmark of the committed perception model (no arguments).

Prints one JSON object on stdout:

* ``seg_fps`` -- forward passes per second of the model at its input size (1 x 3 x
  180 x 320, output 360 x 640 logits), batch 1, 2 threads, no grad (target >= 15);
  ``predict_fps`` -- the whole :meth:`Segmenter.predict` (resize, forward, threshold).
* ``frame_cpu_ms`` -- CPU time (ms, the process's user + system) of one forward pass by
  backend and intra-op threads ("torch_1", "torch_2", "onnx_1", "onnx_2"; onnx on its CPU
  provider) and ``frame_wall_ms`` the same passes' latency: what the perception node's
  ``backend`` and ``threads`` trade (the simulator stack runs onnx on 1 thread).
* ``heron_val_iou_pooled`` / ``heron_val_iou_mean`` -- water IoU at 640 x 360 on the
  validation block of heron-water (the block recorded in the weights' metadata,
  181-225; never trained on). Targets: pooled >= 0.97, mean >= 0.95.
* ``render_test_iou_pooled`` / ``render_test_iou_mean`` -- on 100 frames rendered here
  with ``asv sim render --n 100 --seed 99`` (the training renders used seed 1).
  Target: pooled >= 0.95.

If ``../shared/data/heron-water`` is missing, prints ``{"skipped": ...}`` and exits 0.
Runs in well under 2 minutes on 2 cores.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
DATA = ROOT.parent / "shared" / "data" / "heron-water"


def frame_cost(forward, x, n: int = 60) -> tuple[float, float]:
    """(CPU ms, wall ms) per call of ``forward`` on ``x``, the mean of ``n`` after 5."""
    import resource

    def cpu() -> float:
        r = resource.getrusage(resource.RUSAGE_SELF)
        return r.ru_utime + r.ru_stime

    for _ in range(5):
        forward(x)
    c, t = cpu(), time.perf_counter()
    for _ in range(n):
        forward(x)
    return round((cpu() - c) / n * 1e3, 1), round((time.perf_counter() - t) / n * 1e3, 1)


def main() -> int:
    if not (DATA / "images").is_dir():
        print(json.dumps({"skipped": f"missing {DATA} (../shared beside the checkout)"}))
        return 0
    import torch

    from offline.perception.dataset import find_pairs
    from offline.perception.evaluate import evaluate
    from services.perception.model import DEFAULT_WEIGHTS, metadata_path
    from services.perception.segment import Segmenter

    t0 = time.perf_counter()
    seg = Segmenter.load(DEFAULT_WEIGHTS, threads=2)
    w, h = seg.input_size
    x = torch.rand(1, 3, h, w)
    for _ in range(5):
        seg.logits(x)
    n, t = 0, time.perf_counter()
    while n < 30 or time.perf_counter() - t < 3.0:
        seg.logits(x)
        n += 1
    seg_fps = n / (time.perf_counter() - t)

    from services.perception.onnx_backend import CPU, OnnxSegmenter

    cpu_ms, wall_ms = {}, {}
    for threads in (1, 2):
        torch_seg = Segmenter.load(DEFAULT_WEIGHTS, threads=threads)
        onnx_seg = OnnxSegmenter.load(providers=[CPU], threads=threads)
        for name, f in (("torch", torch_seg.logits), ("onnx", onnx_seg.forward)):
            arg = x if name == "torch" else x.numpy()
            cpu_ms[f"{name}_{threads}"], wall_ms[f"{name}_{threads}"] = frame_cost(f, arg)
    torch.set_num_threads(2)

    meta = json.loads(metadata_path(DEFAULT_WEIGHTS).read_text())
    lo, hi = meta.get("val_block", [181, 225])
    heron = evaluate(seg, find_pairs(DATA, lo=lo, hi=hi))
    out = {
        "seg_fps": round(seg_fps, 1),
        "predict_fps": heron["fps"],
        "threads": torch.get_num_threads(),
        "frame_cpu_ms": cpu_ms,
        "frame_wall_ms": wall_ms,
        "input_size": [w, h],
        "heron_val_block": [lo, hi],
        "heron_val_n": heron["n"],
        "heron_val_iou_pooled": heron["iou_pooled"],
        "heron_val_iou_mean": heron["iou_mean"],
        "heron_val_iou_min": heron["iou_min"],
    }
    try:
        from sim.cli import render

        with tempfile.TemporaryDirectory() as tmp:
            import contextlib
            import io

            with contextlib.redirect_stderr(io.StringIO()):
                render(None, 100, Path(tmp), seed=99)
            rend = evaluate(seg, find_pairs(tmp, tmp))
        out.update(
            render_test_n=rend["n"],
            render_test_seed=99,
            render_test_iou_pooled=rend["iou_pooled"],
            render_test_iou_mean=rend["iou_mean"],
        )
    except Exception as e:  # the simulator is optional for this bench
        out["render_test_error"] = f"{type(e).__name__}: {e}"
    out["targets_met"] = bool(
        out["seg_fps"] >= 15
        and out["heron_val_iou_pooled"] >= 0.97
        and out["heron_val_iou_mean"] >= 0.95
        and out.get("render_test_iou_pooled", 0) >= 0.95
    )
    out["seconds"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
