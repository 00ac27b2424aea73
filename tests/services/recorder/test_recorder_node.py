"""The recorder node on a memory bus: what is published ends in the file byte for byte,
camera frames throttled, files rotated and finished on stop; its declared wildcard input
and the ACL it gives; its flags."""

from __future__ import annotations

import errno
import threading
from collections.abc import Iterator
from pathlib import Path

import msgpack
import numpy as np
import pytest
from support.helpers import wait_for

from common.acl import access_control
from common.bus import Bus
from common.config import ConfigError, load
from common.messages import CameraImage, DepthImage, Health, OccupancyGrid, Odom
from common.service import UndeclaredKeyError, key_matches
from services.recorder import mcapfile as mf
from services.recorder.node import (
    RecorderConfig,
    RecorderNode,
    _argparser,
    _overrides,
    default_out_dir,
    main,
)


def odom(i: int) -> Odom:
    return Odom(
        lat=47.0, lon=8.0, x=float(i), y=0.0, yaw=0.0, v=1.0, omega=0.0, fix_ok=True, hdop=1.0,
        stamp=1000.0 + i,
    )  # fmt: skip


def frame(i: int) -> CameraImage:
    return CameraImage(
        jpeg=bytes([i % 256]) * 5000, width=64, height=48, fx=50.0, fy=50.0, cx=32.0, cy=24.0,
        baseline_m=0.12, stamp=1000.0 + i,
    )  # fmt: skip


def grid(i: int) -> OccupancyGrid:
    return OccupancyGrid(
        origin_x=0.0, origin_y=0.0, resolution=0.5, width=8, height=4,
        prob=np.full((4, 8), i % 256, np.uint8), stamp=1000.0 + i,
    )  # fmt: skip


class FakeClock:
    """Receive times: each call is ``step`` seconds after the previous one."""

    def __init__(self, t0: float = 100.0, step: float = 0.25) -> None:
        self.t, self.step = t0 - step, step
        self.lock = threading.Lock()

    def __call__(self) -> float:
        with self.lock:
            self.t += self.step
            return self.t


@pytest.fixture
def make(memory_bus: Bus, tmp_path: Path) -> Iterator:
    nodes: list[RecorderNode] = []

    def make(**kw: object) -> RecorderNode:
        cfg = RecorderConfig(out_dir=str(tmp_path / "logs"), **kw)  # type: ignore[arg-type]
        node = RecorderNode(memory_bus, cfg)
        nodes.append(node)
        return node

    yield make
    for n in nodes:
        n.stop()


def written(node: RecorderNode, n: int, timeout: float = 10.0) -> None:
    assert wait_for(lambda: node.counters["written"] >= n, timeout=timeout), (
        f"recorder wrote {node.counters['written']} of {n}: {dict(node.counters)}"
    )


def only_file(folder: Path) -> Path:
    files = sorted(folder.glob("*.mcap*"))
    assert len(files) == 1, files
    return files[0]


def test_messages_on_several_keys_end_in_the_file_unchanged(
    make, memory_bus: Bus, tmp_path: Path, vehicle: str
) -> None:
    node = make(topics=["nav/**", "map/*", "custom/**", "health/mapper"])
    node.start()
    sent: list[tuple[str, bytes]] = []
    health = Health(status="ok", message="", loop_hz=1.0, counters={}, latency_ms=0.0)
    for i in range(20):
        for topic, msg in (("nav/odom", odom(i)), ("map/occupancy", grid(i))):
            memory_bus.publish(topic, msg)
            sent.append((topic, msg.encode()))
        if i % 5 == 0:
            memory_bus.publish("health/mapper", health)
            sent.append(("health/mapper", health.encode()))
            memory_bus.publish_raw("custom/raw/key", b"\x00\x01raw")
            sent.append(("custom/raw/key", b"\x00\x01raw"))
    written(node, len(sent))
    assert node.health().status == "ok" and "recording to" in node.health().message
    node.stop()  # SIGTERM's path: footer, .part renamed
    path = only_file(tmp_path / "logs")
    assert path.name.endswith(".mcap") and path.name.startswith(f"{vehicle}-")
    fi = mf.info(path)
    assert fi.finished and fi.messages == len(sent)
    recs = list(mf.iter_records(path))
    for topic in ("nav/odom", "map/occupancy", "health/mapper", "custom/raw/key"):
        assert [r.payload for r in recs if r.suffix == topic] == [p for t, p in sent if t == topic]
    assert {r.key for r in recs} == {f"asv/{vehicle}/{t}" for t, _ in sent}
    assert fi.channels[f"asv/{vehicle}/custom/raw/key"].schema_name == ""
    assert node.counters["received"] == len(sent) and node.counters["dropped"] == 0
    assert node.counters["bytes"] == sum(len(p) for _, p in sent)
    assert node.finished == [path]


