"""The onnx segmentation backend: provider choice, refusals, parity with torch on rendered
frames, the node on a memory bus with ``backend = "onnx"``, and the default model's cache.

The export and the sessions are real (onnxruntime's CPU provider); the simulator renders
the frames. The cache lives under a temporary ``XDG_CACHE_HOME``, never the user's."""

from __future__ import annotations

import hashlib
import json
import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch
from support.helpers import HandledBus
from support.helpers import wait_or_fail as wait_for
from support.pond_frames import write_heron
from support.sim_worlds import wall_world

from common import vehicle
from common.bus import Bus
from common.config import ConfigError, load
from common.messages import CameraImage, DepthImage, Waterline
from offline.perception.evaluate import parity
from services.perception import onnx_backend
from services.perception.model import DEFAULT_WEIGHTS, WeightsError, load_weights, save_weights
from services.perception.node import PerceptionConfig, PerceptionNode, main
from services.perception.onnx_backend import (
    CPU,
    CUDA,
    TENSORRT,
    OnnxModelError,
    OnnxSegmenter,
    choose_providers,
    default_model,
    provider_options,
)
from services.perception.segment import Segmenter
from services.perception.waterline import HIT
from sim.camera import StereoCamera, render_dataset

ort = pytest.importorskip("onnxruntime")
onnx = pytest.importorskip("onnx")

N_FRAMES = 10


