"""The eWaSR-style network: shapes, size, and strict weights loading."""

from __future__ import annotations

import json

import pytest
import torch

from services.perception.model import (
    ARCH,
    ARCH_VERSION,
    DEFAULT_WEIGHTS,
    INPUT_H,
    INPUT_W,
    EWaSRLite,
    WeightsError,
    load_weights,
    metadata_path,
    n_params,
    save_weights,
)


@pytest.fixture(scope="module")
def model() -> EWaSRLite:
    torch.manual_seed(0)
    return EWaSRLite().eval()


def test_output_shape_and_size(model: EWaSRLite) -> None:
    assert (INPUT_W, INPUT_H) == (320, 180)
    with torch.no_grad():
        y = model(torch.rand(2, 3, INPUT_H, INPUT_W))
        z = model(torch.rand(1, 3, INPUT_H, INPUT_W), out_size=(INPUT_H, INPUT_W))
    assert y.shape == (2, 1, 360, 640)
    assert z.shape == (1, 1, INPUT_H, INPUT_W)
    assert torch.isfinite(y).all()
    assert 1_000_000 <= n_params(model) <= 2_000_000


def test_save_load_roundtrip(model: EWaSRLite, tmp_path) -> None:
    p = save_weights(model, tmp_path / "m.pt", {"note": "x"})
    assert json.loads(metadata_path(p).read_text())["note"] == "x"
    m2 = load_weights(p)
    x = torch.rand(1, 3, INPUT_H, INPUT_W)
    with torch.no_grad():
        # fp16 storage: probabilities agree closely.
        d = (torch.sigmoid(model(x)) - torch.sigmoid(m2(x))).abs().max()
    assert d < 0.02


def test_missing_file_is_named(tmp_path) -> None:
    p = tmp_path / "nope.pt"
    with pytest.raises(WeightsError, match="nope.pt.*not found"):
        load_weights(p)


def test_garbage_file_is_named(tmp_path) -> None:
    p = tmp_path / "junk.pt"
    p.write_bytes(b"not a torch file")
    with pytest.raises(WeightsError, match="junk.pt.*unreadable"):
        load_weights(p)


def _blob(model: EWaSRLite) -> dict:
    return {
        "arch": ARCH,
        "arch_version": ARCH_VERSION,
        "config": model.config(),
        "state_dict": {k: v.clone() for k, v in model.state_dict().items()},
    }


def test_wrong_arch_version_shape_keys(model: EWaSRLite, tmp_path) -> None:
    cases = []
    b = _blob(model)
    b["arch"] = "wasr-resnet101"
    cases.append((b, "architecture 'wasr-resnet101'"))
    b = _blob(model)
    b["arch_version"] = ARCH_VERSION + 1
    cases.append((b, f"version {ARCH_VERSION + 1}"))
    b = _blob(model)
    b["state_dict"]["head.weight"] = torch.zeros(2, 32, 1, 1)
    cases.append((b, "shape mismatch for head.weight"))
    b = _blob(model)
    del b["state_dict"]["head.bias"]
    cases.append((b, "missing.*head.bias"))
    b = _blob(model)
    b["config"]["widths"] = [16, 32, 64, 96]  # a different (smaller) network's config
    cases.append((b, "shape mismatch"))
    for i, (blob, msg) in enumerate(cases):
        p = tmp_path / f"bad{i}.pt"
        torch.save(blob, p)
        with pytest.raises(WeightsError, match=f"bad{i}.pt.*{msg}"):
            load_weights(p)


def test_input_size_mismatch(model: EWaSRLite, tmp_path) -> None:
    p = save_weights(model, tmp_path / "m.pt")
    with pytest.raises(WeightsError, match=r"m.pt: input size \(320, 180\)"):
        load_weights(p, input_size=(640, 360))


def test_committed_weights() -> None:
    assert DEFAULT_WEIGHTS.is_file(), f"{DEFAULT_WEIGHTS} is not committed"
    assert DEFAULT_WEIGHTS.stat().st_size <= 10_000_000
    meta = json.loads(metadata_path(DEFAULT_WEIGHTS).read_text())
    for key in ("arch", "arch_version", "input_size", "training_command", "val", "data_hash"):
        assert key in meta
    assert meta["arch"] == ARCH and meta["arch_version"] == ARCH_VERSION
    m = load_weights(DEFAULT_WEIGHTS)
    assert m.input_size == (INPUT_W, INPUT_H)


def test_docstring_widths_are_the_codes() -> None:
    """The module docstring's channel widths are those the network really has."""
    import re

    from services.perception import model as m

    doc = " ".join(m.__doc__.split())
    stages = re.search(r"DEFAULT_WIDTHS`` = (\d+)/(\d+)/(\d+)/(\d+)", doc)
    assert stages and tuple(int(w) for w in stages.groups()) == m.DEFAULT_WIDTHS
    net = m.EWaSRLite()
    built = tuple(
        [mod for mod in layer.modules() if isinstance(mod, torch.nn.Conv2d)][-1].out_channels
        for layer in (net.layer1, net.layer2, net.layer3, net.layer4)
    )
    assert built == m.DEFAULT_WIDTHS
    assert re.search(rf"``STEM_WIDTH`` = {m.STEM_WIDTH} channels", doc)
    assert net.stem[0].out_channels == m.STEM_WIDTH
    assert re.search(rf"``DECODER_WIDTH`` = {m.DECODER_WIDTH} at 1/8", doc)
    fuse = [c for c in net.ffm2.modules() if isinstance(c, torch.nn.Conv2d)][0]  # the 3x3
    assert fuse.kernel_size == (3, 3) and fuse.out_channels == m.DECODER_WIDTH