def test_everything_by_default_including_its_own_health(
    make, memory_bus: Bus, tmp_path: Path, vehicle: str
) -> None:
    node = make()
    node.start()
    memory_bus.publish("nav/odom", odom(0))
    assert wait_for(lambda: node.counters["written"] >= 2, timeout=5.0)  # odom + its health
    node.stop()
    suffixes = {r.suffix for r in mf.iter_records(only_file(tmp_path / "logs"))}
    assert {"nav/odom", "health/recorder"} <= suffixes


def test_camera_frames_are_throttled_with_meta_for_the_rest(
    make, memory_bus: Bus, tmp_path: Path, vehicle: str
) -> None:
    node = make(topics=["camera/*"], image_hz=1.0)
    node.now = FakeClock(100.0, 0.25)  # 4 Hz frames
    node.start()
    frames = [frame(i) for i in range(12)]
    for f in frames:
        memory_bus.publish("camera/left", f)
    depth = DepthImage(depth=np.full((6, 8), 2.0, np.float16), stamp=1000.0)
    memory_bus.publish("camera/depth", depth)
    written(node, 13)
    node.stop()
    recs = list(mf.iter_records(only_file(tmp_path / "logs")))
    full = [r for r in recs if r.suffix == "camera/left"]
    meta = [r for r in recs if r.suffix == "camera/left/meta"]
    assert [r.log_time_ns for r in full] == [100 * 10**9, 101 * 10**9, 102 * 10**9]
    assert [r.payload for r in full] == [frames[i].encode() for i in (0, 4, 8)]
    assert len(meta) == 9 and all(r.schema_name == "asv.FrameMeta" for r in meta)
    m = msgpack.unpackb(meta[0].payload)
    assert m["bytes"] == len(frames[1].encode()) and m["stamp"] == frames[1].stamp
    assert "jpeg" not in m and m["width"] == 64
    (dmeta,) = [r for r in recs if r.suffix.startswith("camera/depth")]
    assert dmeta.suffix == "camera/depth/meta"  # depth pixels off by default
    assert msgpack.unpackb(dmeta.payload)["shape"] == [6, 8]
    assert node.counters["throttled"] == 10 and node.counters["written"] == 13


def test_rotation_makes_self_contained_files(make, memory_bus: Bus, tmp_path: Path) -> None:
    node = make(topics=["nav/odom"], rotate_min=0.3 / 60)  # 0.3 s
    node.start()
    memory_bus.publish("nav/odom", odom(0))
    written(node, 1)
    assert wait_for(lambda: len(node.finished) == 1, timeout=5.0)  # rotated, none open
    memory_bus.publish("nav/odom", odom(1))
    written(node, 2)
    node.stop()
    assert len(node.finished) == 2
    files = sorted((tmp_path / "logs").glob("*"))
    assert files == sorted(node.finished) and all(p.suffix == ".mcap" for p in files)
    assert files[0].name.endswith("-000.mcap") and files[1].name.endswith("-001.mcap")
    for i, p in enumerate(files):
        fi = mf.info(p)
        assert fi.finished and fi.messages == 1
        assert fi.channels[f"asv/{node.bus.vehicle}/nav/odom"].schema_name == "asv.Odom"
        (r,) = mf.iter_records(p)
        assert r.payload == odom(i).encode() and r.sequence == 1


def test_a_full_queue_drops_and_counts(make, memory_bus: Bus) -> None:
    node = make(topics=["nav/odom"], max_queue=1)
    release = threading.Event()
    handle = node._handle

    def slow(*item: object) -> None:
        release.wait(10.0)
        handle(*item)  # type: ignore[arg-type]

    node._handle = slow  # type: ignore[method-assign]
    node.start()
    for i in range(6):
        memory_bus.publish("nav/odom", odom(i))
    assert wait_for(lambda: node.counters["received"] == 6, timeout=5.0)
    assert node.counters["dropped"] >= 4  # one in the writer, at most one queued
    release.set()
    assert wait_for(lambda: node.counters["written"] + node.counters["dropped"] == 6, 5.0)