@pytest.fixture(autouse=True)
def _cache_home(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Every test's cache (the default model, TensorRT engines) in its own folder."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    return tmp_path / "cache"


@pytest.fixture(scope="module")
def onnx_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The default weights exported the way the node's default does (default_model)."""
    return default_model(DEFAULT_WEIGHTS, tmp_path_factory.mktemp("onnx"))


@pytest.fixture(scope="module")
def onnx_seg(onnx_path: Path) -> OnnxSegmenter:
    return OnnxSegmenter.load(onnx_path, providers=[CPU])


@pytest.fixture(scope="module")
def torch_seg() -> Segmenter:
    return Segmenter.load()


@pytest.fixture(scope="module")
def rendered() -> list[tuple[np.ndarray, np.ndarray]]:
    """(left image, true water mask) of the example lake, near the shore and along edges."""
    return list(render_dataset(n=N_FRAMES, seed=7))


@pytest.fixture(scope="module")
def frames(rendered) -> list[np.ndarray]:
    return [left for left, _ in rendered]


# ----------------------------------------------------------------------------- providers


def test_providers_are_preferred_tensorrt_cuda_cpu_among_those_available() -> None:
    assert choose_providers(["CPUExecutionProvider"]) == [CPU]
    assert choose_providers(["AzureExecutionProvider", "CPUExecutionProvider"]) == [CPU]
    everything = [CPU, "AzureExecutionProvider", CUDA, "OpenVINOExecutionProvider", TENSORRT]
    assert choose_providers(everything) == [TENSORRT, CUDA, CPU]
    assert choose_providers([CUDA, CPU]) == [CUDA, CPU]
    assert choose_providers([CPU, TENSORRT]) == [TENSORRT, CPU]
    assert choose_providers(["ROCMExecutionProvider"]) == []
    assert choose_providers([]) == []


def test_tensorrt_runs_in_fp16_with_its_engines_cached(_cache_home: Path, tmp_path) -> None:
    trt, cuda, cpu = provider_options([TENSORRT, CUDA, CPU])
    assert cuda == {} and cpu == {}
    assert trt["trt_fp16_enable"] is True and trt["trt_engine_cache_enable"] is True
    assert Path(trt["trt_engine_cache_path"]) == _cache_home / "asv-nav" / "trt"
    (only,) = provider_options([TENSORRT], tmp_path / "engines")
    assert only["trt_engine_cache_path"] == only["trt_timing_cache_path"]
    assert Path(only["trt_engine_cache_path"]) == tmp_path / "engines"
    assert provider_options([CPU]) == [{}]


def test_the_session_is_what_the_backend_says(onnx_seg: OnnxSegmenter, onnx_path) -> None:
    assert onnx_seg.providers == [CPU] and onnx_seg.path == onnx_path
    assert onnx_seg.input_size == (320, 180) and onnx_seg.output_size == (640, 360)
    so = onnx_seg.session.get_session_options()
    assert so.intra_op_num_threads == 2  # as torch's THREADS
    assert so.graph_optimization_level == ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    auto = OnnxSegmenter.load(onnx_path)  # what this machine's onnxruntime offers
    assert auto.providers == choose_providers(ort.get_available_providers())


# ------------------------------------------------------------------------------- refusals


def _graph(
    path: Path, inp=("rgb", [1, 3, 180, 320]), out=("water_prob", [1, 1, 180, 320]), dtype=1
):
    """A tiny valid ONNX graph: the mean over channels of ``inp`` (TensorProto ``dtype``)."""
    from onnx import TensorProto, helper

    (iname, ishape), (oname, oshape) = inp, out
    node = helper.make_node("ReduceMean", [iname], [oname], axes=[1], keepdims=1)
    g = helper.make_graph(
        [node],
        "g",
        [helper.make_tensor_value_info(iname, dtype, ishape)],
        [helper.make_tensor_value_info(oname, TensorProto.FLOAT if dtype == 1 else dtype, oshape)],
    )
    model = helper.make_model(g, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.save(model, str(path))
    return path


@pytest.mark.parametrize(
    "kwargs, what",
    [
        (dict(inp=("image", [1, 3, 180, 320]), out=("water_prob", [1, 1, 180, 320])), "input"),
        (dict(inp=("rgb", [1, 3, 360, 640]), out=("water_prob", [1, 1, 360, 640])), "input"),
        (dict(inp=("rgb", ["n", 3, 180, 320]), out=("water_prob", ["n", 1, 180, 320])), "input"),
        (dict(dtype=11), "input"),  # double, not float
        (dict(), "output"),  # water_prob at the input's size, not 640 x 360
        (dict(out=("prob", [1, 1, 180, 320])), "output"),
    ],
)
def test_a_graph_of_another_interface_is_refused_naming_the_file(tmp_path, kwargs, what) -> None:
    p = _graph(tmp_path / "other.onnx", **kwargs)
    assert ort.InferenceSession(str(p), providers=[CPU])  # it is a loadable ONNX model
    with pytest.raises(OnnxModelError, match=rf"other\.onnx: {what}s") as e:
        OnnxSegmenter.load(p, providers=[CPU])
    assert isinstance(e.value, WeightsError)


def test_a_missing_file_or_a_non_onnx_file_is_refused_naming_it(tmp_path) -> None:
    with pytest.raises(OnnxModelError, match=r"absent\.onnx not found"):
        OnnxSegmenter.load(tmp_path / "absent.onnx", providers=[CPU])
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"not a protobuf at all \x00\xff" * 10)
    with pytest.raises(OnnxModelError, match=r"junk\.onnx does not load"):
        OnnxSegmenter.load(junk, providers=[CPU])
    with pytest.raises(OnnxModelError, match=r"ewasr-heron\.pt does not load"):
        OnnxSegmenter.load(DEFAULT_WEIGHTS, providers=[CPU])  # torch weights, not ONNX
    with pytest.raises(OnnxModelError, match="no usable onnxruntime execution provider"):
        OnnxSegmenter.load(junk, providers=[])


def test_images_are_checked_as_the_torch_backend_checks_them(onnx_seg, frames) -> None:
    with pytest.raises(ValueError, match="uint8"):
        onnx_seg.predict(frames[0].astype(np.float32))
    with pytest.raises(ValueError, match="BGR"):
        onnx_seg.predict(frames[0][..., 0])


# --------------------------------------------------------------------------------- parity


def test_onnx_matches_torch_on_rendered_frames(onnx_seg, torch_seg, rendered, frames) -> None:
    water = np.mean([mask.mean() for _, mask in rendered])
    assert 0.2 < water < 0.8  # both classes are in the frames: the IoU is not trivially 1
    res = parity(torch_seg, onnx_seg, frames)
    assert res["n"] == N_FRAMES >= 8
    assert res["iou_pooled"] >= 0.999 and res["max_abs"] < 1e-3, res
    assert res["ok"] and res["tolerance"] == {"iou_pooled_min": 0.999, "max_abs_below": 1e-3}
    p = onnx_seg.predict_prob(frames[0])
    assert p.dtype == np.float32 and p.shape == (360, 640) and 0 <= p.min() <= p.max() <= 1
    assert onnx_seg.predict(frames[0]).dtype == bool


def test_images_of_another_size_are_resized_like_torch(onnx_seg, torch_seg, frames) -> None:
    big = np.repeat(np.repeat(frames[1], 2, axis=0), 2, axis=1)  # 1280 x 720
    p_onnx, p_torch = onnx_seg.predict_prob(big), torch_seg.predict_prob(big)
    assert p_onnx.shape == (720, 1280)
    assert np.abs(p_onnx - p_torch).max() < 1e-3


class _Fixed:
    def __init__(self, prob: np.ndarray) -> None:
        self.prob = prob

    def predict_prob(self, bgr: np.ndarray) -> np.ndarray:
        return self.prob


def test_parity_measures_a_disagreement() -> None:
    ref = np.zeros((10, 10), np.float32)
    ref[:, :5] = 0.9  # 50 water pixels
    cand = ref.copy()
    cand[0, 5] = 0.7  # one pixel more: IoU 50 / 51
    cand[1, 1] = 0.8999  # a tiny change inside the tolerance
    img = np.zeros((10, 10, 3), np.uint8)
    res = parity(_Fixed(ref), _Fixed(cand), [img, img])
    assert res["n"] == 2 and res["pixels_differ"] == 2
    assert res["iou_pooled"] == pytest.approx(100 / 102, abs=1e-6)
    assert res["max_abs"] == pytest.approx(0.7, abs=1e-6) and not res["ok"]
    same = parity(_Fixed(ref), _Fixed(ref), [img])
    assert same["iou_pooled"] == 1.0 and same["max_abs"] == 0.0 and same["ok"]
    with pytest.raises(ValueError, match="no frames"):
        parity(_Fixed(ref), _Fixed(ref), [])


def test_asv_perception_parity_reports_and_fails_outside_the_tolerance(
    tmp_path, onnx_path, capsys
) -> None:
    from offline.perception.cli import main as perception

    data = write_heron(tmp_path / "heron", (1, 2, 3))
    argv = ["parity", "--images", str(data), "--onnx", str(onnx_path), "--cpu"]
    assert perception([*argv, "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["n"] == 3 and res["ok"] and res["iou_pooled"] >= 0.999
    assert res["providers"] == [CPU] and res["onnx"] == str(onnx_path)
    other = tmp_path / "other.pt"  # torch weights the export is not of
    model = load_weights(DEFAULT_WEIGHTS)
    with torch.no_grad():
        model.head.bias += 2.0
    save_weights(model, other)
    assert perception([*argv, "--weights", str(other), "--from", "2", "--to", "3"]) == 1
    text = capsys.readouterr().out
    assert text.startswith("2 frames on CPUExecutionProvider") and "OUTSIDE" in text
    assert perception(["parity", "--images", str(data), "--onnx", str(tmp_path / "no.onnx")]) == 2
    assert "no.onnx not found" in capsys.readouterr().err


# ------------------------------------------------------------------------------ the node

HERON = vehicle.load("heron-sim")
SHORE_X = 10.0
CENTRE = slice(220, 420)


@pytest.fixture
def node_rig(memory_bus: Bus, onnx_path: Path) -> Iterator[tuple]:
    cfg = PerceptionConfig(
        vehicle_description="heron-sim", backend="onnx", model_path=str(onnx_path)
    )
    node_bus = HandledBus(memory_bus)
    node = PerceptionNode(node_bus, cfg)  # type: ignore[arg-type] - loads the model itself
    out: list[Waterline] = []
    sub = memory_bus.subscribe(Waterline.TOPIC, out.append, latest_only=False)
    yield node, node_bus, out
    sub.close()
    node.stop()


def test_the_node_with_the_onnx_backend_publishes_the_shore(memory_bus, node_rig) -> None:
    node, node_bus, out = node_rig
    cam = StereoCamera(wall_world(SHORE_X), camera=HERON.camera)
    f = cam.render(0.0, 0.0, 0.0)
    for topic, msg in (
        ("camera/left", CameraImage(jpeg=cam.encode(f.left), **cam.cfg.intrinsics(), stamp=20.0)),
        (DepthImage.TOPIC, DepthImage(depth=f.depth.astype(np.float16), stamp=20.0)),
    ):
        n = node_bus.handled[topic]
        memory_bus.publish(topic, msg)
        wait_for(lambda n=n, topic=topic: node_bus.handled[topic] > n)
    assert node.step(20.1) is not None
    wait_for(lambda: len(out) == 1)
    wl = out[0]
    assert wl.stamp == 20.0 and wl.points.shape == (640, 3)
    hit = wl.state[CENTRE] == HIT
    assert hit.mean() > 0.5, f"only {hit.mean():.0%} central columns hit"
    assert abs(float(np.median(wl.points[CENTRE][hit, 0])) - SHORE_X) < 1.0
    h = node.health()
    providers = ", ".join(choose_providers(ort.get_available_providers()))
    assert h.status == "ok" and h.message == f"onnx on {providers}"
    assert h.counters["backend_onnx"] == 1 and "backend_torch" not in h.counters


def test_the_backend_is_checked_at_config_load_and_the_model_at_start(memory_bus, tmp_path):
    with pytest.raises(ConfigError, match=r"backend must be one of 'torch', 'onnx', got 'trt'"):
        PerceptionConfig(vehicle_description="heron-sim", backend="trt")
    p = tmp_path / "p.toml"
    p.write_text('vehicle_description = "heron-sim"\nbackend = "tensorflow"\n')
    with pytest.raises(ConfigError, match="tensorflow"):
        load(PerceptionConfig, p, {})
    assert main(["--config", str(p)]) == 2
    assert load(PerceptionConfig, p, {"backend": "onnx"}).backend == "onnx"  # what --backend does
    with pytest.raises(SystemExit) as e:
        main(["--backend", "tflite"])
    assert e.value.code == 2
    missing = tmp_path / "nope.onnx"
    cfg = PerceptionConfig(vehicle_description="heron-sim", backend="onnx", model_path=str(missing))
    with pytest.raises(ConfigError, match=r"onnx backend.*nope\.onnx not found"):
        PerceptionNode(memory_bus, cfg)


# ------------------------------------------------------------------- the default model


@pytest.fixture
def export_calls(monkeypatch: pytest.MonkeyPatch) -> list[Path]:
    """Every export default_model does (the real one, counted)."""
    calls: list[Path] = []
    real = onnx_backend.export_onnx

    def counted(weights: Path, out: Path, *a, **kw) -> Path:  # noqa: ANN002, ANN003
        calls.append(Path(out))
        return real(weights, out, *a, **kw)

    monkeypatch.setattr(onnx_backend, "export_onnx", counted)
    return calls


def test_the_default_model_is_exported_once_and_again_when_the_weights_change(
    tmp_path, _cache_home: Path, export_calls: list[Path], frames
) -> None:
    w = tmp_path / "w" / "ewasr-heron.pt"
    w.parent.mkdir()
    shutil.copy(DEFAULT_WEIGHTS, w)
    sha = hashlib.sha256(w.read_bytes()).hexdigest()[:16]
    want = _cache_home / "asv-nav" / "onnx" / f"ewasr-heron-{sha}.onnx"

    first = OnnxSegmenter.load(providers=[CPU], weights=w)
    assert first.path == want and export_calls == [want]
    st = want.stat()
    second = OnnxSegmenter.load(providers=[CPU], weights=w)
    assert second.path == want and export_calls == [want]  # reused, not exported again
    assert (want.stat().st_mtime_ns, want.stat().st_ino) == (st.st_mtime_ns, st.st_ino)

    model = load_weights(w)
    with torch.no_grad():
        model.head.bias += 2.0  # other weights: more water everywhere
    save_weights(model, w)
    sha2 = hashlib.sha256(w.read_bytes()).hexdigest()[:16]
    assert sha2 != sha
    third = OnnxSegmenter.load(providers=[CPU], weights=w)
    new = want.with_name(f"ewasr-heron-{sha2}.onnx")
    assert third.path == new and export_calls == [want, new] and want.exists()
    # The new export is of the new weights: it matches them, not the old ones.
    assert (
        np.abs(third.predict_prob(frames[0]) - Segmenter.load(w).predict_prob(frames[0])).max()
        < 1e-3
    )
    assert np.abs(third.predict_prob(frames[0]) - first.predict_prob(frames[0])).max() > 0.1


def test_a_damaged_cached_export_is_exported_again(tmp_path, export_calls) -> None:
    cache = tmp_path / "c"
    p = default_model(DEFAULT_WEIGHTS, cache)
    p.write_bytes(b"truncated")
    seg = OnnxSegmenter.load(providers=[CPU], cache=cache)
    assert seg.path == p and export_calls == [p, p]
    assert p.stat().st_size > 1_000_000


def test_missing_weights_are_refused_before_any_export(tmp_path, export_calls) -> None:
    with pytest.raises(WeightsError, match=r"gone\.pt not found"):
        OnnxSegmenter.load(providers=[CPU], weights=tmp_path / "gone.pt")
    assert export_calls == []
