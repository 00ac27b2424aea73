"""``asv replay``: the pure schedule (what goes out when, with which stamp, what is left
out) and the shell on a memory bus with a clock the test controls (a fake whose
``wait_until`` jumps to the due time and records it: no sleeps), plus ``main`` on a real
router for the flags, the exit codes and the one-line refusals."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path

import msgpack
import numpy as np
import pytest

from common.bus import Bus, BusConfig
from common.messages import CameraImage, Health, Odom, SimTruth, SonarObstacles, Thrust
from services.recorder import replay
from services.recorder.mcapfile import McapLog
from services.recorder.schedule import NS, Selection, is_meta, qos_of, schedule, shift_stamp

T_LOG = 1_800_000_000.0  # clock s of the recording's first message
REC_VEHICLE = "recboat"


def odom(stamp: float, x: float = 1.0) -> Odom:
    return Odom(
        lat=1, lon=2, x=x, y=3, yaw=0.5, v=0.4, omega=0.0, fix_ok=True, hdop=0.8, stamp=stamp
    )


def obstacles(stamp: float) -> SonarObstacles:
    pts = np.array([[8.0, -2.0], [8.5, -2.1]])
    return SonarObstacles(points=pts, clear_angles=np.array([0.1]), clear_range_m=20.0, stamp=stamp)


def frame(stamp: float) -> CameraImage:
    return CameraImage(
        jpeg=b"\xff\xd8" + bytes(range(256)) * 40, width=64, height=48, fx=50.0, fy=50.0,
        cx=32.0, cy=24.0, baseline_m=0.12, stamp=stamp,
    )  # fmt: skip


def health(stamp: float) -> Health:
    return Health(status="ok", message="", loop_hz=10.0, counters={}, latency_ms=1.0, stamp=stamp)


def without_stamp(payload: bytes) -> dict:
    d = msgpack.unpackb(payload)
    d.pop("stamp")
    return d


class FakeClock:
    """A replay clock the test owns: ``wait_until`` records the due time and jumps to it;
    ``stop_after`` makes the n-th wait say stop."""

    def __init__(self, t: float, stop_after: int | None = None) -> None:
        self.t = t
        self.waits: list[float] = []
        self.stop_after = stop_after

    def now(self) -> float:
        return self.t

    def wait_until(self, t: float) -> bool:
        if self.stop_after is not None and len(self.waits) >= self.stop_after:
            return False
        self.waits.append(t)
        self.t = max(self.t, t)
        return True


class Collector:
    """Every raw sample of a bus under ``asv/<vehicle>/**``, in arrival order."""

    def __init__(self, bus: Bus) -> None:
        self.samples: list[tuple[str, bytes]] = []
        self._cv = threading.Condition()
        bus.subscribe_raw("**", self._on)

    def _on(self, topic: str, payload: bytes) -> None:
        with self._cv:
            self.samples.append((topic, payload))
            self._cv.notify_all()

    def wait(self, n: int, timeout: float = 10.0) -> list[tuple[str, bytes]]:
        with self._cv:
            assert self._cv.wait_for(lambda: len(self.samples) >= n, timeout), (
                f"{len(self.samples)} of {n} samples after {timeout} s: {self.samples}"
            )
            return list(self.samples)


# (offset s of log time, suffix, payload): what the fixture file holds, in log-time order.
def fixture_messages() -> list[tuple[float, str, bytes]]:
    raw_unknown = b"\x01\x02 not msgpack \xff"
    return [
        (0.0, "nav/odom", odom(T_LOG - 0.01).encode()),
        (0.0, "health/mapper", health(T_LOG).encode()),
        (0.1, "sonar/obstacles", obstacles(T_LOG + 0.08).encode()),
        (
            0.1,
            "sim/truth",
            SimTruth(
                x=1, y=2, yaw=0, v=0, collisions=0, in_contact=False, stamp=T_LOG + 0.1
            ).encode(),
        ),  # fmt: skip
        (0.2, "camera/left/meta", msgpack.packb({"v": 1, "stamp": T_LOG + 0.2, "bytes": 9})),
        (0.3, "control/thrust", Thrust(left=0.5, right=0.5, stamp=T_LOG + 0.3).encode()),
        (0.4, "custom/thing", raw_unknown),
        (0.5, "camera/left", frame(T_LOG + 0.45).encode()),
        (1.0, "nav/odom", odom(T_LOG + 0.99, x=2.0).encode()),
        (2.0, "nav/odom", odom(T_LOG + 1.99, x=3.0).encode()),
    ]


@pytest.fixture
def log_file(tmp_path: Path) -> Path:
    with McapLog(tmp_path / "recboat-test.mcap", REC_VEHICLE) as w:
        for dt, suffix, payload in fixture_messages():
            w.write(f"asv/{REC_VEHICLE}/{suffix}", payload, round((T_LOG + dt) * NS))
    return w.path


@pytest.fixture
def bus_pair(vehicle: str) -> Iterator[tuple[Bus, Collector]]:
    bus = Bus.memory(vehicle)
    try:
        yield bus, Collector(bus)
    finally:
        bus.close()


# -- the pure part ----------------------------------------------------------------------
def test_shift_stamp_moves_only_the_stamp_of_a_known_message() -> None:
    for suffix, msg in (("nav/odom", odom(T_LOG)), ("camera/left", frame(T_LOG))):
        payload = msg.encode()
        out = shift_stamp(suffix, payload, 12.5)
        got = type(msg).decode(out)
        assert got.stamp == pytest.approx(T_LOG + 12.5, abs=1e-6)
        got.stamp = msg.stamp
        assert got == msg
        # Everything but the stamp is what was recorded, in the recorded order.
        assert without_stamp(out) == without_stamp(payload)
        assert list(msgpack.unpackb(out)) == list(msgpack.unpackb(payload))
        assert len(out) == len(payload)  # a float64 for a float64


def test_shift_stamp_passes_anything_else_on_byte_identical() -> None:
    garbage = b"\x01\x02 not msgpack \xff"
    wrong_version = msgpack.packb({**msgpack.unpackb(odom(T_LOG).encode()), "v": 99})
    extra_key = msgpack.packb({**msgpack.unpackb(odom(T_LOG).encode()), "new": 1})
    assert shift_stamp("custom/thing", odom(T_LOG).encode(), 5.0) == odom(T_LOG).encode()
    for payload in (garbage, wrong_version, extra_key, b""):
        assert shift_stamp("nav/odom", payload, 5.0) == payload
    assert shift_stamp("nav/odom", odom(T_LOG).encode(), 0.0) == odom(T_LOG).encode()


def test_selection_leaves_out_meta_health_sim_and_thrust_unless_asked() -> None:
    default = Selection()
    keep = ["nav/odom", "sonar/obstacles", "camera/left", "perception/waterline", "map/occupancy"]
    drop = ["camera/left/meta", "camera/depth/meta", "health/mapper", "sim/truth", "sim/fault",
            "control/thrust"]  # fmt: skip
    assert all(default.keeps(k) for k in keep)
    assert not any(default.keeps(k) for k in drop)
    assert is_meta("camera/right/meta") and not is_meta("camera/right")
    every = Selection(with_health=True, with_sim=True, with_thrust=True)
    assert all(every.keeps(k) for k in keep + drop if not is_meta(k))
    assert not every.keeps("camera/left/meta")  # never: no frame behind it
    # --topics narrows; a pattern naming a left-out group asks for it.
    sel = Selection(topics=("nav/odom", "sonar/*", "health/**"))
    assert sel.keeps("nav/odom") and sel.keeps("sonar/scan") and sel.keeps("health/sonar")
    assert not sel.keeps("camera/left") and not sel.keeps("sim/truth")
    assert sel.keys() == ["asv/*/nav/odom", "asv/*/sonar/*", "asv/*/health/**"]
    assert Selection().keys() is None
    assert Selection(topics=("control/thrust",)).keeps("control/thrust")


def test_selection_window_is_seconds_from_the_log_start() -> None:
    start = round(T_LOG * NS)
    assert Selection(start_s=1.5, end_s=2.0).window_ns(start) == (start + 1_500_000_000,
                                                                   start + 2 * NS)  # fmt: skip
    assert Selection().window_ns(start) == (None, None)
    for bad in ({"start_s": -1.0}, {"end_s": float("nan")}, {"start_s": 2.0, "end_s": 1.0}):
        with pytest.raises(ValueError):
            Selection(**bad)


def test_schedule_keeps_the_spacing_scaled_and_shifts_stamps_to_the_start() -> None:
    class R:
        def __init__(self, dt: float, suffix: str, payload: bytes) -> None:
            self.suffix, self.payload = suffix, payload
            self.log_time_ns = round((T_LOG + dt) * NS)

    recs = [R(dt, s, p) for dt, s, p in fixture_messages()]
    t0 = 5000.0
    items = list(schedule(recs, t0, scale=2.0))
    assert [it.suffix for it in items] == ["nav/odom", "sonar/obstacles", "custom/thing",
                                           "camera/left", "nav/odom", "nav/odom"]  # fmt: skip
    assert [it.delay_s for it in items] == pytest.approx([0.0, 0.05, 0.2, 0.25, 0.5, 1.0])
    assert [it.at_s - t0 for it in items] == pytest.approx([it.delay_s for it in items])
    assert [it.log_s for it in items] == pytest.approx([0.0, 0.1, 0.4, 0.5, 1.0, 2.0])
    shift = t0 - T_LOG
    assert all(it.shift_s == pytest.approx(shift) for it in items)
    # Each stamp keeps its offset from its log time: replayed as old as it was recorded.
    first = Odom.decode(items[0].payload)
    assert first.stamp == pytest.approx(t0 - 0.01, abs=1e-6)
    assert SonarObstacles.decode(items[1].payload).stamp == pytest.approx(t0 + 0.08, abs=1e-6)
    assert [it.qos for it in items[:4]] == ["reliable", "reliable", "reliable", "sensor"]
    assert qos_of("custom/thing") == "reliable" and qos_of("control/thrust") == "realtime"
    with pytest.raises(ValueError, match="scale"):
        list(schedule(recs, t0, scale=0.0))


def test_the_origin_is_the_first_kept_record() -> None:
    class R:
        def __init__(self, dt: float, suffix: str) -> None:
            self.suffix, self.payload = suffix, odom(T_LOG + dt).encode()
            self.log_time_ns = round((T_LOG + dt) * NS)

    recs = [R(0.0, "health/x"), R(3.0, "nav/odom"), R(4.0, "nav/odom")]
    items = list(schedule(recs, 100.0, selection=Selection()))
    assert [it.delay_s for it in items] == pytest.approx([0.0, 1.0])
    assert Odom.decode(items[0].payload).stamp == pytest.approx(100.0, abs=1e-6)


# -- the shell on a memory bus, the test's clock -------------------------------------------
def test_replay_file_publishes_on_time_onto_the_replaying_vehicle(
    log_file: Path, bus_pair: tuple[Bus, Collector]
) -> None:
    bus, got = bus_pair
    clk = FakeClock(t=7000.0)
    res = replay.replay_file(log_file, bus.publish_raw, Selection(), scale=1.0, rclock=clk)
    want = [(s, p) for _dt, s, p in fixture_messages() if Selection().keeps(s)]
    samples = got.wait(len(want))
    assert res.published == len(want) and not res.stopped
    assert [s for s, _ in samples] == [s for s, _ in want]  # under this bus's vehicle
    assert bus.vehicle != REC_VEHICLE
    offsets = [dt for dt, s, _ in fixture_messages() if Selection().keeps(s)]
    assert clk.waits == pytest.approx([7000.0 + dt for dt in offsets])
    assert res.shift_s == pytest.approx(7000.0 - T_LOG)
    by_key = dict(samples)
    assert by_key["custom/thing"] == dict(want)["custom/thing"]  # unknown: byte-identical
    cam = CameraImage.decode(by_key["camera/left"])
    assert cam.stamp == pytest.approx(7000.0 + 0.45, abs=1e-6)
    assert cam.jpeg == frame(0).jpeg
    odoms = [Odom.decode(p) for s, p in samples if s == "nav/odom"]
    assert [o.x for o in odoms] == [1.0, 2.0, 3.0]
    assert [o.stamp - 7000.0 for o in odoms] == pytest.approx([-0.01, 0.99, 1.99], abs=1e-6)
    assert res.per_topic["nav/odom"] == 3 and res.log_s == pytest.approx(2.0)


def test_topics_window_and_scale(log_file: Path, bus_pair: tuple[Bus, Collector]) -> None:
    bus, got = bus_pair
    clk = FakeClock(t=100.0)
    sel = Selection(topics=("nav/*", "health/*"), start_s=0.5, end_s=2.0)
    res = replay.replay_file(log_file, bus.publish_raw, sel, scale=4.0, rclock=clk)
    samples = got.wait(1)
    assert [s for s, _ in samples] == ["nav/odom"]  # the odometry at 1.0 (2.0 is the end)
    assert res.published == 1
    assert clk.waits == pytest.approx([100.0])  # the origin is the first kept record
    assert Odom.decode(samples[0][1]).stamp == pytest.approx(100.0 - 0.01, abs=1e-6)


def test_a_stop_ends_the_replay_between_messages(
    log_file: Path, bus_pair: tuple[Bus, Collector]
) -> None:
    bus, got = bus_pair
    res = replay.replay_file(log_file, bus.publish_raw, rclock=FakeClock(0.0, stop_after=2))
    assert got.wait(2) and res.published == 2 and res.stopped


def test_play_reports_progress_on_the_replay_clock() -> None:
    from services.recorder.schedule import Scheduled

    items = [Scheduled(float(i), 10.0 + i, float(i), "nav/odom", b"x", "reliable", 0.0)
             for i in range(12)]  # fmt: skip
    sent: list[str] = []
    lines: list[int] = []
    res = replay.play(items, lambda s, p, q: sent.append(s), FakeClock(10.0),
                      lambda r: lines.append(r.published), progress_s=5.0)  # fmt: skip
    assert res.published == 12 and len(sent) == 12
    assert lines == [6, 11]  # at clock 15 and 20
    assert "replayed 12 messages" in replay.summary(res, "x.mcap")


# -- main: flags, files, exit codes ------------------------------------------------------
def one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize(
    ("flags", "needle"),
    [
        (["--scale", "0"], "--scale"),
        (["--scale", "nan"], "--scale"),
        (["--start", "-1"], "--start"),
        (["--start", "3", "--end", "2"], "--end"),
        (["--topics", "nav//odom"], "empty segment"),
        (["--bogus"], "unrecognized arguments"),
        (["--progress", "0"], "--progress"),
    ],
)
def test_bad_flags_are_refused_in_one_line(
    log_file: Path, flags: list[str], needle: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert replay.main([str(log_file), *flags]) == 2
    line = one_line(capsys.readouterr().err)
    assert line.startswith("asv replay: ") and needle in line, line


def test_no_arguments_print_the_usage(capsys: pytest.CaptureFixture[str]) -> None:
    assert replay.main([]) == 2
    assert one_line(capsys.readouterr().err).startswith("usage: asv replay FILE.mcap")


def test_a_bad_file_is_refused_with_the_format_error(
    tmp_path: Path, log_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    nobody = ["--connect", "tcp/127.0.0.1:9", "--wait", "0"]  # never reached
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"this is not an mcap file at all")
    assert replay.main([str(junk), *nobody]) == 2
    assert "bad magic at byte 0" in one_line(capsys.readouterr().err)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(log_file.read_bytes()[:-40])
    assert replay.main([str(cut), *nobody]) == 2
    assert "byte" in one_line(capsys.readouterr().err)
    assert replay.main([str(tmp_path / "none.mcap"), *nobody]) == 2
    assert "no such file" in one_line(capsys.readouterr().err)


def test_main_replays_onto_a_real_router(
    log_file: Path, router: str, vehicle: str, capsys: pytest.CaptureFixture[str]
) -> None:
    bus = Bus(BusConfig(mode="client", connect=[router], vehicle=vehicle))
    try:
        assert bus.wait_connected(10.0)
        got = Collector(bus)
        assert bus.wait_matching("nav/odom", 10.0)  # the collector is declared on the router
        rc = replay.main([str(log_file), "--scale", "20", "--connect", router,
                          "--vehicle", vehicle, "--topics", "nav/odom", "camera/**"])  # fmt: skip
        assert rc == 0
        samples = got.wait(4)
    finally:
        bus.close()
    assert [s for s, _ in samples] == ["nav/odom", "camera/left", "nav/odom", "nav/odom"]
    err = capsys.readouterr().err
    assert "left out: <key>/meta, health/**, sim/**, control/thrust" in err
    assert "replayed 4 messages" in err


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_ctrl_c_or_sigterm_stops_the_replay_cleanly(
    tmp_path: Path, router: str, vehicle: str, sig: str
) -> None:
    import signal
    import subprocess
    import sys

    from support.helpers import ROOT, child_env

    path = tmp_path / "long.mcap"
    with McapLog(path, REC_VEHICLE) as w:  # 60 s of odometry at 10 Hz
        for i in range(600):
            t = T_LOG + 0.1 * i
            w.write(f"asv/{REC_VEHICLE}/nav/odom", odom(t).encode(), round(t * NS))
    cmd = [sys.executable, "-m", "services.recorder.replay", str(path), "--connect", router,
           "--vehicle", vehicle, "--progress", "0.3"]  # fmt: skip
    p = subprocess.Popen(cmd, cwd=ROOT, env=child_env(), stderr=subprocess.PIPE, text=True)
    try:
        assert p.stderr is not None
        lines = []
        for line in p.stderr:  # the first progress line: it is replaying
            lines.append(line)
            if "s of the log" in line:
                break
        assert lines and "s of the log" in lines[-1], lines
        p.send_signal(getattr(signal, sig))
        rest = p.stderr.read()
        assert p.wait(timeout=10) == 130, rest
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert "Traceback" not in rest and "stopped after" in rest, rest
