"""Bus over in-memory Zenoh sessions: typed pub/sub, counters, queries, bad input."""

from __future__ import annotations

import logging
import threading
import time

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support.helpers import wait_for

from common.bus import Bus, BusConfig, BusError
from common.messages import (
    Health,
    OccupancyGrid,
    Odom,
    ReplanRequest,
    Reply,
    Thrust,
    VehicleCommand,
)


def odom(x: float = 1.0) -> Odom:
    return Odom(lat=47.0, lon=8.0, x=x, y=2.0, yaw=0.5, v=1.2, omega=0.1, fix_ok=True, hdop=0.9)


def health(status: str = "ok") -> Health:
    return Health(status=status, message="", loop_hz=10.0, counters={"a": 1}, latency_ms=0.5)


def test_typed_pub_sub_and_latest_cache(memory_bus: Bus) -> None:
    got: list[Odom] = []
    memory_bus.subscribe("nav/odom", got.append)
    assert memory_bus.latest("nav/odom") is None
    for i in range(5):
        memory_bus.publish("nav/odom", odom(float(i)))
    assert wait_for(lambda: len(got) == 5)
    assert [m.x for m in got] == [0.0, 1.0, 2.0, 3.0, 4.0]  # reliable topics keep order
    assert isinstance(got[0], Odom) and got[0].v == pytest.approx(1.2)
    latest = memory_bus.latest("nav/odom")
    assert isinstance(latest, Odom) and latest.x == 4.0
    st_ = memory_bus.stats()["nav/odom"]
    assert (st_.published, st_.received, st_.dropped_bad) == (5, 5, 0)


def test_keys_are_under_the_vehicle(vehicle: str) -> None:
    bus = Bus.memory(vehicle)
    try:
        assert bus.key("nav/odom") == f"asv/{vehicle}/nav/odom"
        assert bus.suffix(f"asv/{vehicle}/health/x") == "health/x"
    finally:
        bus.close()


def test_wildcard_subscription_passes_topic(memory_bus: Bus) -> None:
    got: list[tuple[str, str]] = []
    memory_bus.subscribe("health/*", lambda t, h: got.append((t, h.status)))
    memory_bus.publish("health/planner", health("ok"))
    memory_bus.publish("health/mapper", health("degraded"))
    assert wait_for(lambda: len(got) == 2)
    assert sorted(got) == [("health/mapper", "degraded"), ("health/planner", "ok")]


def test_publish_checks_topic_type(memory_bus: Bus) -> None:
    with pytest.raises(BusError, match="Odom"):
        memory_bus.publish("nav/odom", Thrust(left=0.1, right=0.1))
    with pytest.raises(BusError, match="no message type"):
        memory_bus.subscribe("no/such/topic", lambda m: None)


def test_bad_payloads_are_counted_not_raised(
    memory_bus: Bus, caplog: pytest.LogCaptureFixture
) -> None:
    got: list[Odom] = []
    memory_bus.subscribe("nav/odom", got.append)
    caplog.set_level(logging.WARNING, logger="asv.bus")
    bad = [
        b"",
        b"\xc1",  # never-used msgpack byte
        msgpack.packb([1, 2, 3]),
        msgpack.packb({"v": 1}),
        msgpack.packb({**odom().to_dict(), "yaw": "north"}),
        msgpack.packb({**odom().to_dict(), "yaw": float("nan")}),
        msgpack.packb({**odom().to_dict(), "v": 99}),
    ]
    for b in bad:
        memory_bus.publish_raw("nav/odom", b)
    memory_bus.publish("nav/odom", odom(7.0))
    assert wait_for(lambda: len(got) == 1)
    assert got[0].x == 7.0
    st_ = memory_bus.stats()["nav/odom"]
    assert st_.dropped_bad == len(bad) and st_.received == 1
    # Rate-limited: seven bad payloads inside a second produce one log line.
    lines = [r for r in caplog.records if "nav/odom" in r.getMessage()]
    assert len(lines) == 1, [r.getMessage() for r in lines]


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    junk=st.lists(
        st.one_of(
            st.binary(max_size=64),
            st.dictionaries(
                st.text(max_size=6),
                st.one_of(
                    st.none(),
                    st.integers(-(2**63), 2**63 - 1),
                    st.text(max_size=4),
                    st.floats(),
                    st.binary(max_size=4),
                ),
                max_size=6,
            ).map(lambda d: msgpack.packb(d)),
            st.builds(
                lambda k, v: msgpack.packb({**odom().to_dict(), k: v}),
                st.sampled_from(["x", "yaw", "fix_ok", "hdop", "stamp", "lat"]),
                st.one_of(
                    st.text(max_size=3),
                    st.none(),
                    st.lists(st.integers(-9, 9), max_size=2),
                    st.just(float("inf")),
                ),
            ),
        ),
        min_size=1,
        max_size=8,
    )
)
def test_random_junk_never_breaks_a_subscriber(memory_bus: Bus, junk: list[bytes]) -> None:
    got: list[Odom] = []
    sub = memory_bus.subscribe("nav/odom", got.append)
    try:
        before = sub.stats.dropped_bad
        for b in junk:
            memory_bus.publish_raw("nav/odom", b)
        memory_bus.publish("nav/odom", odom(42.0))
        assert wait_for(lambda: any(m.x == 42.0 for m in got), timeout=5)
        # Every junk payload is either dropped as bad or happened to be a valid Odom.
        valid = 0
        for b in junk:
            try:
                Odom.decode(b)
                valid += 1
            except ValueError:
                pass
        assert sub.stats.dropped_bad - before == len(junk) - valid
    finally:
        sub.close()


