"""The successive-scan persistence filter (services/sonar/persistence.py) and
``process_ping`` / ``obstacles_message`` / dead reckoning (services/sonar/pipeline.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from support.sonar_synthetic import DR, RANGE, Ping, open_water, rock

from services.sonar.angles import grad_to_boat_rad
from services.sonar.detect import DetectConfig, detect
from services.sonar.motion import DeadReckoning
from services.sonar.persistence import PersistenceConfig, PersistenceFilter, cosine
from services.sonar.pipeline import obstacles_message, process_ping

MOUNT = (0.6, 0.0)
A = 22  # head angle (gradians), 19.8 deg to starboard


def feed(f: PersistenceFilter, x: np.ndarray, key: int = A, t: float = 0.0, pose=None):  # noqa: ANN001, ANN201
    return f.update(key, detect(x, RANGE), float(grad_to_boat_rad(key)), t, pose)


def transient(r: float, seed: int) -> np.ndarray:
    """A short echo in quiet water seen once (a fish, a bubble cloud): a detection."""
    return Ping(seed).clutter().echo(r, 120.0, 0.1).u8()


def test_cosine() -> None:
    assert cosine(np.array([1.0, 0.0]), np.array([2.0, 0.0])) == pytest.approx(1.0)
    assert cosine(np.array([1.0, 0.0]), np.array([0.0, 3.0])) == pytest.approx(0.0)
    assert cosine(np.zeros(3), np.ones(3)) == 0.0


def test_one_scan_transient_is_rejected() -> None:
    f = PersistenceFilter(mount=MOUNT)
    v1 = feed(f, transient(11.0, 1), t=0.0)
    assert v1.streak == 1 and not v1.confirmed  # detected in this ping, not yet confirmed
    v2 = feed(f, open_water(2), t=2.0)  # the next scan of the bearing: nothing
    assert v2.streak == 0 and not v2.confirmed
    # A lone saturated sample, with the paper's smoothing only (no running median): a
    # detection in its ping, never confirmed.
    paper = DetectConfig(despike_samples=1)
    x = Ping(5).clutter().u8()
    x[int(9.0 / DR)] = 255
    a = detect(x, RANGE, paper)
    assert a.detection is not None
    assert not f.update(A, a, float(grad_to_boat_rad(A)), 2.5).confirmed
    assert not f.update(A, detect(open_water(6), RANGE, paper), 0.0, 3.0).confirmed
    # One at another range on the next scan does not confirm either.
    feed(f, transient(11.0, 3), t=4.0)
    v3 = feed(f, transient(15.0, 4), t=6.0)
    assert not v3.confirmed and v3.range_error_m == pytest.approx(4.0, abs=0.1)


def test_two_consistent_scans_are_accepted() -> None:
    f = PersistenceFilter(mount=MOUNT)
    v1 = feed(f, rock(8.0, seed=1), t=0.0)
    assert not v1.confirmed and v1.streak == 1 and v1.cosine is None
    v2 = feed(f, rock(8.0, amp=130.0, seed=2), t=2.4)  # new noise, slightly weaker echo
    assert v2.confirmed and v2.streak == 2
    assert v2.cosine is not None and v2.cosine > 0.98
    assert v2.range_error_m == pytest.approx(0.0, abs=DR)
    assert feed(f, rock(8.3, seed=3), t=4.8).confirmed  # moved 0.3 m: within 0.5 m


def test_dissimilar_intensity_is_rejected() -> None:
    f = PersistenceFilter(mount=MOUNT)
    assert not feed(f, rock(8.0, seed=1), t=0.0).confirmed
    # Same range, another echo: a broad return (40 counts, under the peak threshold) just
    # before the peak, inside the +-1 m intensity window.
    other = Ping(2).clutter().level(2.5, 7.0, 8.0).echo(7.1, 40.0, 0.85).echo(8.0, 150.0).u8()
    assert detect(other, RANGE).detection is not None
    v = feed(f, other, t=2.4)
    assert abs(v.range_error_m) < 0.05 and v.cosine < 0.9
    assert not v.confirmed and v.streak == 1


def test_range_tolerance() -> None:
    f = PersistenceFilter(mount=MOUNT)
    feed(f, rock(8.0, seed=1))
    v = feed(f, rock(8.7, seed=2), t=2.0)
    assert not v.confirmed and v.range_error_m == pytest.approx(0.7, abs=0.05)
    g = PersistenceFilter(PersistenceConfig(range_tolerance_m=1.0), mount=MOUNT)
    feed(g, rock(8.0, seed=1))
    assert feed(g, rock(8.7, seed=2), t=2.0).confirmed


def test_bearings_are_independent_and_streaks_count() -> None:
    f = PersistenceFilter(PersistenceConfig(n_scans=3), mount=MOUNT)
    assert not feed(f, rock(8.0, seed=1), key=22).confirmed
    assert not feed(f, rock(8.0, seed=2), key=24).confirmed  # another bearing
    assert not feed(f, rock(8.0, seed=3), key=22, t=2.0).confirmed  # streak 2 of 3
    v = feed(f, rock(8.0, seed=4), key=22, t=4.0)
    assert v.confirmed and v.streak == 3
    assert len(f) == 2
    f.reset()
    assert len(f) == 0 and not feed(f, rock(8.0, seed=5), key=22, t=6.0).confirmed
    one = PersistenceFilter(PersistenceConfig(n_scans=1))  # no filter
    assert feed(one, rock(8.0)).confirmed


def test_an_old_sighting_does_not_count() -> None:
    f = PersistenceFilter(mount=MOUNT)
    feed(f, rock(8.0, seed=1), t=0.0)
    assert not feed(f, rock(8.0, seed=2), t=11.0).confirmed  # > max_gap_s (10 s)
    assert feed(f, rock(8.0, seed=3), t=13.0).confirmed


def test_motion_compensation_with_poses() -> None:
    """The boat makes 1.5 m towards a rock dead ahead between two scans of the bow."""
    pose0, pose1 = (10.0, 5.0, 0.3), (10.0 + 1.5 * math.cos(0.3), 5.0 + 1.5 * math.sin(0.3), 0.3)
    f = PersistenceFilter(mount=MOUNT)
    feed(f, rock(8.0, seed=1), key=0, t=0.0, pose=pose0)
    v = feed(f, rock(6.5, seed=2), key=0, t=1.5, pose=pose1)
    assert v.confirmed and abs(v.range_error_m) < 0.05
    g = PersistenceFilter(mount=MOUNT)  # without poses: the paper's plain range rule
    feed(g, rock(8.0, seed=1), key=0, t=0.0)
    assert not feed(g, rock(6.5, seed=2), key=0, t=1.5).confirmed


def test_process_ping_geometry_and_message() -> None:
    f = PersistenceFilter(mount=MOUNT)
    r1 = process_ping(rock(8.0, seed=1), A, RANGE, f, stamp=1.0)
    assert r1.detection is not None and not r1.confirmed and r1.point is None
    assert r1.clear_range_m == pytest.approx(r1.detection.range_m)  # clear up to it only
    r2 = process_ping(rock(8.0, seed=2), A, RANGE, f, stamp=3.0)
    assert r2.confirmed and r2.point is not None
    b = math.radians(-19.8)
    assert r2.bearing == pytest.approx(b)
    x, y = r2.point
    assert x == pytest.approx(0.6 + r2.detection.range_m * math.cos(b))
    assert y == pytest.approx(r2.detection.range_m * math.sin(b)) and y < 0  # starboard
    m = obstacles_message(r2, 3.0)
    assert m.points.shape == (1, 2) and m.points.dtype == np.float32
    assert m.clear_angles.tolist() == pytest.approx([b]) and m.stamp == 3.0
    assert m.clear_range_m == pytest.approx(r2.detection.range_m)
    type(m).decode(m.encode())  # valid on the wire

    r3 = process_ping(open_water(3), A, RANGE, f, stamp=5.0)
    assert r3.detection is None and not r3.confirmed
    m3 = obstacles_message(r3, 5.0)
    assert m3.points.shape == (0, 2) and m3.clear_range_m == pytest.approx(RANGE)


def test_dead_reckoning() -> None:
    d = DeadReckoning(max_age_s=0.5)
    assert d.pose_at(0.0) is None
    d.update(0.0, yaw=0.0, v=1.0)
    d.update(1.0, yaw=math.pi / 2, v=1.0)  # 1 m east, now heading north
    assert d.pose_at(1.0) == pytest.approx((1.0, 0.0, math.pi / 2))
    assert d.pose_at(1.2) == pytest.approx((1.0, 0.2, math.pi / 2))
    assert d.pose_at(2.0) is None  # odometry too old
    d.update(0.5, yaw=0.0, v=5.0)  # out of order: ignored
    d.update(5.0, yaw=0.0, v=1.0)  # after a gap of 4 s: not integrated
    assert d.pose_at(5.0) == pytest.approx((1.0, 0.0, 0.0))


def test_a_neighbouring_head_angle_continues_the_streak() -> None:
    """The boat turns 3.6 deg (two head steps) between two scans of a rock 8 m away: the
    rock is met at head angle 24 after 22 (rock-garden-01016's rocks, met at other angles
    on each sweep, were mostly never confirmed by the same-angle rule)."""
    b22, b24 = float(grad_to_boat_rad(22)), float(grad_to_boat_rad(24))
    pose0, pose1 = (3.0, -2.0, 0.4), (3.0, -2.0, 0.4 + b22 - b24)
    same_only = PersistenceFilter(PersistenceConfig(neighbour_deg=0.0), mount=MOUNT)
    f = PersistenceFilter(mount=MOUNT)
    for flt in (same_only, f):
        assert not feed(flt, rock(8.0, seed=1), key=22, t=0.0, pose=pose0).confirmed
    assert not feed(same_only, rock(8.0, seed=2), key=24, t=2.0, pose=pose1).confirmed
    v = feed(f, rock(8.0, seed=2), key=24, t=2.0, pose=pose1)
    assert v.confirmed and v.streak == 2 and abs(v.range_error_m) < 0.1
    # Without poses the angles stay independent (the points are unknown).
    g = PersistenceFilter(mount=MOUNT)
    feed(g, rock(8.0, seed=1), key=22, t=0.0)
    assert not feed(g, rock(8.0, seed=2), key=24, t=2.0).confirmed


def test_neighbours_of_one_sweep_and_far_angles_do_not_confirm() -> None:
    pose = (0.0, 0.0, 0.0)
    f = PersistenceFilter(mount=MOUNT)
    feed(f, rock(8.0, seed=1), key=22, t=0.0, pose=pose)
    # The next ping of the same sweep, 38 ms later, one step on: not a second scan.
    assert not feed(f, rock(8.0, seed=2), key=24, t=0.038, pose=pose).confirmed
    # 10 steps (18 deg) away on the next sweep: another object at the same range.
    h = PersistenceFilter(mount=MOUNT)
    feed(h, rock(8.0, seed=1), key=22, t=0.0, pose=pose)
    assert not feed(h, rock(8.0, seed=2), key=42, t=2.0, pose=pose).confirmed
    # A neighbour at an inconsistent range does not count either.
    k = PersistenceFilter(mount=MOUNT)
    feed(k, rock(8.0, seed=1), key=22, t=0.0, pose=pose)
    assert not feed(k, rock(10.0, seed=2), key=24, t=2.0, pose=pose).confirmed
    with pytest.raises(ValueError, match="neighbour_deg"):
        PersistenceConfig(neighbour_deg=-1.0)
