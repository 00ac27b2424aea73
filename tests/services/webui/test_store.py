"""The dashboard's state store (services/webui/store.py), fed constructed bus messages."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from support.executor_policies import tiny

from common.messages import (
    CameraImage,
    ExecutorEvent,
    ExecutorState,
    GlobalPath,
    Health,
    LocalPath,
    MissionOrigin,
    OccupancyGrid,
    Odom,
    SonarDepth,
    SonarScan,
    VehicleStatus,
    Waterline,
)
from mission.policy import Policy
from services.webui.store import (
    EDGE_COLOURS,
    DashboardStore,
    StoreConfig,
    Throttle,
    policy_view,
)


def set_origin(s: DashboardStore, t: float, lat0: float = 43.0) -> None:
    """A ``mission/origin`` (lat0 deg, lon0 -79) stamped and received at ``t``."""
    s.update("mission/origin", MissionOrigin(stamp=t, lat0=lat0, lon0=-79.0, alt0=0.0), t)


def odom(x: float, y: float, stamp: float = 0.0, yaw: float = 0.0) -> Odom:
    return Odom(
        stamp=stamp, lat=43.0, lon=-79.0, x=x, y=y, yaw=yaw, v=1.0, omega=0.0,
        fix_ok=True, hdop=0.8,
    )  # fmt: skip


def health(status: str = "ok", stamp: float = 0.0) -> Health:
    return Health(
        stamp=stamp, status=status, message="", loop_hz=10.0, counters={"n": 1}, latency_ms=2.0
    )


def state(edges: list[str], node: str = "1", visited: list[int] | None = None) -> ExecutorState:
    return ExecutorState(
        stamp=0.0, policy_node=node, phase="attempting", visited=visited or [], edges=edges,
        timer_left_s=41.0, last_event="",
    )  # fmt: skip


def event(i: int) -> ExecutorEvent:
    return ExecutorEvent(stamp=float(i), kind="note", text=f"event {i}", data={"i": i})


def strict_json(d: object) -> str:
    return json.dumps(d, allow_nan=False)


# ------------------------------------------------------------------------------- track


def test_track_is_decimated_by_distance_and_time() -> None:
    s = DashboardStore(StoreConfig(track_min_move_m=0.5, track_min_interval_s=1.0))
    s.update("nav/odom", odom(0.0, 0.0), now=0.0)
    s.update("nav/odom", odom(0.3, 0.0), now=0.1)  # 0.3 m, 0.1 s: no point
    s.update("nav/odom", odom(0.49, 0.0), now=0.2)  # 0.49 m from the first: no point
    assert s.track() == [[0.0, 0.0]]
    s.update("nav/odom", odom(0.3, 0.4), now=0.3)  # exactly 0.5 m: a point
    assert s.track() == [[0.0, 0.0], [0.3, 0.4]]
    s.update("nav/odom", odom(0.3, 0.4), now=1.2)  # standing still, 0.9 s: no point
    s.update("nav/odom", odom(0.3, 0.4), now=1.3)  # 1.0 s since the last point: a point
    assert len(s.track()) == 3
    # the latest pose always follows, track or not
    s.update("nav/odom", odom(0.35, 0.4, yaw=1.0), now=1.4)
    snap = s.snapshot(now=1.5)
    assert snap["pose"]["x"] == pytest.approx(0.35) and snap["pose"]["yaw"] == 1.0
    assert len(snap["track"]) == 3


def test_track_is_bounded_and_keeps_the_newest_points() -> None:
    s = DashboardStore(StoreConfig(track_len=10))
    for i in range(25):
        s.update("nav/odom", odom(float(i), 0.0), now=0.01 * i)
    tr = s.track()
    assert len(tr) == 10
    assert tr[0] == [15.0, 0.0] and tr[-1] == [24.0, 0.0]


def test_a_new_mission_origin_clears_the_track_but_its_republish_changes_nothing() -> None:
    s = DashboardStore()
    set_origin(s, 0.0)
    s.update("nav/odom", odom(5.0, 5.0), now=0.0)
    rev = s.revision
    set_origin(s, 1.0)
    assert s.revision == rev and s.track() == [[5.0, 5.0]]
    set_origin(s, 2.0, 44.0)
    assert s.revision > rev and s.track() == []
    assert s.snapshot(2.0)["origin"]["lat0"] == 44.0


# ------------------------------------------------------------------------------- events


def test_events_get_increasing_sequence_numbers_and_events_since_returns_the_newer() -> None:
    s = DashboardStore()
    assert s.events_since(0) == [] and s.last_seq == 0
    for i in range(5):
        s.update("executor/events", event(i), now=10.0 + i)
    evs = s.events_since(0)
    assert [e["seq"] for e in evs] == [1, 2, 3, 4, 5]
    assert [e["text"] for e in s.events_since(3)] == ["event 3", "event 4"]
    assert s.events_since(5) == [] and s.events_since(99) == []
    assert evs[0]["received"] == 10.0 and evs[0]["data"] == {"i": 0}
    # the returned dicts are copies: editing them does not change the log
    evs[0]["text"] = "changed"
    assert s.events_since(0)[0]["text"] == "event 0"


def test_the_event_log_is_bounded_and_sequence_numbers_keep_counting() -> None:
    s = DashboardStore(StoreConfig(event_log_len=4, snapshot_events=2))
    for i in range(10):
        s.update("executor/events", event(i), now=float(i))
    assert [e["seq"] for e in s.events_since(0)] == [7, 8, 9, 10]
    assert [e["seq"] for e in s.events_since(8)] == [9, 10]
    snap = s.snapshot(10.0)
    assert [e["seq"] for e in snap["events"]] == [9, 10] and snap["last_seq"] == 10


def test_event_data_with_numpy_and_non_finite_values_is_made_plain_json() -> None:
    s = DashboardStore()
    data = {"x": np.float32(1.5), "arr": np.arange(3), "bad": math.inf, "nested": {"n": math.nan}}
    s.update("executor/events", ExecutorEvent(stamp=0.0, kind="k", text="t", data=data), 0.0)
    (e,) = s.events_since(0)
    assert e["data"] == {"x": 1.5, "arr": [0, 1, 2], "bad": None, "nested": {"n": None}}
    strict_json(s.snapshot(0.0))


# ------------------------------------------------------------------------------- bad input


def test_wrong_type_and_unknown_topics_are_counted_not_raised() -> None:
    s = DashboardStore()
    s.update("nav/odom", health(), now=0.0)  # a Health on nav/odom
    s.update("executor/state", {"phase": "moving"}, now=0.0)  # not a message at all
    s.update("health/planner", odom(0, 0), now=0.0)
    s.update("no/such/topic", odom(0, 0), now=0.0)
    s.update("health/a/b", health(), now=0.0)  # health/* is one key segment
    s.update("health/", health(), now=0.0)
    assert s.counters["dropped_wrong_type"] == 3
    assert s.counters["dropped_unknown"] == 3
    assert s.counters["accepted"] == 0 and s.counters["received"] == 6
    assert s.dropped_topics["nav/odom"] == 1 and s.dropped_topics["no/such/topic"] == 1
    assert s.revision == 0  # nothing shown changed
    snap = s.snapshot(0.0)
    assert snap["pose"] is None and snap["executor"] is None and snap["health"] == {}
    assert snap["counters"]["dropped_unknown"] == 3


def test_known_topics_the_dashboard_does_not_show_are_ignored_not_unknown() -> None:
    s = DashboardStore()
    scan = SonarScan(stamp=0.0, angle=0.0, range_m=10.0, intensities=np.zeros(5, np.uint8))
    s.update("sonar/scan", scan, now=0.0)
    assert s.counters["ignored"] == 1 and s.counters["dropped_unknown"] == 0


# ------------------------------------------------------------------------------- health


def test_health_age_and_staleness_come_from_the_passed_in_time() -> None:
    s = DashboardStore(StoreConfig(stale_s=3.0))
    s.update("health/planner", health("ok"), now=100.0)
    s.update("health/mapper", health("degraded"), now=101.0)
    h = s.snapshot(now=103.5)["health"]
    assert list(h) == ["mapper", "planner"]
    assert h["planner"]["age_s"] == pytest.approx(3.5) and h["planner"]["stale"] is True
    assert h["mapper"]["age_s"] == pytest.approx(2.5) and h["mapper"]["stale"] is False
    assert h["mapper"]["status"] == "degraded" and h["mapper"]["counters"] == {"n": 1}
    # a fresh message makes it fresh again
    s.update("health/planner", health("failed"), now=103.6)
    h = s.health(now=104.0)
    assert h["planner"]["stale"] is False and h["planner"]["status"] == "failed"


def test_tick_bumps_the_revision_only_when_the_stale_set_changes() -> None:
    s = DashboardStore(StoreConfig(stale_s=3.0))
    s.update("health/sonar", health(), now=0.0)
    rev = s.revision
    assert s.tick(2.0) is False and s.revision == rev
    assert s.tick(3.5) is True and s.revision == rev + 1
    assert s.tick(4.0) is False and s.revision == rev + 1
    s.update("health/sonar", health(), now=5.0)
    assert s.tick(5.5) is False  # the fresh message already cleared it


# ------------------------------------------------------------------------------- snapshot


def _fill(s: DashboardStore, now: float = 0.0) -> None:
    set_origin(s, now)
    s.update("nav/odom", odom(1.0, 2.0, stamp=now), now)
    s.update(
        "vehicle/status",
        VehicleStatus(
            stamp=now, armed=True, mode="MANUAL", battery_v=14.8, battery_pct=76.0, link_ok=True
        ),
        now,
    )
    s.update("executor/state", state(["A", "T"]), now)
    s.update("executor/events", event(0), now)
    s.update(
        "executor/global_path",
        GlobalPath(
            stamp=now, action_id="1", points=np.array([[0.0, 0.0], [10.0, 0.0]]),
            speed_hint=1.0, goal_tolerance_m=2.0, edge_id=-1,
        ),
        now,
    )  # fmt: skip
    s.update(
        "planner/local_path",
        LocalPath(stamp=now, points=np.zeros((0, 2)), feasible=False, cost=math.inf),
        now,
    )
    s.update("sonar/depth", SonarDepth(stamp=now, depth_m=3.2, confidence=90), now)
    s.update("health/executor", health(), now)
    grid = np.full((40, 30), OccupancyGrid.UNKNOWN, np.uint8)
    s.update(
        "map/occupancy",
        OccupancyGrid(
            stamp=now, origin_x=-10.0, origin_y=-20.0, resolution=0.5, width=30, height=40,
            prob=grid,
        ),
        now,
    )  # fmt: skip
    s.update(
        "camera/left",
        CameraImage(
            stamp=now, jpeg=b"\xff\xd8 fake", width=64, height=48, fx=50.0, fy=50.0,
            cx=32.0, cy=24.0, baseline_m=0.12,
        ),
        now,
    )  # fmt: skip
    s.update(
        "perception/waterline",
        Waterline(
            stamp=now, rows=np.zeros(64, np.int32), state=np.array([0] * 10 + [1] * 54, np.uint8),
            points=np.full((64, 3), np.nan, np.float32),
        ),
        now,
    )  # fmt: skip


def test_snapshot_is_strict_json_and_holds_every_section() -> None:
    s = DashboardStore()
    _fill(s, now=5.0)
    snap = s.snapshot(now=6.0)
    text = strict_json(snap)  # no numpy types, no NaN/inf
    assert json.loads(text) == snap
    assert snap["revision"] == s.revision > 0
    assert snap["pose"]["x"] == 1.0 and snap["pose"]["age_s"] == 1.0
    assert snap["vehicle"]["battery_pct"] == 76.0 and snap["depth"]["depth_m"] == 3.2
    assert snap["executor"]["edges"] == ["A", "T"] and snap["executor"]["timer_left_s"] == 41.0
    assert snap["global_path"]["points"] == [[0.0, 0.0], [10.0, 0.0]]
    assert snap["local_path"]["cost"] is None and snap["local_path"]["feasible"] is False
    assert snap["map"]["width"] == 30 and "prob" not in snap["map"]
    assert snap["camera"]["jpeg_bytes"] == len(b"\xff\xd8 fake")
    assert snap["waterline"]["hit"] == 10 and snap["waterline"]["columns"] == 64
    assert snap["health"]["executor"]["stale"] is False
    assert snap["origin"]["lon0"] == -79.0 and snap["events"][0]["seq"] == 1


def test_big_arrays_are_kept_by_reference_and_only_the_latest() -> None:
    s = DashboardStore()
    _fill(s)
    g1 = s.latest_grid()
    prob = np.zeros((2, 3), np.uint8)
    g2 = OccupancyGrid(
        stamp=1.0, origin_x=0.0, origin_y=0.0, resolution=1.0, width=3, height=2, prob=prob
    )
    s.update("map/occupancy", g2, now=1.0)
    assert s.latest_grid() is g2 and s.latest_grid() is not g1
    assert s.latest_grid().prob is prob  # not copied
    cam, wl = s.latest_frame()
    assert cam is not None and wl is not None and cam.width == 64


def test_revision_increases_on_every_accepted_message() -> None:
    s = DashboardStore()
    revs = []
    for i in range(4):
        s.update("nav/odom", odom(0.0, 0.0), now=0.01 * i)
        revs.append(s.revision)
    s.update("health/x", health(), now=0.1)
    revs.append(s.revision)
    assert revs == sorted(set(revs)) and len(revs) == 5


def test_a_path_republished_unchanged_with_a_fresh_stamp_is_not_a_change() -> None:
    s = DashboardStore()
    pts = np.array([[0.0, 0.0], [10.0, 5.0], [20.0, 5.0]])

    def path(points: np.ndarray, stamp: float) -> LocalPath:
        return LocalPath(stamp=stamp, points=points, feasible=True, cost=22.0)

    s.update("planner/local_path", path(pts, 1.0), now=1.0)
    rev = s.revision
    s.update("planner/local_path", path(pts.copy(), 1.2), now=1.2)
    assert s.revision == rev and s.changes_since(rev, 1.2) is None
    assert s.snapshot(1.5)["local_path"]["age_s"] == pytest.approx(0.3)  # of the latest
    moved = pts.copy()
    moved[1, 1] = 5.5
    s.update("planner/local_path", path(moved, 1.4), now=1.4)
    assert s.revision == rev + 1
    assert s.changes_since(rev, 1.4)["local_path"]["points"][1] == [10.0, 5.5]


# ------------------------------------------------------------------------------- deltas


def test_changes_since_reports_only_what_changed() -> None:
    s = DashboardStore()
    _fill(s)
    assert s.changes_since(s.revision, now=0.0) is None
    full = s.changes_since(0, now=0.0)
    assert full is not None and full["full"] is True and full["pose"] is not None
    rev = s.revision
    s.update("nav/odom", odom(5.0, 5.0), now=0.1)
    s.update("executor/events", event(1), now=0.1)
    d = s.changes_since(rev, now=0.2)
    assert d is not None and d["full"] is False and d["revision"] == s.revision
    assert set(d) - {"revision", "now", "full"} == {"pose", "track_append", "events", "last_seq"}
    assert d["track_append"] == [[5.0, 5.0]]
    assert [e["seq"] for e in d["events"]] == [2]
    strict_json(d)
    # a client from the future (store restarted) gets everything
    future = s.changes_since(s.revision + 10, now=0.2)
    assert future is not None and future["full"] is True


def test_changes_since_falls_back_to_full_when_events_were_evicted() -> None:
    s = DashboardStore(StoreConfig(event_log_len=2))
    s.update("executor/events", event(0), now=0.0)
    rev = s.revision
    for i in range(1, 4):
        s.update("executor/events", event(i), now=float(i))
    d = s.changes_since(rev, now=4.0)
    assert d is not None and d["full"] is True


def test_changes_since_sends_the_whole_track_after_a_reset() -> None:
    s = DashboardStore()
    set_origin(s, 0.0)
    s.update("nav/odom", odom(1.0, 1.0), now=0.0)
    rev = s.revision
    set_origin(s, 1.0, 45.0)
    s.update("nav/odom", odom(2.0, 2.0), now=1.0)
    d = s.changes_since(rev, now=1.0)
    assert d is not None and d["track"] == [[2.0, 2.0]] and "track_append" not in d


def test_throttle_limits_the_rate_on_the_passed_in_clock() -> None:
    t = Throttle(5.0)
    times = [i * 0.05 for i in range(41)]  # 2 s at 20 Hz
    fired = [x for x in times if t.ready(x)]
    assert len(fired) == 11  # 0.0, 0.2, ..., 2.0
    assert all(b - a >= 0.2 - 1e-9 for a, b in zip(fired, fired[1:], strict=False))
    t2 = Throttle(1.0)
    assert t2.ready(100.0) and not t2.ready(100.5)
    assert t2.ready(50.0)  # the clock went backwards: ready again
    with pytest.raises(ValueError):
        Throttle(0.0)


def test_aligned_throttles_push_on_a_shared_grid_once_per_slot() -> None:
    a, b = Throttle(5.0, aligned=True), Throttle(5.0, aligned=True)
    assert a.ready(0.03) and b.ready(0.11)  # first pushes: at once, out of phase
    # the next allowed time is the first 0.2 s grid point >= 0.1 s after the last push
    assert a.wait_s(0.05) == pytest.approx(0.2 - 0.05, abs=1e-6)
    assert b.wait_s(0.12) == pytest.approx(0.4 - 0.12, abs=1e-6)  # 0.2 < 0.11 + 0.1
    assert not a.ready(0.19) and a.ready(0.2) and not b.ready(0.2)
    # busy from now on (a change every 10 ms, both woken alike): the same grid instants
    times = [k / 1000 for k in range(210, 2000, 10)]
    fired_a = [t for t in times if a.ready(t)]
    fired_b = [t for t in times if b.ready(t)]
    assert fired_a == fired_b == [0.4, 0.6, 0.8, 1.0, 1.2, 1.4, 1.6, 1.8]


def test_config_refuses_nonsense() -> None:
    with pytest.raises(ValueError):
        StoreConfig(track_len=0)
    with pytest.raises(ValueError):
        StoreConfig(stale_s=-1.0)


# ------------------------------------------------------------------------------- policy view


def test_policy_view_colours_match_the_executor_letters() -> None:
    pol = Policy.from_dict(tiny())
    v = policy_view(pol, state(["U", "T"], node="4", visited=[1]))
    strict_json(v)
    se = v["stochastic_edges"]
    assert [e["status"] for e in se] == ["U", "T"]
    assert [e["colour"] for e in se] == [EDGE_COLOURS["U"], EDGE_COLOURS["T"]]
    assert EDGE_COLOURS["U"] != EDGE_COLOURS["T"] != EDGE_COLOURS["A"]
    assert se[0]["kind"] == "pinch" and se[0]["points"] == [[10.0, 0.0], [10.0, 5.0]]
    targets = {t["id"]: t for t in v["targets"]}
    assert targets[1]["sampled"] is True and targets[2]["sampled"] is False
    assert targets[1]["name"] == "T1" and (targets[2]["x"], targets[2]["y"]) == (10.0, 5.0)
    assert v["policy_node"] == "4"
    assert v["current"]["kind"] == "attempt" and v["current"]["edge_id"] == 1
    # the long way round keeps its polyline
    assert v["edges"][1]["points"][1] == [0.0, -40.0]
    tree = {n["id"]: n for n in v["tree"]}
    assert tree[2]["kind"] == "and" and tree[2]["children"] == [3, 4]


def test_policy_view_without_state_is_all_ambiguous_and_nothing_sampled() -> None:
    pol = Policy.from_dict(tiny())
    v = policy_view(pol, None)
    assert [e["status"] for e in v["stochastic_edges"]] == ["A", "A"]
    assert {e["colour"] for e in v["stochastic_edges"]} == {EDGE_COLOURS["A"]}
    assert not any(t["sampled"] for t in v["targets"])
    assert v["policy_node"] is None and v["current"] is None
    # a state from another policy (fewer letters, unknown node id) does not raise
    v = policy_view(pol, state(["T"], node="not-a-node"))
    assert [e["status"] for e in v["stochastic_edges"]] == ["T", "A"]
    assert v["current"] is None
