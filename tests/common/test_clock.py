"""Tests of common.clock: env parsing, scaled now/sleep/monotonic, Rate, refusal to start.

Expectations come from DESIGN "Frames, units, time" and the documented formula
``now = epoch + (wall - epoch) * scale``, not from running the code under test.
Timing tolerances are loose on purpose (CI: 2 loaded cores).
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from collections.abc import Iterator

import pytest
from helpers import ROOT, child_env

from common import clock
from common.clock import ClockConfig, ClockError, Rate, config_from_env


@pytest.fixture(autouse=True)
def restore_clock() -> Iterator[None]:
    """Every test leaves the process clock at plain Unix time."""
    clock.configure(ClockConfig())
    yield
    clock.configure(ClockConfig())


# --------------------------------------------------------------------------- config_from_env


def test_env_without_scale_is_plain_unix_time() -> None:
    cfg = config_from_env({})
    assert cfg.scale == 1.0


@pytest.mark.parametrize("raw", ["1", "1.0", " 1 ", "1e0"])
def test_scale_one_without_epoch_is_fine(raw: str) -> None:
    assert config_from_env({"ASV_TIME_SCALE": raw}).scale == 1.0


@pytest.mark.parametrize("epoch", [None, "", "   "])
def test_scale_without_epoch_refused_naming_epoch(epoch: str | None) -> None:
    env = {"ASV_TIME_SCALE": "4"}
    if epoch is not None:
        env["ASV_EPOCH"] = epoch
    with pytest.raises(ClockError, match="ASV_EPOCH"):
        config_from_env(env)


@pytest.mark.parametrize("raw", ["fast", "4x", "0", "0.0", "-2", "inf", "-inf", "nan"])
def test_bad_scale_refused(raw: str) -> None:
    # An epoch is given, so the refusal can only be about the scale itself.
    with pytest.raises(ClockError, match="ASV_TIME_SCALE"):
        config_from_env({"ASV_TIME_SCALE": raw, "ASV_EPOCH": "1700000000"})


@pytest.mark.parametrize("raw", ["yesterday", "nan", "inf", "-5"])
def test_bad_epoch_refused(raw: str) -> None:
    with pytest.raises(ClockError, match="ASV_EPOCH"):
        config_from_env({"ASV_TIME_SCALE": "4", "ASV_EPOCH": raw})


def test_scale_with_epoch_parsed() -> None:
    cfg = config_from_env({"ASV_TIME_SCALE": "4", "ASV_EPOCH": "1700000000.5"})
    assert cfg.scale == 4.0
    assert cfg.epoch == 1700000000.5


def test_configure_none_reads_process_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ASV_TIME_SCALE", "3")
    monkeypatch.setenv("ASV_EPOCH", "1700000000")
    cfg = clock.configure()
    assert (cfg.scale, cfg.epoch) == (3.0, 1700000000.0)
    assert clock.scale() == 3.0
    monkeypatch.delenv("ASV_EPOCH")
    with pytest.raises(ClockError, match="ASV_EPOCH"):
        clock.configure()


# --------------------------------------------------------------------------- now / monotonic


def test_now_at_scale_one_is_unix_time() -> None:
    clock.configure(ClockConfig(scale=1.0, epoch=time.time() - 1000.0))
    assert abs(clock.now() - time.time()) < 0.05


def test_now_follows_documented_formula(monkeypatch: pytest.MonkeyPatch) -> None:
    epoch, wall = 1_700_000_000.0, 1_700_000_100.0
    monkeypatch.setattr(clock.time, "time", lambda: wall)
    clock.configure(ClockConfig(scale=4.0, epoch=epoch))
    # 100 wall seconds after the epoch at 4x: 400 clock seconds after it.
    assert clock.now() == pytest.approx(epoch + 400.0, abs=1e-6)
    # At the epoch instant itself the clock equals wall time.
    monkeypatch.setattr(clock.time, "time", lambda: epoch)
    assert clock.now() == pytest.approx(epoch, abs=1e-6)


def test_two_configs_with_same_epoch_agree(monkeypatch: pytest.MonkeyPatch) -> None:
    epoch, wall = 1_700_000_000.0, 1_700_000_037.25
    monkeypatch.setattr(clock.time, "time", lambda: wall)
    clock.configure(ClockConfig(scale=4.0, epoch=epoch))
    a = clock.now()
    clock.configure(ClockConfig(scale=4.0, epoch=epoch))
    b = clock.now()
    assert a == b
    # A different epoch gives a different clock, so the agreement above is meaningful.
    clock.configure(ClockConfig(scale=4.0, epoch=epoch + 10.0))
    assert abs(clock.now() - a) > 1.0


def test_now_runs_scale_times_faster_than_wall() -> None:
    scale = 10.0
    clock.configure(ClockConfig(scale=scale, epoch=time.time() - 50.0))
    c0, w0 = clock.now(), time.time()
    time.sleep(0.2)
    c1, w1 = clock.now(), time.time()
    ratio = (c1 - c0) / (w1 - w0)
    assert ratio == pytest.approx(scale, rel=0.05)
    # 50 wall s after the epoch at 10x the clock is ~450 s ahead of wall time.
    assert c1 - w1 == pytest.approx(50.0 * (scale - 1.0), abs=5.0)


def test_monotonic_runs_scale_times_faster() -> None:
    clock.configure(ClockConfig(scale=5.0, epoch=time.time()))
    m0, w0 = clock.monotonic(), time.monotonic()
    time.sleep(0.15)
    m1, w1 = clock.monotonic(), time.monotonic()
    assert (m1 - m0) / (w1 - w0) == pytest.approx(5.0, rel=0.05)


def test_processes_with_same_env_share_one_clock() -> None:
    """Two processes started at different times with the same (scale, epoch) agree."""
    scale = 4.0
    env = child_env(ASV_TIME_SCALE="4", ASV_EPOCH=f"{time.time() - 20.0:.6f}")
    code = (
        "import json, time; from common import clock; "
        "w = time.time(); c = clock.now(); print(json.dumps([w, c]))"
    )
    samples = []
    for _ in range(2):
        out = subprocess.run(
            [sys.executable, "-c", code],
            env=env,
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=30,
            check=True,
        )
        samples.append(json.loads(out.stdout))
        time.sleep(0.05)
    (w1, c1), (w2, c2) = samples
    assert w2 > w1
    # Mapped to the same wall instant, the two clocks coincide.
    assert c1 + (w2 - w1) * scale == pytest.approx(c2, abs=0.01)


# --------------------------------------------------------------------------- sleep / to_wall


def test_sleep_scaled_takes_fraction_of_wall_time() -> None:
    clock.configure(ClockConfig(scale=10.0, epoch=time.time()))
    c0, t0 = clock.now(), time.monotonic()
    clock.sleep(1.0)
    wall, clk = time.monotonic() - t0, clock.now() - c0
    assert 0.095 <= wall < 0.5
    assert clk >= 0.95


@pytest.mark.parametrize("dt", [0.0, -1.0, -1e9])
def test_sleep_non_positive_returns_at_once(dt: float) -> None:
    t0 = time.monotonic()
    clock.sleep(dt)
    assert time.monotonic() - t0 < 0.05


def test_to_wall_and_scale() -> None:
    clock.configure(ClockConfig(scale=4.0, epoch=time.time()))
    assert clock.scale() == 4.0
    assert clock.to_wall(2.0) == pytest.approx(0.5)


# --------------------------------------------------------------------------- Rate


@pytest.mark.parametrize("hz", [0.0, -5.0, float("nan"), float("inf")])
def test_rate_refuses_bad_hz(hz: float) -> None:
    with pytest.raises(ValueError):
        Rate(hz)


def test_rate_keeps_requested_rate() -> None:
    hz, n = 40.0, 20
    r = Rate(hz)
    t0 = time.monotonic()
    for _ in range(n):
        r.sleep()
    elapsed = time.monotonic() - t0
    # Period boundaries are absolute, so n sleeps take about n periods.
    assert 0.9 * n / hz <= elapsed <= 2.0 * n / hz
    assert 0.6 * hz <= r.achieved_hz <= 1.4 * hz
    assert r.overruns <= 2


def test_rate_at_time_scale_is_in_clock_hz() -> None:
    scale, hz, n = 5.0, 10.0, 15  # 20 ms wall period
    clock.configure(ClockConfig(scale=scale, epoch=time.time()))
    r = Rate(hz)
    t0 = time.monotonic()
    for _ in range(n):
        r.sleep()
    elapsed = time.monotonic() - t0
    assert 0.9 * n / hz / scale <= elapsed <= 2.0 * n / hz / scale
    assert 0.6 * hz <= r.achieved_hz <= 1.4 * hz


def test_rate_counts_overruns_and_skips_missed_periods() -> None:
    hz, n, body = 20.0, 4, 0.12  # 50 ms period, 120 ms body: every iteration overruns
    r = Rate(hz)
    for _ in range(n):
        time.sleep(body)
        r.sleep()
        # No burst to catch up: the next boundary is at most one period away.
        assert -0.02 < r.remaining() <= r.period + 1e-9
    assert r.overruns == n
    # The loop really ran at ~1/body Hz, well under the requested rate.
    assert 0.5 / body <= r.achieved_hz <= 1.0 / (body * 0.9)
    assert r.achieved_hz < hz


def test_rate_sleep_uses_given_waiter(monkeypatch: pytest.MonkeyPatch) -> None:
    def no_sleep(_s: float) -> None:
        raise AssertionError("time.sleep used although a waiter was given")

    clock.configure(ClockConfig(scale=2.0, epoch=time.time()))
    r = Rate(10.0)  # 0.1 clock s = 0.05 wall s
    calls: list[float] = []
    monkeypatch.setattr(clock.time, "sleep", no_sleep)
    r.sleep(wait=calls.append)
    assert len(calls) == 1
    assert 0.0 < calls[0] <= 0.05 + 1e-9  # wall seconds, not clock seconds
    assert calls[0] > 0.02


def test_rate_sleep_with_event_wait_is_interruptible() -> None:
    r = Rate(0.1)  # 10 s period
    stop = threading.Event()
    stop.set()
    t0 = time.monotonic()
    r.sleep(wait=stop.wait)
    assert time.monotonic() - t0 < 0.5


def test_rate_waiter_not_called_on_overrun() -> None:
    r = Rate(50.0)
    time.sleep(0.05)
    calls: list[float] = []
    r.sleep(wait=calls.append)
    assert calls == []
    assert r.overruns == 1


# --------------------------------------------------------------------------- process start


def test_process_with_scale_but_no_epoch_refuses_to_start() -> None:
    env = child_env(ASV_TIME_SCALE="4", ASV_ZENOH_CONNECT="tcp/127.0.0.1:1")
    assert "ASV_EPOCH" not in env
    out = subprocess.run(
        [sys.executable, "-m", "common.cli", "status", "--once", "0.1"],
        env=env,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert out.returncode == 2, out.stderr
    assert "ASV_EPOCH" in out.stderr


def test_process_with_scale_and_epoch_gets_past_clock_check() -> None:
    """Contrast: with an epoch the same command fails later (no router), not on the clock."""
    env = child_env(
        ASV_TIME_SCALE="4", ASV_EPOCH=f"{time.time():.3f}", ASV_ZENOH_CONNECT="tcp/127.0.0.1:1"
    )
    out = subprocess.run(
        [sys.executable, "-m", "common.cli", "status", "--once", "0.1"],
        env=env,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert "given without ASV_EPOCH" not in out.stderr
    assert out.returncode != 2, out.stderr
