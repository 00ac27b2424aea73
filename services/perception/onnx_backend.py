"""Water segmentation with onnxruntime: :class:`OnnxSegmenter` (the perception node's
``backend = "onnx"``), a drop-in for :class:`~services.perception.segment.Segmenter`.

Source: the paper (Huang et al., ICRA 2023) ran its segmentation network under TensorRT on
the Jetson in under 50 ms a frame; this runs the exported graph
(:func:`services.perception.export.export_onnx`: model + sigmoid, input ``rgb``
(1, 3, 180, 320) RGB float in [0, 1], output ``water_prob`` (1, 1, 360, 640)) with
onnxruntime on whatever execution provider the installed build has.

    seg = OnnxSegmenter.load()             # the default weights, exported once and cached
    seg = OnnxSegmenter.load("m.onnx")     # a given export
    water = seg.predict(bgr)               # bool (H, W), True = water
    prob = seg.predict_prob(bgr)           # float32 (H, W) in [0, 1]
    seg.providers                          # what the session really runs on

* **Providers** (:func:`choose_providers`, :func:`provider_options`): TensorRT's
  (fp16, engines cached in ``$XDG_CACHE_HOME/asv-nav/trt``, default ``~/.cache/...``: the
  first session on a Jetson builds the engine, which takes minutes; later ones load it),
  then CUDA's, then the CPU's, keeping only those the installed onnxruntime offers (PyPI's
  ``onnxruntime`` has the CPU one; on a Jetson install NVIDIA's ``onnxruntime-gpu`` wheel for
  the JetPack). Session: ``THREADS`` (2) intra-op threads, as the torch backend, one
  inter-op thread, graph optimisation ``ORT_ENABLE_ALL``.
* **Preprocessing** is the torch backend's (:func:`~services.perception.segment.to_input`);
  the output is resized to the image's size when that is not 640 x 360.
* **Refusals**: :meth:`OnnxSegmenter.load` raises :class:`OnnxModelError` (a
  :class:`~services.perception.model.WeightsError`) naming the file when it is missing,
  not a loadable ONNX model, or its input is not ``rgb`` float (1, 3, 180, 320) or its
  output not ``water_prob`` float (1, 1, 360, 640).
* **Default model** (:func:`default_model`): the default torch weights exported on first
  use to ``$XDG_CACHE_HOME/asv-nav/onnx/<weights stem>-<sha256[:16] of the weights>.onnx``
  (atomically), reused while the weights are unchanged and exported anew when they change
  (older exports are left in place); each step is logged (``asv.perception``).
* **Tolerance** (against the torch backend, on the CPU provider): pooled IoU of the two
  water masks >= :data:`PARITY_MIN_IOU` (0.999) and max |p_onnx - p_torch| <
  :data:`PARITY_MAX_ABS` (1e-3) on the validation frames
  (:func:`offline.perception.evaluate.parity`, ``asv perception parity``). TensorRT in
  fp16 is not held to it (not measured here: no Jetson); run ``asv perception parity`` there.
"""

from __future__ import annotations

import hashlib
import logging
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from services.perception.export import INPUT_NAME, OUTPUT_NAME, export_onnx
from services.perception.model import (
    DEFAULT_WEIGHTS,
    INPUT_H,
    INPUT_W,
    OUTPUT_H,
    OUTPUT_W,
    WeightsError,
)
from services.perception.segment import THREADS, ProbabilitySegmenter

log = logging.getLogger("asv.perception")

TENSORRT = "TensorrtExecutionProvider"
CUDA = "CUDAExecutionProvider"
CPU = "CPUExecutionProvider"
PREFERENCE = (TENSORRT, CUDA, CPU)
"""Execution providers in the order they are preferred."""
INPUT_SHAPE = [1, 3, INPUT_H, INPUT_W]
OUTPUT_SHAPE = [1, 1, OUTPUT_H, OUTPUT_W]
FLOAT = "tensor(float)"
PARITY_MIN_IOU = 0.999
"""Pooled IoU the onnx backend's water masks must reach against the torch backend's."""
PARITY_MAX_ABS = 1e-3
"""Bound on max |p_onnx - p_torch| (water probability) over every pixel of every frame."""


class OnnxModelError(WeightsError):
    """An ONNX model file is missing, not loadable, or not the segmenter's graph."""


# ------------------------------------------------------------------------ providers (pure)


def choose_providers(available: Sequence[str]) -> list[str]:
    """The providers to ask for, best first: TensorRT, CUDA, CPU, of those ``available``
    (``onnxruntime.get_available_providers()``); others (Azure, ...) are ignored."""
    have = set(available)
    return [p for p in PREFERENCE if p in have]


def cache_home() -> Path:
    """``$XDG_CACHE_HOME/asv-nav`` (``~/.cache/asv-nav`` without the variable)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path("~/.cache").expanduser())
    return Path(base) / "asv-nav"


def provider_options(providers: Sequence[str], trt_cache: Path | None = None) -> list[dict]:
    """The options of each of ``providers`` (same order), for ``InferenceSession``'s
    ``provider_options``: TensorRT in fp16 with its engine and timing caches in
    ``trt_cache`` (default ``cache_home() / "trt"``); the others' defaults."""
    trt = str(trt_cache if trt_cache is not None else cache_home() / "trt")
    out: list[dict] = []
    for p in providers:
        if p == TENSORRT:
            out.append(
                {
                    "trt_fp16_enable": True,
                    "trt_engine_cache_enable": True,
                    "trt_engine_cache_path": trt,
                    "trt_timing_cache_enable": True,
                    "trt_timing_cache_path": trt,
                }
            )
        else:
            out.append({})
    return out


