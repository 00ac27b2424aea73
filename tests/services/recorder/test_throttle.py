"""services.recorder.throttle: which camera frames keep their pixels."""

from __future__ import annotations

import numpy as np
import pytest

from services.recorder.throttle import Throttle


def kept(th: Throttle, key: str, times: np.ndarray) -> list[float]:
    return [float(t) for t in times if th.decide(key, float(t)) == "full"]


def test_a_5hz_camera_at_1hz_keeps_one_frame_per_second() -> None:
    th = Throttle(image_hz=1.0)
    times = 100.0 + np.arange(0, 60, 0.2)  # 5 Hz for 60 s
    got = kept(th, "camera/left", times)
    assert len(got) == 60
    assert np.all(np.diff(got) >= 0.5)


def test_jitter_never_keeps_two_frames_within_half_a_period() -> None:
    rng = np.random.default_rng(1)
    times = np.sort(100.0 + np.arange(0, 30, 0.2) + rng.uniform(-0.05, 0.05, 150))
    th = Throttle(image_hz=2.0)
    got = kept(th, "camera/right", times)
    assert np.all(np.diff(got) >= 0.25)
    assert 55 <= len(got) <= 61  # 2 Hz over 30 s


def test_keys_are_independent_and_other_keys_always_full() -> None:
    th = Throttle(image_hz=1.0)
    assert th.decide("camera/left", 10.0) == "full"
    assert th.decide("camera/right", 10.0) == "full"
    assert th.decide("camera/left", 10.2) == "meta"
    assert all(th.decide("map/occupancy", 10.0 + i * 0.01) == "full" for i in range(50))
    assert th.decide("camera/left/meta", 10.3) == "full"  # not a frame key


def test_depth_default_is_metadata_only_and_its_rate_is_separate() -> None:
    th = Throttle()
    assert all(th.decide("camera/depth", 10.0 + i) == "meta" for i in range(10))
    th = Throttle(image_hz=0.0, depth_hz=0.5)
    assert th.decide("camera/left", 1.0) == "meta"
    assert kept(th, "camera/depth", np.arange(0, 10, 0.2)) == [0.0, 2.0, 4.0, 6.0, 8.0]


def test_a_clock_going_backwards_starts_afresh() -> None:
    th = Throttle(image_hz=1.0)
    assert th.decide("camera/left", 500.0) == "full"
    assert th.decide("camera/left", 500.5) == "meta"
    assert th.decide("camera/left", 3.0) == "full"  # simulator restarted
    assert th.decide("camera/left", 3.2) == "meta"


@pytest.mark.parametrize("bad", [-1.0, float("nan"), float("inf")])
def test_bad_rates_are_refused(bad: float) -> None:
    with pytest.raises(ValueError, match="image_hz"):
        Throttle(image_hz=bad)
    with pytest.raises(ValueError, match="depth_hz"):
        Throttle(depth_hz=bad)
