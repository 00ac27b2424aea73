"""The segmentation model → ONNX: :func:`export_onnx` (``asv perception export`` and the
onnx backend's default model, :mod:`services.perception.onnx_backend`).

The graph is the model followed by a sigmoid, exported with the TorchScript exporter
(``dynamo=False``) at a fixed shape: input ``rgb`` (1, 3, 180, 320) RGB float in [0, 1],
output ``water_prob`` (1, 1, 360, 640) water probability. It lives here, not in
``offline/``, because the perception service exports its default ONNX model on first use
and a service does not import the offline tools. torch is imported only when exporting;
the exporter needs the ``onnx`` package.
"""

from __future__ import annotations

import warnings
from pathlib import Path

from common.fileio import atomic_target, check_target

MIN_OPSET = 9
"""The oldest ONNX opset the model exports to (its bilinear upsampling needs opset 9)."""
DEFAULT_OPSET = 17
INPUT_NAME = "rgb"
OUTPUT_NAME = "water_prob"


def supported_opsets() -> range:
    """The ONNX opsets :func:`export_onnx` writes: :data:`MIN_OPSET` up to the newest the
    installed torch's TorchScript exporter supports (20 in torch 2.13)."""
    from torch.onnx import _constants

    return range(MIN_OPSET, getattr(_constants, "ONNX_TORCHSCRIPT_EXPORTER_MAX_OPSET", 20) + 1)


def check_export(out: Path, opset: int) -> None:
    """Refuse an export before anything is loaded or written: ``ValueError`` for an
    unsupported ``opset``, ``NotRegularFileError`` for an ``out`` that exists and is not
    a regular file (a folder, ...)."""
    ok = supported_opsets()
    if opset not in ok:
        raise ValueError(f"--opset must be one of {ok.start}..{ok.stop - 1}, got {opset}")
    check_target(out)


def export_onnx(weights: Path, out: Path, opset: int = DEFAULT_OPSET) -> Path:
    """Export the model + sigmoid with a fixed input shape to ONNX (TorchScript exporter),
    atomically (a failed export leaves ``out`` as it was); refused as :func:`check_export`,
    and with :class:`~services.perception.model.WeightsError` for bad ``weights``."""
    import torch

    from services.perception.model import load_weights

    out = Path(out)
    check_export(out, opset)
    model = load_weights(weights)
    w, h = model.input_size

    class Prob(torch.nn.Module):
        def __init__(self, m: torch.nn.Module) -> None:
            super().__init__()
            self.m = m

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return torch.sigmoid(self.m(x))

    with atomic_target(out, suffix=".onnx") as tmp, torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # the legacy exporter is wanted
        torch.onnx.export(
            Prob(model).eval(),
            (torch.rand(1, 3, h, w),),
            str(tmp),
            input_names=[INPUT_NAME],
            output_names=[OUTPUT_NAME],
            opset_version=opset,
            dynamo=False,
        )
    return out