def test_a_write_error_degrades_and_it_recovers(
    make, memory_bus: Bus, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    node = make(topics=["nav/odom"], retry_s=0.05)
    real_write = mf.McapLog.write
    full = threading.Event()
    full.set()

    def write(self: mf.McapLog, key: str, payload: bytes, t: int) -> None:
        if full.is_set() and self.messages >= 1:
            raise OSError(errno.ENOSPC, "No space left on device")
        real_write(self, key, payload, t)

    monkeypatch.setattr(mf.McapLog, "write", write)
    node.start()
    memory_bus.publish("nav/odom", odom(0))
    written(node, 1)
    first = node._log.part_path  # type: ignore[union-attr]
    node._log.flush()  # type: ignore[union-attr]
    memory_bus.publish("nav/odom", odom(1))
    assert wait_for(lambda: node.counters["write_errors"] >= 1, timeout=5.0)
    h = node.health()
    assert h.status == "degraded" and "disk full" in h.message and str(first) in h.message
    assert node.counters["lost"] >= 1
    (r,) = mf.iter_records(first)  # abandoned, but what was flushed is there
    assert r.payload == odom(0).encode()
    full.clear()
    n = node.counters["files"]
    assert wait_for(lambda: node.counters["files"] > n, timeout=5.0)  # retried, no message
    memory_bus.publish("nav/odom", odom(2))
    written(node, 2)
    assert node.health().status == "ok"
    node.stop()
    assert len(node.finished) == 1 and node.finished[0] != first.with_suffix("")


def test_an_unusable_folder_is_reported(make, memory_bus: Bus, tmp_path: Path) -> None:
    (tmp_path / "afile").write_text("x")
    node = RecorderNode(memory_bus, RecorderConfig(out_dir=str(tmp_path / "afile" / "sub")))
    try:
        node.start()
        memory_bus.publish("nav/odom", odom(0))
        assert wait_for(lambda: node.counters["lost"] >= 1, timeout=5.0)
        h = node.health()
        assert h.status == "degraded" and "write error on" in h.message and "afile" in h.message
    finally:
        node.stop()


# --- the declared wildcard input ---------------------------------------------------------------


def test_double_star_matches_any_number_of_segments() -> None:
    assert key_matches("**", "nav/odom") and key_matches("**", "a")
    assert key_matches("camera/**", "camera/left/meta") and key_matches("camera/**", "camera")
    assert key_matches("**/meta", "camera/left/meta") and not key_matches("**/meta", "nav/odom")
    assert key_matches("a/**/c", "a/b/x/c") and not key_matches("a/**/c", "a/b/x/d")
    assert key_matches("health/*", "health/x") and not key_matches("health/*", "health/x/y")


def test_its_one_input_is_everything_and_the_acl_allows_it(memory_bus: Bus) -> None:
    ports = RecorderNode.ports()
    assert set(ports["inputs"]) == {"**"} and set(ports["outputs"]) == {"health/recorder"}
    acl = access_control("heron", {"recorder": ports})
    rules = {r["id"]: r for r in acl["rules"]}
    sub = rules["recorder-inputs"]
    assert sub["key_exprs"] == ["asv/heron/**"] and sub["messages"] == ["declare_subscriber"]
    assert rules["recorder-outputs"]["key_exprs"] == ["asv/heron/health/recorder"]
    node = RecorderNode(memory_bus, RecorderConfig(out_dir="/nonexistent/never/opened"))
    try:
        assert node.wired["inputs"] == {"**"}
        with pytest.raises(UndeclaredKeyError):
            node.publish("nav/odom", odom(0))
    finally:
        node.stop()


# --- config and flags ---------------------------------------------------------------------------


def test_flags_map_onto_the_config(tmp_path: Path) -> None:
    args = _argparser("asv record").parse_args(
        ["-o", str(tmp_path), "--topics", "nav/**", "camera/*", "--rotate-min", "2.5"]
    )
    cfg = load(RecorderConfig, None, _overrides(args))
    assert (cfg.out_dir, cfg.topics, cfg.rotate_min) == (str(tmp_path), ["nav/**", "camera/*"], 2.5)
    assert load(RecorderConfig).topics == ["**"] and load(RecorderConfig).depth_hz == 0.0
    assert default_out_dir("heron").parts[-3:] == ("asv-nav", "logs", "heron")


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--bogus"], "unrecognized arguments: --bogus"),
        (["--topics", "a//b"], "'a//b' is not a key expression"),
        (["--topics", "/nav"], "'/nav' is not a key expression"),
        (["--rotate-min", "0"], "rotate_min must be a finite number > 0"),
        (["--image-hz", "-1"], "image_hz must be a finite number > 0"),
        (["--rotate-min", "x"], "invalid float value: 'x'"),
    ],
)
def test_bad_flags_one_line_exit_2(
    argv: list[str], needle: str, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    assert main(["-o", str(tmp_path / "never"), *argv], prog="asv record") == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and err[0].startswith("asv record: ") and needle in err[0], err
    assert not (tmp_path / "never").exists()


def test_out_dir_that_is_a_file_is_refused(tmp_path: Path) -> None:
    (tmp_path / "f").write_text("")
    with pytest.raises(ConfigError, match="not a folder"):
        RecorderConfig(out_dir=str(tmp_path / "f"))
