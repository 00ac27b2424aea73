"""The persistence filter's arc rule (services/sonar/persistence.py, "An arc within one
sweep"): successive pings of one sweep that all detect a surface confirm each other, and
the message of the ping that completes the run carries the run's earlier detections.

The pings are the synthetic ones of the other sonar tests (echo, then shadow); the geometry
is a flat face across the boat's bow, so each ping's range is computed here from where the
face is, not from the code under test."""

from __future__ import annotations

import math

import numpy as np
import pytest
from support.sonar_synthetic import RANGE, Ping, open_water, rock

from common.geo import body_to_enu
from services.sonar.angles import grad_to_boat_rad
from services.sonar.detect import detect
from services.sonar.persistence import PersistenceConfig, PersistenceFilter
from services.sonar.pipeline import obstacles_message, process_ping

MOUNT = (0.6, 0.0)
DT = 0.04  # s between pings (25 Hz at 20 m)
ARC = PersistenceConfig(arc_pings=4)  # the rule is off by default


def arc_filter() -> PersistenceFilter:
    return PersistenceFilter(ARC, mount=MOUNT)


def face_range(key: int, face_x: float = 4.0) -> float:
    """Range (m from the transducer) to a flat face ``face_x`` m ahead of it, across the
    bow, along head angle ``key`` (gradians)."""
    return face_x / math.cos(float(grad_to_boat_rad(key)))


def sweep(
    f: PersistenceFilter, keys: list[int], ranges: list[float | None], t0: float = 0.0
) -> list:
    """Feed one ping per key (a rock echo at its range, open water for None)."""
    out = []
    for i, (k, r) in enumerate(zip(keys, ranges, strict=True)):
        x = open_water(100 + i) if r is None else rock(r, seed=100 + i)
        out.append(f.update(k, detect(x, RANGE), float(grad_to_boat_rad(k)), t0 + i * DT))
    return out


def test_four_successive_detections_confirm_each_other() -> None:
    keys = [10, 12, 14, 16, 18]
    f = arc_filter()
    v = sweep(f, keys, [face_range(k) for k in keys])
    assert [x.confirmed for x in v] == [False, False, False, True, True]
    assert [x.streak for x in v] == [1] * 5  # no earlier scan: the paper's rule alone says no
    # The 4th gives out the three before it, once; the 5th only itself.
    assert [p.key for p in v[3].arc_points] == keys[:3]
    assert v[4].arc_points == ()
    for p, k in zip(v[3].arc_points, keys, strict=False):
        assert p.range_m == pytest.approx(face_range(k), abs=0.05)
    # The paper's rule (arc off, the default): none of them.
    g = PersistenceFilter(mount=MOUNT)
    assert not any(x.confirmed for x in sweep(g, keys, [face_range(k) for k in keys]))


def test_short_broken_or_scattered_runs_do_not_confirm() -> None:
    keys = [10, 12, 14, 16, 18, 20]
    # Three pings, then open water, then three more: never four in a row.
    f = arc_filter()
    r = [face_range(k) for k in keys]
    v = sweep(f, keys, r[:3] + [None] + r[4:6])
    assert not any(x.confirmed for x in v)
    # Scattered ranges (2 m apart from ping to ping: spikes, not a surface).
    g = arc_filter()
    assert not any(x.confirmed for x in sweep(g, keys[:5], [6.0, 8.0, 6.0, 8.0, 6.0]))
    # Pings too far apart in time (the sweep paused: 0.5 s between them).
    h = arc_filter()
    for i, k in enumerate(keys[:5]):
        x = rock(face_range(k), seed=i)
        assert not h.update(k, detect(x, RANGE), float(grad_to_boat_rad(k)), 0.5 * i).confirmed
    # Head angles 5 steps apart (not one sweep's successive pings).
    w = arc_filter()
    far = [10, 20, 30, 40, 50]
    assert not any(x.confirmed for x in sweep(w, far, [face_range(k) for k in far]))
    # A lone transient among open-water pings.
    z = arc_filter()
    lone = [None, None, 7.0, None, None]
    assert not any(x.confirmed for x in sweep(z, keys[:5], lone))


def test_a_run_across_the_bow_joins() -> None:
    """The sector is centred on the bow: head angles 396, 398, 0, 2 are successive."""
    keys = [396, 398, 0, 2]
    f = arc_filter()
    v = sweep(f, keys, [face_range(k) for k in keys])
    assert v[3].confirmed and len(v[3].arc_points) == 3


def test_the_completing_ping_carries_the_run_in_the_boat_frame_now() -> None:
    """The boat moves 5 cm per ping: the run's earlier detections come out where they were
    (ENU), expressed in the boat frame of the completing ping."""
    keys = [10, 12, 14, 16]
    face_enu_x = 10.0  # the face is the line x = 10 m (ENU); the boat heads east (yaw 0)
    f = arc_filter()
    msgs, poses = [], []
    for i, k in enumerate(keys):
        pose = (0.05 * i, 0.0, 0.0)
        b = float(grad_to_boat_rad(k))
        r = (face_enu_x - (pose[0] + MOUNT[0])) / math.cos(b)
        res = process_ping(rock(r, seed=i), k, RANGE, f, stamp=i * DT, pose=pose)
        msgs.append(obstacles_message(res, i * DT))
        poses.append(pose)
    assert [len(m.points) for m in msgs] == [0, 0, 0, 4]
    enu = body_to_enu(np.asarray(msgs[3].points, float), *poses[3])
    # On the face (to the detector's sample spacing), at the four bearings' places.
    assert np.allclose(enu[:, 0], face_enu_x, atol=0.05)
    expected_y = [
        (face_enu_x - (p[0] + MOUNT[0])) * math.tan(float(grad_to_boat_rad(k)))
        for p, k in zip(poses, keys, strict=True)
    ]
    assert np.allclose(enu[:, 1], expected_y, atol=0.05)
    # The clear angle stays the ping's own.
    assert msgs[3].clear_angles.tolist() == pytest.approx([float(grad_to_boat_rad(16))])


def test_arc_settings_are_checked() -> None:
    with pytest.raises(ValueError, match="arc_pings"):
        PersistenceConfig(arc_pings=1)
    with pytest.raises(ValueError, match="arc_pings"):
        PersistenceConfig(arc_max_step_grad=0)
    with pytest.raises(ValueError, match="arc_max_dt_s"):
        PersistenceConfig(arc_max_dt_s=0.0)


def test_a_reset_forgets_the_run() -> None:
    keys = [10, 12, 14, 16]
    f = arc_filter()
    sweep(f, keys[:3], [face_range(k) for k in keys[:3]])
    f.reset()
    x = Ping(7).clutter().level(2.5, face_range(16), 8.0).echo(face_range(16), 150.0).u8()
    assert not f.update(16, detect(x, RANGE), float(grad_to_boat_rad(16)), 3 * DT).confirmed