def test_sensor_topics_keep_only_the_latest(memory_bus: Bus) -> None:
    """A slow consumer of a sensor stream sees fresh data; stale samples are superseded."""
    seen: list[float] = []
    gate = threading.Event()

    def slow(m: OccupancyGrid) -> None:
        gate.wait(30.0)  # released by the test below (the bound only stops a broken test hanging)
        seen.append(m.origin_x)

    sub = memory_bus.subscribe("map/occupancy", slow)
    grid = np.full((4, 4), 128, np.uint8)
    try:
        for i in range(20):
            memory_bus.publish(
                "map/occupancy",
                OccupancyGrid(
                    origin_x=float(i), origin_y=0.0, resolution=0.5, width=4, height=4, prob=grid
                ),
            )
        # While the callback is held at the gate, each arrival is decoded (at most the one
        # now in the callback), superseded, or the one sample pending: all 20 have reached
        # the subscription once 19 of them are received-or-superseded.
        arrived = wait_for(lambda: sub.stats.received + sub.stats.superseded >= 19, timeout=10)
        assert arrived, f"20 publishes not all at the subscription: {sub.stats}"
        assert len(seen) == 0  # nothing got past the gate yet
    finally:
        gate.set()
    assert wait_for(lambda: seen and seen[-1] == 19.0, timeout=10), f"19.0 never seen: {seen}"
    assert len(seen) < 20 and sub.stats.superseded > 0
    # Superseded samples are never decoded: each of the 20 is either delivered or superseded.
    assert sub.stats.received == len(seen)
    assert sub.stats.received + sub.stats.superseded == 20


def test_callback_exception_does_not_kill_subscription(memory_bus: Bus) -> None:
    got: list[float] = []

    def cb(m: Odom) -> None:
        if m.x < 0:
            raise RuntimeError("boom")
        got.append(m.x)

    sub = memory_bus.subscribe("nav/odom", cb)
    memory_bus.publish("nav/odom", odom(-1.0))
    memory_bus.publish("nav/odom", odom(3.0))
    assert wait_for(lambda: got == [3.0])
    assert sub.stats.callback_errors == 1


def test_query_and_serve(memory_bus: Bus) -> None:
    seen: list[str] = []

    def handler(req: VehicleCommand) -> Reply:
        seen.append(req.op)
        if req.op == "disarm":
            raise RuntimeError("refusing while moving")
        return Reply(ok=True, error=None)

    memory_bus.serve("vehicle/command", handler)
    r = memory_bus.query(
        "vehicle/command", VehicleCommand(op="arm", mode=None, channel=None, pwm=None)
    )
    assert r.ok and r.error is None
    r = memory_bus.query(
        "vehicle/command", VehicleCommand(op="disarm", mode=None, channel=None, pwm=None)
    )
    assert not r.ok and "refusing while moving" in (r.error or "")
    assert seen == ["arm", "disarm"]
    with pytest.raises(BusError):
        memory_bus.query("vehicle/command", ReplanRequest(reason="x"))


def test_bad_request_gets_error_reply(memory_bus: Bus) -> None:
    """A malformed request is answered with ok=False naming the field; handler not called."""
    called: list[object] = []
    memory_bus.serve("planner/replan", lambda r: called.append(r) or Reply(ok=True, error=None))
    replies = list(
        memory_bus._session.get(
            memory_bus.key("planner/replan"),
            payload=msgpack.packb({"v": 1, "stamp": 1.0}),
            timeout=2.0,
        )
    )
    assert len(replies) == 1 and replies[0].ok is not None
    reply = Reply.decode(replies[0].ok.payload.to_bytes())
    assert not reply.ok and "reason" in (reply.error or "")
    assert called == []
    assert memory_bus.stats()["planner/replan"].dropped_bad == 1