# --------------------------------------------------------------------------- default model


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def default_model(
    weights: Path | str = DEFAULT_WEIGHTS, cache: Path | None = None, force: bool = False
) -> Path:
    """The ONNX export of ``weights`` in ``cache`` (default ``cache_home() / "onnx"``),
    named ``<stem>-<sha256[:16]>.onnx``: exported (atomically) when absent or ``force``,
    else reused. WeightsError for bad weights, OnnxModelError when the export fails."""
    weights = Path(weights)
    if not weights.is_file():
        raise WeightsError(f"weights file {weights} not found")
    sha = sha256_file(weights)[:16]
    out = (cache if cache is not None else cache_home() / "onnx") / f"{weights.stem}-{sha}.onnx"
    if out.is_file() and not force:
        log.info("onnx backend: reusing %s (export of %s, sha256 %s)", out, weights, sha)
        return out
    t0 = time.perf_counter()
    try:
        export_onnx(weights, out)
    except WeightsError:
        raise
    except Exception as e:  # the exporter's own errors (no onnx package, ...), named
        raise OnnxModelError(f"exporting {weights} to ONNX ({out}) failed: {e}") from e
    if sha256_file(weights)[:16] != sha:  # replaced while exporting: do not cache it as sha
        out.unlink(missing_ok=True)
        raise OnnxModelError(f"weights file {weights} changed while being exported; retry")
    log.info(
        "onnx backend: exported %s (sha256 %s) to %s in %.1f s",
        weights,
        sha,
        out,
        time.perf_counter() - t0,
    )
    return out


# ------------------------------------------------------------------------------- segmenter


def _session_options(threads: int) -> Any:
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return so


def _check_io(session: Any, path: Path) -> None:
    """OnnxModelError naming ``path`` unless the graph is rgb (1,3,180,320) -> water_prob."""
    for kind, args, name, shape in (
        ("input", session.get_inputs(), INPUT_NAME, INPUT_SHAPE),
        ("output", session.get_outputs(), OUTPUT_NAME, OUTPUT_SHAPE),
    ):
        got = [(a.name, list(a.shape), a.type) for a in args]
        if got != [(name, shape, FLOAT)]:
            raise OnnxModelError(
                f"ONNX model {path}: {kind}s {got}, want one {kind} {name!r} {FLOAT} "
                f"of shape {shape} (export it with `asv perception export`)"
            )


class OnnxSegmenter(ProbabilitySegmenter):
    """An exported water-segmentation model in onnxruntime; see the module docstring."""

    def __init__(self, session: Any, path: Path) -> None:
        _check_io(session, path)
        self.session = session
        self.path = path
        self.providers: list[str] = list(session.get_providers())
        self.input_size = (INPUT_W, INPUT_H)  # (w, h)
        self.output_size = (OUTPUT_W, OUTPUT_H)  # (w, h)

    @classmethod
    def load(
        cls,
        path: Path | str | None = None,
        providers: Sequence[str] | None = None,
        threads: int = THREADS,
        weights: Path | str = DEFAULT_WEIGHTS,
        cache: Path | None = None,
    ) -> OnnxSegmenter:
        """The model at ``path`` (None or "": :func:`default_model` of ``weights``, in
        ``cache``) on ``providers`` (None: :func:`choose_providers` of what is installed).
        ImportError without onnxruntime; OnnxModelError / WeightsError naming the file."""
        import onnxruntime as ort

        chosen = list(providers) if providers is not None else None
        if chosen is None:
            chosen = choose_providers(ort.get_available_providers())
        if not chosen:
            raise OnnxModelError(
                f"no usable onnxruntime execution provider in {ort.get_available_providers()}"
            )
        if path:
            return cls._open(Path(path), chosen, threads)
        p = default_model(weights, cache)
        try:
            return cls._open(p, chosen, threads)
        except OnnxModelError as e:  # a damaged cache file: export it again, once
            log.warning("onnx backend: cached %s unusable (%s); exporting again", p, e)
            return cls._open(default_model(weights, cache, force=True), chosen, threads)

    @classmethod
    def _open(cls, path: Path, providers: list[str], threads: int) -> OnnxSegmenter:
        import onnxruntime as ort

        if not path.is_file():
            raise OnnxModelError(f"ONNX model {path} not found")
        opts = provider_options(providers)
        for p, o in zip(providers, opts, strict=True):
            if p == TENSORRT:
                Path(o["trt_engine_cache_path"]).mkdir(parents=True, exist_ok=True)
        try:
            session = ort.InferenceSession(
                str(path), _session_options(threads), providers=providers, provider_options=opts
            )
        except Exception as e:  # onnxruntime's InvalidProtobuf, Fail, ...: named
            raise OnnxModelError(f"ONNX model {path} does not load: {e}") from e
        seg = cls(session, path)
        log.info("onnx backend: %s on %s, %d threads", path, ", ".join(seg.providers), threads)
        return seg

    def forward(self, x: np.ndarray) -> np.ndarray:
        (prob,) = self.session.run([OUTPUT_NAME], {INPUT_NAME: x})
        return prob[0, 0]
