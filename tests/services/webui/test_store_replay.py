"""The dashboard store fed a recording of a real simulated mission's bus traffic
(tests/support/data/mission-recording.msgpack, made by tests/support/record_bus.py: 15 s
of the example lake's mission, the big topics thinned). Expected values are read from
the recording itself, decoded here, not from the store."""

from __future__ import annotations

import json
import math
from pathlib import Path

import msgpack
import pytest

from common.messages import ExecutorEvent, ExecutorState, Health, Odom, type_for_topic
from services.webui.store import IGNORED_TOPICS, DashboardStore

RECORDING = Path(__file__).resolve().parents[2] / "support/data/mission-recording.msgpack"


@pytest.fixture(scope="module")
def samples() -> list[tuple[float, str, object]]:
    data = msgpack.unpackb(RECORDING.read_bytes())
    out = []
    for t, suffix, payload in data["samples"]:
        cls = type_for_topic(suffix)
        assert cls is not None, suffix
        out.append((float(t), suffix, cls.decode(payload)))
    return out


def replay(samples: list, upto: int | None = None) -> DashboardStore:
    s = DashboardStore()
    for t, suffix, msg in samples[:upto]:
        s.update(suffix, msg, t)
    return s


def test_the_recording_is_a_mission_in_progress(samples: list) -> None:
    topics = {suffix for _, suffix, _ in samples}
    assert {"nav/odom", "executor/state", "executor/events", "map/occupancy"} <= topics
    assert sum(isinstance(m, Health) for _, _, m in samples) >= 30


def test_replay_shows_the_last_pose_state_and_every_service(samples: list) -> None:
    s = replay(samples)
    end = samples[-1][0]
    snap = s.snapshot(end)
    json.dumps(snap, allow_nan=False)  # strict JSON
    last_odom = [m for _, k, m in samples if isinstance(m, Odom)][-1]
    assert (snap["pose"]["x"], snap["pose"]["y"]) == (last_odom.x, last_odom.y)
    last_state = [m for _, k, m in samples if isinstance(m, ExecutorState)][-1]
    assert snap["executor"]["phase"] == last_state.phase
    assert snap["executor"]["edges"] == list(last_state.edges)
    services = {k.split("/", 1)[1] for _, k, m in samples if isinstance(m, Health)}
    assert set(snap["health"]) == services
    assert not any(h["stale"] for h in snap["health"].values())  # all beat within 3 s
    events = [m for _, _, m in samples if isinstance(m, ExecutorEvent)]
    assert [e["kind"] for e in s.events_since(0)] == [e.kind for e in events]
    c = s.counters
    assert c["dropped_unknown"] == 0 and c["dropped_wrong_type"] == 0
    ignored = sum(1 for _, k, _ in samples if k in IGNORED_TOPICS)
    assert c["ignored"] == ignored and c["accepted"] + ignored == len(samples)


def test_replay_track_is_the_decimated_odometry(samples: list) -> None:
    s = replay(samples)
    odoms = [(t, m) for t, _, m in samples if isinstance(m, Odom)]
    track = s.track()
    assert 2 <= len(track) <= len(odoms)
    assert track[0] == [odoms[0][1].x, odoms[0][1].y]
    # decimation, recomputed here: a point is kept when >= 0.5 m or >= 1 s from the last
    kept, last = [], None
    for t, m in odoms:
        if last is None or math.hypot(m.x - last[1], m.y - last[2]) >= 0.5 or t - last[0] >= 1.0:
            kept.append([m.x, m.y])
            last = (t, m.x, m.y)
    assert track == kept


def test_incremental_changes_rebuild_the_same_picture_as_the_snapshot(samples: list) -> None:
    """What a WebSocket client assembles from a full snapshot and then change sets equals
    the final snapshot (but for ages, which depend on when they are asked)."""
    s = DashboardStore()
    client: dict = {}
    rev = 0
    for i, (t, suffix, msg) in enumerate(samples):
        s.update(suffix, msg, t)
        if i % 7 == 0 or i == len(samples) - 1:  # the client's pushes, every few samples
            ch = s.changes_since(rev, t)
            if ch is None:
                continue
            if ch["full"]:
                client = dict(ch)
            else:
                for k, v in ch.items():
                    if k == "track_append":
                        client["track"] = client["track"] + v
                    elif k == "events":
                        client["events"] = (client["events"] + v)[-50:]
                    else:
                        client[k] = v
            rev = ch["revision"]
    final = s.snapshot(samples[-1][0])

    def strip(d: dict) -> dict:
        return {
            k: ({kk: vv for kk, vv in v.items() if kk != "age_s"} if isinstance(v, dict) else v)
            for k, v in d.items()
            if k not in ("now", "full", "counters", "dropped_topics", "health")
        }

    assert strip(client) == strip(final)
    assert set(client["health"]) == set(final["health"])