def test_query_without_server_times_out(memory_bus: Bus) -> None:
    t0 = time.monotonic()
    r = memory_bus.query("planner/replan", ReplanRequest(reason="x"), timeout=0.3)
    assert not r.ok and "no reply" in (r.error or "")
    assert time.monotonic() - t0 < 3.0


def test_memory_buses_are_isolated(vehicle: str) -> None:
    """Two memory buses of the same vehicle never see each other's messages: each bus's
    own subscriber gets its message, and the other's is checked only after a later message
    it does receive (from its own bus) has arrived, so a leak would already be there."""
    a, b = Bus.memory(vehicle), Bus.memory(vehicle)
    try:
        got_a: list[float] = []
        got_b: list[float] = []
        a.subscribe("nav/odom", lambda m: got_a.append(m.x))
        b.subscribe("nav/odom", lambda m: got_b.append(m.x))
        a.publish("nav/odom", odom(1.0))
        assert wait_for(lambda: got_a == [1.0]), f"a's own subscriber did not get 1.0: {got_a}"
        b.publish("nav/odom", odom(2.0))
        assert wait_for(lambda: 2.0 in got_b), f"b's own subscriber did not get 2.0: {got_b}"
        assert got_b == [2.0]  # never a's 1.0, published (and delivered on a) before
        a.publish("nav/odom", odom(3.0))
        assert wait_for(lambda: 3.0 in got_a), f"a's own subscriber did not get 3.0: {got_a}"
        assert got_a == [1.0, 3.0]  # never b's 2.0
        assert list(a.peers()) == [] and list(b.peers()) == []
    finally:
        a.close()
        b.close()


def test_closed_bus_refuses(vehicle: str) -> None:
    bus = Bus.memory(vehicle)
    bus.close()
    with pytest.raises(BusError, match="closed"):
        bus.publish("nav/odom", odom())


def test_config_validation() -> None:
    with pytest.raises(BusError, match="mode"):
        BusConfig(mode="satellite").resolved()
    with pytest.raises(BusError, match="vehicle"):
        BusConfig(vehicle="a/b").resolved()
    cfg = BusConfig().resolved()
    assert cfg.mode == "client" and cfg.connect and not cfg.multicast_scouting


def test_env_defaults(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ASV_VEHICLE", "boat7")
    monkeypatch.setenv("ASV_ZENOH_CONNECT", "tcp/127.0.0.1:1234, tcp/127.0.0.1:1235")
    cfg = BusConfig().resolved()
    assert cfg.vehicle == "boat7"
    assert cfg.connect == ["tcp/127.0.0.1:1234", "tcp/127.0.0.1:1235"]
    assert BusConfig(vehicle="x", connect=["tcp/127.0.0.1:9"]).resolved().connect == [
        "tcp/127.0.0.1:9"
    ]


def _grid(value: int) -> OccupancyGrid:
    prob = np.full((2, 2), value, dtype=np.uint8)
    return OccupancyGrid(origin_x=0.0, origin_y=0.0, resolution=1.0, width=2, height=2, prob=prob)


def test_fleet_subscription_keeps_the_latest_per_vehicle_and_names_it(memory_bus: Bus) -> None:
    """A sensor topic of several boats: while the callback is busy, each boat keeps its own
    latest sample (one boat's stream never supersedes another's); bad payloads counted."""
    got: list[tuple[str, str, int]] = []
    busy, release = threading.Event(), threading.Event()

    def on(vehicle: str, suffix: str, msg: OccupancyGrid) -> None:
        got.append((vehicle, suffix, int(msg.prob[0, 0])))
        if len(got) == 1:
            busy.set()
            release.wait(10.0)

    sub = memory_bus.subscribe_fleet("map/occupancy", on)
    session = memory_bus._session
    assert memory_bus.wait_matching("map/occupancy", 5.0)
    session.put("asv/a/map/occupancy", _grid(1).encode())
    assert busy.wait(10.0)  # the callback holds the worker
    for v in (2, 3, 4):
        session.put("asv/a/map/occupancy", _grid(v).encode())
    session.put("asv/b/map/occupancy", _grid(9).encode())
    session.put("asv/c/map/occupancy", b"not msgpack")
    assert wait_for(lambda: sub.stats.superseded >= 2, 5.0)  # a's 2 and 3
    release.set()
    assert wait_for(lambda: sub.stats.dropped_bad == 1 and len(got) == 3, 5.0), got
    assert sorted(got[1:]) == [("a", "map/occupancy", 4), ("b", "map/occupancy", 9)]
    assert sub.stats.received == 3 and sub.stats.superseded == 2
