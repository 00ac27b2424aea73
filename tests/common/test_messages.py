"""Tests of common.messages: round trips, wire format, validation of malformed payloads."""

import copy
import dataclasses
import math
import sys
import types
from collections import Counter
from collections.abc import Callable
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from common.messages import (
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    TOPIC_TYPES,
    CameraImage,
    ControlCmd,
    DecodeError,
    DepthImage,
    ExecutorCommand,
    ExecutorEvent,
    ExecutorState,
    GlobalPath,
    Health,
    LocalPath,
    Message,
    MessageError,
    MissionOrigin,
    OccupancyGrid,
    Odom,
    ReplanRequest,
    Reply,
    SimFault,
    SimTruth,
    SonarDepth,
    SonarObstacles,
    SonarScan,
    Thrust,
    VehicleCommand,
    VehicleStatus,
    Waterline,
    type_for_topic,
)

STAMP = 1234.5
NAN = float("nan")
INF = float("inf")

# --- valid samples (explicit stamps, arrays already of the declared dtypes) ------------------

SAMPLES: dict[type[Message], Callable[[], Message]] = {
    MissionOrigin: lambda: MissionOrigin(stamp=STAMP, lat0=46.52, lon0=6.57, alt0=372.0),
    Odom: lambda: Odom(
        stamp=STAMP,
        lat=46.52,
        lon=6.57,
        x=12.5,
        y=-3.25,
        yaw=1.5,
        v=0.8,
        omega=-0.1,
        fix_ok=True,
        hdop=0.9,
    ),
    VehicleStatus: lambda: VehicleStatus(
        stamp=STAMP, armed=True, mode="MANUAL", battery_v=15.2, battery_pct=81.0, link_ok=True
    ),
    VehicleCommand: lambda: VehicleCommand(stamp=STAMP, op="servo", channel=9, pwm=1500),
    Thrust: lambda: Thrust(stamp=STAMP, left=0.5, right=-1.0),
    ControlCmd: lambda: ControlCmd(stamp=STAMP, v=1.2, omega=0.05),
    CameraImage: lambda: CameraImage(
        stamp=STAMP,
        jpeg=b"\xff\xd8\xff\xe0fakejpeg\xff\xd9",
        width=640,
        height=360,
        fx=500.0,
        fy=501.0,
        cx=320.0,
        cy=180.0,
        baseline_m=0.12,
    ),
    DepthImage: lambda: DepthImage(
        stamp=STAMP, depth=np.array([[1.5, NAN, 3.0], [0.0, 10.25, NAN]], dtype="<f2")
    ),
    Waterline: lambda: Waterline(
        stamp=STAMP,
        rows=np.array([200, 201, -1, 180], dtype="<i4"),
        state=np.array([0, 0, 2, 1], dtype="u1"),
        points=np.array(
            [[5.0, 1.0, 0.0], [5.5, 0.5, 0.0], [NAN, NAN, NAN], [NAN, NAN, NAN]], dtype="<f4"
        ),
    ),
    SonarScan: lambda: SonarScan(
        stamp=STAMP, angle=-0.5, range_m=20.0, intensities=np.array([0, 10, 255, 3, 7], "u1")
    ),
    SonarObstacles: lambda: SonarObstacles(
        stamp=STAMP,
        points=np.array([[3.0, 1.0], [4.0, -0.5], [10.0, 2.0]], dtype="<f4"),
        clear_angles=np.array([-0.25, 0.5], dtype="<f4"),
        clear_range_m=8.0,
    ),
    SonarDepth: lambda: SonarDepth(stamp=STAMP, depth_m=4.2, confidence=93),
    OccupancyGrid: lambda: OccupancyGrid(
        stamp=STAMP,
        origin_x=-10.0,
        origin_y=-5.0,
        resolution=0.5,
        width=3,
        height=2,
        prob=np.array([[0, 128, 255], [10, 20, 30]], dtype="u1"),
    ),
    GlobalPath: lambda: GlobalPath(
        stamp=STAMP,
        action_id="a7",
        points=np.array([[0.0, 0.0], [10.0, 5.0], [20.0, 5.5]]),
        speed_hint=1.0,
        goal_tolerance_m=2.0,
        edge_id=-1,
    ),
    ExecutorState: lambda: ExecutorState(
        stamp=STAMP,
        policy_node="or12",
        phase="attempting",
        visited=[3, 5],
        edges=["A", "T", "U"],
        timer_left_s=42.5,
        last_event="edge 1 traversable",
    ),
    ExecutorEvent: lambda: ExecutorEvent(
        stamp=STAMP,
        kind="edge_decided",
        text="edge 2 blocked",
        data={
            "edge": 2,
            "p": 0.25,
            "cost": INF,
            "tags": ["a", None, True],
            "raw": b"\x00\x01",
            "nested": {"k": [1.5, -2]},
        },
    ),
    LocalPath: lambda: LocalPath(
        stamp=STAMP, points=np.array([[0.0, 0.0], [1.0, 0.5]]), feasible=True, cost=1.118
    ),
    ReplanRequest: lambda: ReplanRequest(stamp=STAMP, reason="evasive manoeuvre"),
    Health: lambda: Health(
        stamp=STAMP,
        status="degraded",
        message="camera late",
        loop_hz=9.5,
        counters={"rx": 120, "dropped": 0},
        latency_ms=12.0,
    ),
    SimTruth: lambda: SimTruth(
        stamp=STAMP, x=1.0, y=2.0, yaw=-3.0, v=0.7, collisions=1, in_contact=False
    ),
    SimFault: lambda: SimFault(stamp=STAMP, kind="gps_outage", duration_s=20.0),
    Reply: lambda: Reply(stamp=STAMP, ok=True),
    ExecutorCommand: lambda: ExecutorCommand(stamp=STAMP, op="skip", target_id=2),
}

VARIANTS: list[Message] = [
    VehicleCommand(stamp=STAMP, op="mode", mode="HOLD"),
    VehicleCommand(stamp=STAMP, op="arm"),
    Reply(stamp=STAMP, ok=False, error="not armed"),
    LocalPath(stamp=STAMP, points=np.zeros((0, 2)), feasible=False, cost=INF),
    SonarScan(stamp=STAMP, angle=0.0, range_m=1.0, intensities=np.zeros(0, "u1")),
    SonarObstacles(
        stamp=STAMP,
        points=np.zeros((0, 2), "<f4"),
        clear_angles=np.zeros(0, "<f4"),
        clear_range_m=0.0,
    ),
    ExecutorState(
        stamp=STAMP,
        policy_node="",
        phase="idle",
        visited=[],
        edges=[],
        timer_left_s=0.0,
        last_event="",
    ),
    ExecutorEvent(stamp=STAMP, kind="k", text="", data={}),
    Health(stamp=STAMP, status="ok", message="", loop_hz=0.0, counters={}, latency_ms=0.0),
]


def assert_same(a: Message, b: Message) -> None:
    """Field-by-field equality, independent of Message.__eq__ (NaN-aware for arrays)."""
    assert type(a) is type(b)
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert isinstance(y, np.ndarray), f.name
            assert (y.dtype, y.shape) == (x.dtype, x.shape), f.name
            np.testing.assert_array_equal(x, y, err_msg=f.name)
        elif isinstance(x, float) and math.isnan(x):
            assert isinstance(y, float) and math.isnan(y), f.name
        else:
            assert type(y) is type(x) and y == x, f.name


def wire(cls: type[Message]) -> dict[str, Any]:
    return copy.deepcopy(SAMPLES[cls]().to_dict())


# --- round trips -----------------------------------------------------------------------------


def test_samples_cover_every_message_class() -> None:
    assert set(SAMPLES) == set(MESSAGE_TYPES) == set(Message.__subclasses__())


@pytest.mark.parametrize("cls", list(SAMPLES), ids=lambda c: c.__name__)
def test_round_trip(cls: type[Message]) -> None:
    msg = SAMPLES[cls]()
    back = cls.decode(msg.encode())
    assert_same(back, msg)
    assert back == msg
    assert cls.from_dict(msg.to_dict()) == msg


@pytest.mark.parametrize("msg", VARIANTS, ids=lambda m: type(m).__name__)
def test_round_trip_variants(msg: Message) -> None:
    assert_same(type(msg).decode(msg.encode()), msg)


def test_equality_sees_array_and_scalar_differences() -> None:
    a, b = SAMPLES[Waterline](), SAMPLES[Waterline]()
    assert a == b
    b.points[0, 0] = 9.0
    assert a != b
    assert SAMPLES[Odom]() != dataclasses.replace(SAMPLES[Odom](), yaw=1.25)
    assert SAMPLES[Thrust]() != SAMPLES[ControlCmd]()


def test_decoded_arrays_are_writable_and_little_endian() -> None:
    back = Waterline.decode(SAMPLES[Waterline]().encode())
    for name, dtype in (("rows", "<i4"), ("state", "u1"), ("points", "<f4")):
        a = getattr(back, name)
        assert a.dtype == np.dtype(dtype)
        assert a.flags.writeable
    back.points[0, 0] = 1.0  # does not raise


def test_wire_form_of_arrays_and_envelope() -> None:
    depth = np.array([[1.5, NAN, 3.0], [0.0, 10.25, NAN]], dtype="<f2")
    d = DepthImage(stamp=7.25, depth=depth.astype(np.float64)).to_dict()
    assert d["v"] == SCHEMA_VERSION == 1
    assert d["stamp"] == 7.25
    assert d["depth"] == {"dtype": "<f2", "shape": [2, 3], "data": depth.tobytes()}
    assert set(d) == {"v", "stamp", "depth"}


def test_decodes_a_hand_built_payload() -> None:
    points = np.array([[1, 2, 3], [4, 5, 6]], dtype="<f4")
    payload = msgpack.packb(
        {
            "v": 1,
            "stamp": 3,  # int accepted for a float field
            "rows": {"dtype": "<i4", "shape": [2], "data": b"\x05\x00\x00\x00\xff\xff\xff\xff"},
            "state": {"dtype": "|u1", "shape": [2], "data": b"\x00\x02"},
            "points": {"dtype": "<f4", "shape": [2, 3], "data": points.tobytes()},
        }
    )
    msg = Waterline.decode(payload)
    assert msg.stamp == 3.0 and type(msg.stamp) is float
    assert msg.rows.tolist() == [5, -1]
    assert msg.state.tolist() == [0, 2]
    assert msg.points.tolist() == [[1, 2, 3], [4, 5, 6]]


def test_speed_fields_travel_as_speed_not_v() -> None:
    for cls in (Odom, ControlCmd, SimTruth):
        d = SAMPLES[cls]().to_dict()
        assert d["v"] == SCHEMA_VERSION
        assert d["speed"] == SAMPLES[cls]().v


def test_optional_fields_travel_as_none() -> None:
    d = VehicleCommand(stamp=STAMP, op="arm").to_dict()
    assert d == {"v": 1, "stamp": STAMP, "op": "arm", "mode": None, "channel": None, "pwm": None}
    assert Reply(stamp=STAMP, ok=True).to_dict() == {
        "v": 1,
        "stamp": STAMP,
        "ok": True,
        "error": None,
    }


def test_encode_casts_lists_and_compatible_dtypes() -> None:
    msg = Waterline(
        stamp=STAMP,
        rows=[3, 4, 5],
        state=np.array([0, 1, 2], dtype=np.int64),
        points=[[1.0, 2.0, 3.0], [NAN, NAN, NAN], [0.5, 0.25, 0.0]],
    )
    back = Waterline.decode(msg.encode())
    assert back.rows.dtype == np.dtype("<i4") and back.rows.tolist() == [3, 4, 5]
    assert back.state.dtype == np.dtype("u1") and back.state.tolist() == [0, 1, 2]
    assert back.points.dtype == np.dtype("<f4")
    np.testing.assert_array_equal(back.points, np.array(msg.points, dtype=np.float32))
    grid = OccupancyGrid(
        stamp=STAMP, origin_x=0, origin_y=0, resolution=1, width=2, height=1, prob=[[0, 255]]
    )
    assert OccupancyGrid.decode(grid.encode()).prob.tolist() == [[0, 255]]
    big_endian = np.array([[1.0, 2.0]], dtype=">f8")
    path = LocalPath(stamp=STAMP, points=big_endian, feasible=True, cost=1)
    assert LocalPath.decode(path.encode()).points.tolist() == [[1.0, 2.0]]


def test_default_stamp_comes_from_clock(monkeypatch: pytest.MonkeyPatch) -> None:
    try:
        from common import clock
    except ImportError:  # clock not written yet: stand in for it
        clock = types.ModuleType("common.clock")
        monkeypatch.setitem(sys.modules, "common.clock", clock)
        clock.now = lambda: 0.0  # type: ignore[attr-defined]
    monkeypatch.setattr(clock, "now", lambda: 777.25)
    assert Thrust(left=0, right=0).stamp == 777.25
    assert Reply(ok=True).stamp == 777.25


def test_class_vars_follow_the_design_table() -> None:
    sensor = {"camera/left", "camera/right", "camera/depth", "sonar/scan", "map/occupancy"}
    for pattern, cls in TOPIC_TYPES.items():
        want = (
            "sensor" if pattern in sensor else "realtime" if pattern == "control/thrust" else None
        )
        assert cls.QOS == (want or "reliable"), pattern
        assert cls.TOPIC in (pattern, None)
    assert CameraImage.TOPIC is None and Health.TOPIC is None and Reply.TOPIC is None
    assert Reply.QOS == "reliable"


# --- registry --------------------------------------------------------------------------------

DESIGN_KEYS = {
    "mission/origin": MissionOrigin,
    "nav/odom": Odom,
    "vehicle/status": VehicleStatus,
    "vehicle/command": VehicleCommand,
    "control/thrust": Thrust,
    "control/cmd": ControlCmd,
    "camera/left": CameraImage,
    "camera/right": CameraImage,
    "camera/depth": DepthImage,
    "perception/waterline": Waterline,
    "sonar/scan": SonarScan,
    "sonar/obstacles": SonarObstacles,
    "sonar/depth": SonarDepth,
    "map/occupancy": OccupancyGrid,
    "executor/global_path": GlobalPath,
    "executor/state": ExecutorState,
    "executor/events": ExecutorEvent,
    "executor/command": ExecutorCommand,
    "planner/local_path": LocalPath,
    "planner/replan": ReplanRequest,
    "health/*": Health,
    "sim/truth": SimTruth,
    "sim/fault": SimFault,  # not in DESIGN: the simulator's fault drill (architecture.md)
}


def test_topic_types_match_design_table() -> None:
    assert TOPIC_TYPES == DESIGN_KEYS


@pytest.mark.parametrize(
    ("suffix", "cls"),
    [
        ("health/planner", Health),
        ("health/vehicle", Health),
        ("camera/right", CameraImage),
        ("camera/left", CameraImage),
        ("nav/odom", Odom),
        ("planner/replan", ReplanRequest),
        ("nope", None),
        ("health/a/b", None),
        ("health", None),
        ("health/", None),
        ("nav/odom/x", None),
        ("camera/center", None),
        ("", None),
    ],
)
def test_type_for_topic(suffix: str, cls: type[Message] | None) -> None:
    assert type_for_topic(suffix) is cls


# --- malformed payloads ----------------------------------------------------------------------

Mutation = Callable[[dict[str, Any]], Any]


def put(path: str, value: Any) -> Mutation:
    """Set ``path`` ("key" or "key.sub") in the wire dict."""

    def mutate(d: dict[str, Any]) -> dict[str, Any]:
        *parents, last = path.split(".")
        target = d
        for p in parents:
            target = target[p]
        target[last] = value
        return d

    return mutate


def drop(path: str) -> Mutation:
    def mutate(d: dict[str, Any]) -> dict[str, Any]:
        *parents, last = path.split(".")
        target = d
        for p in parents:
            target = target[p]
        del target[last]
        return d

    return mutate


def put_array(key: str, a: np.ndarray, dtype: str | None = None) -> Mutation:
    """Replace an array with a hand-built wire form of ``a``."""
    return put(key, {"dtype": dtype or a.dtype.str, "shape": list(a.shape), "data": a.tobytes()})


def truncate(key: str, by: int = 1) -> Mutation:
    return lambda d: put(f"{key}.data", d[key]["data"][:-by])(d)


def extend(key: str) -> Mutation:
    return lambda d: put(f"{key}.data", d[key]["data"] + b"\x00")(d)


def raw(payload: bytes) -> Mutation:
    return lambda d: payload


def edit(**changes: Any) -> Mutation:
    return lambda d: {**d, **changes}


def case(family: str, cls: type[Message], mutate: Mutation, field: str, label: str) -> Any:
    return pytest.param(family, cls, mutate, field, id=f"{family}:{cls.__name__}:{label}")


F32_W4x3 = np.array([[1, 2, 3]] * 4, dtype="<f4")

CASES = [
    # nav/vehicle
    case("nav", Odom, put("yaw", NAN), "yaw", "nan"),
    case("nav", Odom, put("x", INF), "x", "inf"),
    case("nav", Odom, put("y", -INF), "y", "-inf"),
    case("nav", Odom, put("lat", 90.5), "lat", "lat>90"),
    case("nav", Odom, put("lon", -180.5), "lon", "lon<-180"),
    case("nav", Odom, put("fix_ok", 1), "fix_ok", "int-for-bool"),
    case("nav", Odom, put("hdop", True), "hdop", "bool-for-float"),
    case("nav", Odom, put("hdop", -0.5), "hdop", "negative-hdop"),
    case("nav", Odom, drop("omega"), "omega", "missing"),
    case("nav", Odom, put("heading", 1.0), "heading", "extra-key"),
    case("nav", Odom, put("speed", "fast"), "speed", "str-for-float"),
    case("nav", Odom, drop("speed"), "speed", "missing-speed"),
    case("nav", Odom, put("v", 2), "v", "wrong-version"),
    case("nav", Odom, drop("v"), "v", "missing-version"),
    case("nav", Odom, put("v", True), "v", "bool-version"),
    case("nav", Odom, put("v", 1.0), "v", "float-version"),
    case("nav", Odom, raw(msgpack.packb([1, 2, 3])), "<payload>", "not-a-map"),
    case("nav", Odom, raw(b"\xc1\x00garbage"), "<payload>", "garbage"),
    case("nav", Odom, raw(b""), "<payload>", "empty"),
    case("nav", MissionOrigin, put("lon0", 181.0), "lon0", "lon0>180"),
    case("nav", MissionOrigin, put("alt0", NAN), "alt0", "alt-nan"),
    case("nav", VehicleStatus, put("battery_pct", 100.5), "battery_pct", "pct>100"),
    case("nav", VehicleStatus, put("battery_pct", -1), "battery_pct", "pct<0"),
    case("nav", VehicleStatus, put("mode", None), "mode", "none-mode"),
    case("nav", VehicleStatus, put("stamp", NAN), "stamp", "stamp-nan"),
    case("nav", VehicleStatus, drop("stamp"), "stamp", "stamp-missing"),
    case("nav", VehicleStatus, put("link_ok", "yes"), "link_ok", "str-for-bool"),
    # control
    case("control", Thrust, put("left", 1.5), "left", "left>1"),
    case("control", Thrust, put("right", -1.01), "right", "right<-1"),
    case("control", Thrust, put("left", NAN), "left", "nan"),
    case("control", Thrust, put("right", INF), "right", "inf"),
    case("control", Thrust, put("right", "0.5"), "right", "str"),
    case("control", Thrust, put("left", True), "left", "bool"),
    case("control", Thrust, drop("left"), "left", "missing"),
    case("control", Thrust, put("gain", 1.0), "gain", "extra-key"),
    case("control", Thrust, drop("stamp"), "stamp", "missing-stamp"),
    case("control", ControlCmd, put("speed", INF), "speed", "speed-inf"),
    case("control", ControlCmd, drop("omega"), "omega", "missing"),
    case("control", ControlCmd, put("omega", [1.0]), "omega", "list-for-float"),
    case("control", ControlCmd, put("v", "1"), "v", "str-version"),
    case("control", ControlCmd, lambda d: msgpack.packb(d)[:-1], "<payload>", "truncated"),
    case("control", ControlCmd, lambda d: msgpack.packb(d) + b"\x00", "<payload>", "trailing"),
    # camera
    case("camera", CameraImage, put("jpeg", "not bytes"), "jpeg", "str-for-bytes"),
    case("camera", CameraImage, put("width", 0), "width", "zero-width"),
    case("camera", CameraImage, put("height", -5), "height", "negative-height"),
    case("camera", CameraImage, put("width", 640.0), "width", "float-for-int"),
    case("camera", CameraImage, put("width", True), "width", "bool-for-int"),
    case("camera", CameraImage, put("fx", NAN), "fx", "nan-fx"),
    case("camera", CameraImage, put("fy", 0.0), "fy", "zero-fy"),
    case("camera", CameraImage, put("cx", INF), "cx", "inf-cx"),
    case("camera", CameraImage, drop("baseline_m"), "baseline_m", "missing"),
    case("camera", CameraImage, put("exposure", 3), "exposure", "extra-key"),
    case("camera", DepthImage, put("depth.dtype", "<f4"), "depth", "wrong-dtype"),
    case("camera", DepthImage, put("depth.dtype", ">f2"), "depth", "big-endian"),
    case("camera", DepthImage, put("depth.dtype", "nonsense"), "depth", "bad-dtype-string"),
    case("camera", DepthImage, put("depth.dtype", 23), "depth", "dtype-not-str"),
    case("camera", DepthImage, put("depth.shape", [6]), "depth", "wrong-ndim"),
    case("camera", DepthImage, put("depth.shape", [3, -2]), "depth", "negative-dim"),
    case("camera", DepthImage, put("depth.shape", [2.0, 3.0]), "depth", "float-dims"),
    case("camera", DepthImage, truncate("depth"), "depth", "truncated-data"),
    case("camera", DepthImage, extend("depth"), "depth", "long-data"),
    case("camera", DepthImage, put_array("depth", np.array([[1, INF]], "<f2")), "depth", "+inf"),
    case("camera", DepthImage, put_array("depth", np.array([[-INF, 1]], "<f2")), "depth", "-inf"),
    case("camera", DepthImage, put_array("depth", np.array([[-1, 1]], "<f2")), "depth", "negative"),
    case("camera", DepthImage, put("depth", b"\x00\x00"), "depth", "bytes-not-map"),
    case("camera", DepthImage, drop("depth.shape"), "depth", "missing-shape"),
    case("camera", DepthImage, put("depth.order", "C"), "depth", "extra-array-key"),
    case("camera", DepthImage, put("depth.data", "text"), "depth", "data-not-bytes"),
    # perception
    case("perception", Waterline, put("rows.dtype", "<i8"), "rows", "rows-int64"),
    case("perception", Waterline, put("rows.shape", [4, 1]), "rows", "rows-2d"),
    case("perception", Waterline, put("rows.shape", [True]), "rows", "bool-dim"),
    case("perception", Waterline, truncate("rows"), "rows", "rows-truncated"),
    case("perception", Waterline, put("state.data", b"\x00\x01\x03\x00"), "state", "state-3"),
    case(
        "perception",
        Waterline,
        put_array("state", np.array([0, 1, 2], "u1")),
        "state",
        "state-W-mismatch",
    ),
    case("perception", Waterline, put("state.shape", ["4"]), "state", "str-dim"),
    case("perception", Waterline, put("state.data", "\x00\x00\x00\x00"), "state", "str-data"),
    case(
        "perception",
        Waterline,
        put_array("points", np.zeros((4, 2), "<f4")),
        "points",
        "points-Wx2",
    ),
    case(
        "perception",
        Waterline,
        put_array("points", np.zeros((5, 3), "<f4")),
        "points",
        "points-W-mismatch",
    ),
    case(
        "perception",
        Waterline,
        put_array("points", np.where(np.eye(4, 3) > 0, INF, F32_W4x3).astype("<f4")),
        "points",
        "points-inf",
    ),
    case("perception", Waterline, put_array("points", F32_W4x3.astype("<f8")), "points", "f64"),
    case("perception", Waterline, drop("points"), "points", "missing"),
    case("perception", Waterline, put("mask", b""), "mask", "extra-key"),
    case("perception", Waterline, put("rows", [200, 201, -1, 180]), "rows", "list-not-wire"),
    # sonar
    case("sonar", SonarScan, put("range_m", 0.0), "range_m", "zero-range"),
    case("sonar", SonarScan, put("range_m", -1), "range_m", "negative-range"),
    case("sonar", SonarScan, put("angle", NAN), "angle", "nan-angle"),
    case("sonar", SonarScan, put("intensities.dtype", "<u2"), "intensities", "u16"),
    case("sonar", SonarScan, put("intensities.shape", [1, 5]), "intensities", "2d"),
    case("sonar", SonarScan, truncate("intensities"), "intensities", "truncated"),
    case("sonar", SonarScan, put("gain", 3), "gain", "extra-key"),
    case(
        "sonar",
        SonarObstacles,
        put_array("points", np.zeros((3, 3), "<f4")),
        "points",
        "points-nx3",
    ),
    case(
        "sonar",
        SonarObstacles,
        put_array("points", np.array([[1, NAN]], "<f4")),
        "points",
        "points-nan",
    ),
    case(
        "sonar",
        SonarObstacles,
        put_array("clear_angles", np.array([INF], "<f4")),
        "clear_angles",
        "angles-inf",
    ),
    case("sonar", SonarObstacles, drop("clear_range_m"), "clear_range_m", "missing"),
    case("sonar", SonarDepth, put("confidence", 101), "confidence", "confidence>100"),
    case("sonar", SonarDepth, put("confidence", -1), "confidence", "confidence<0"),
    case("sonar", SonarDepth, put("confidence", 50.5), "confidence", "float-for-int"),
    case("sonar", SonarDepth, put("confidence", True), "confidence", "bool-for-int"),
    case("sonar", SonarDepth, put("depth_m", -0.1), "depth_m", "negative-depth"),
    # map
    case("map", OccupancyGrid, put("resolution", 0.0), "resolution", "zero-res"),
    case("map", OccupancyGrid, put("resolution", -0.5), "resolution", "negative-res"),
    case("map", OccupancyGrid, put("resolution", NAN), "resolution", "nan-res"),
    case("map", OccupancyGrid, put("width", 0), "width", "zero-width"),
    case("map", OccupancyGrid, put("height", 2.0), "height", "float-height"),
    case("map", OccupancyGrid, put("height", 3), "prob", "height-mismatch"),
    case("map", OccupancyGrid, put("width", 2), "prob", "width-mismatch"),
    case("map", OccupancyGrid, put("prob.shape", [3, 2]), "prob", "transposed"),
    case("map", OccupancyGrid, put("prob.dtype", "|i1"), "prob", "int8"),
    case("map", OccupancyGrid, truncate("prob"), "prob", "truncated"),
    case("map", OccupancyGrid, extend("prob"), "prob", "long-data"),
    case("map", OccupancyGrid, put("origin_x", INF), "origin_x", "inf-origin"),
    case("map", OccupancyGrid, drop("prob"), "prob", "missing"),
    case("map", OccupancyGrid, put("frame", "enu"), "frame", "extra-key"),
    case("map", OccupancyGrid, put("v", 0), "v", "version-0"),
    # executor
    case("executor", GlobalPath, put("edge_id", -2), "edge_id", "edge<-1"),
    case("executor", GlobalPath, put("edge_id", True), "edge_id", "bool-edge"),
    case("executor", GlobalPath, put("edge_id", 1.0), "edge_id", "float-edge"),
    case("executor", GlobalPath, put_array("points", np.zeros((3, 3))), "points", "points-nx3"),
    case(
        "executor",
        GlobalPath,
        put_array("points", np.zeros((3, 2), "<f4")),
        "points",
        "points-f32",
    ),
    case(
        "executor",
        GlobalPath,
        put_array("points", np.array([[0.0, NAN]])),
        "points",
        "points-nan",
    ),
    case("executor", GlobalPath, put("action_id", 5), "action_id", "int-action"),
    case("executor", GlobalPath, put("speed_hint", -1.0), "speed_hint", "negative-speed"),
    case("executor", ExecutorState, put("phase", "flying"), "phase", "bad-phase"),
    case("executor", ExecutorState, put("phase", None), "phase", "none-phase"),
    case("executor", ExecutorState, put("edges", ["A", "X"]), "edges[1]", "bad-edge"),
    case("executor", ExecutorState, put("edges", "ATU"), "edges", "str-edges"),
    case("executor", ExecutorState, put("visited", [0, "1"]), "visited[1]", "str-target"),
    case("executor", ExecutorState, put("visited", [0, -1]), "visited[1]", "negative-target"),
    case("executor", ExecutorState, put("visited", [True]), "visited[0]", "bool-target"),
    case("executor", ExecutorState, put("timer_left_s", -1.0), "timer_left_s", "negative"),
    case("executor", ExecutorState, put("timer_left_s", INF), "timer_left_s", "inf"),
    case("executor", ExecutorEvent, put("data", [1, 2]), "data", "list-data"),
    case(
        "executor",
        ExecutorEvent,
        put("data", {"blob": msgpack.ExtType(5, b"x")}),
        "data.blob",
        "ext-type",
    ),
    case("executor", ExecutorEvent, put("data", {b"k": 1}), "data", "bytes-key"),
    case("executor", ExecutorEvent, drop("kind"), "kind", "missing"),
    # planner
    case("planner", LocalPath, put("cost", NAN), "cost", "nan-cost"),
    case("planner", LocalPath, put("cost", -INF), "cost", "-inf-cost"),
    case("planner", LocalPath, put("cost", -1.0), "cost", "negative-cost"),
    case("planner", LocalPath, put("feasible", "yes"), "feasible", "str-bool"),
    case("planner", LocalPath, put("feasible", 0), "feasible", "int-bool"),
    case("planner", LocalPath, put("points.shape", [4]), "points", "1d"),
    case("planner", LocalPath, put_array("points", np.array([[0, INF]])), "points", "points-inf"),
    case("planner", LocalPath, put("points.dtype", "<i8"), "points", "int-points"),
    case("planner", LocalPath, truncate("points", 8), "points", "truncated"),
    case("planner", LocalPath, drop("cost"), "cost", "missing"),
    case("planner", LocalPath, put("nodes", 10), "nodes", "extra-key"),
    case("planner", LocalPath, put("points", [[0.0, 0.0]]), "points", "list-not-wire"),
    case("planner", ReplanRequest, put("reason", None), "reason", "none-reason"),
    # health/sim
    case("health", Health, put("status", "meh"), "status", "bad-status"),
    case("health", Health, put("status", "OK"), "status", "case-matters"),
    case("health", Health, put("loop_hz", -1.0), "loop_hz", "negative-hz"),
    case("health", Health, put("latency_ms", NAN), "latency_ms", "nan-latency"),
    case("health", Health, put("counters", {"rx": 1.5}), "counters.rx", "float-counter"),
    case("health", Health, put("counters", {"rx": True}), "counters.rx", "bool-counter"),
    case("health", Health, put("counters", {"rx": -1}), "counters.rx", "negative-counter"),
    case("health", Health, put("counters", [1]), "counters", "list-counters"),
    case("health", Health, put("counters", {b"rx": 1}), "counters", "bytes-key"),
    case("health", Health, drop("message"), "message", "missing"),
    case("health", SimTruth, put("collisions", -1), "collisions", "negative-collisions"),
    case("health", SimTruth, put("in_contact", 1), "in_contact", "int-bool"),
    case("health", SimTruth, put("speed", NAN), "speed", "nan-speed"),
    case("health", SimTruth, put("vx", 0.0), "vx", "extra-key"),
    case("request", SimFault, put("kind", "meteor"), "kind", "bad-fault-kind"),
    case("request", SimFault, put("duration_s", 0.0), "duration_s", "zero-fault-duration"),
    # reply/requests
    case("request", VehicleCommand, put("op", "launch"), "op", "bad-op"),
    case("request", VehicleCommand, edit(op="mode"), "mode", "mode-without-mode"),
    case("request", VehicleCommand, edit(op="mode", mode="AUTO"), "mode", "bad-mode"),
    case("request", VehicleCommand, put("pwm", None), "pwm", "servo-without-pwm"),
    case("request", VehicleCommand, put("channel", None), "channel", "servo-without-channel"),
    case("request", VehicleCommand, put("pwm", 2500), "pwm", "pwm>2200"),
    case("request", VehicleCommand, put("pwm", 799), "pwm", "pwm<800"),
    case("request", VehicleCommand, put("pwm", 1500.0), "pwm", "float-pwm"),
    case("request", VehicleCommand, put("channel", 0), "channel", "channel-0"),
    case("request", VehicleCommand, edit(op="arm", channel=None), "pwm", "arm-with-pwm"),
    case("request", VehicleCommand, drop("mode"), "mode", "missing-optional"),
    case("request", ReplanRequest, drop("reason"), "reason", "missing"),
    case("request", ReplanRequest, put("reason", 3), "reason", "int-reason"),
    case("request", Reply, put("ok", "true"), "ok", "str-ok"),
    case("request", Reply, put("ok", False), "error", "failure-without-error"),
    case("request", Reply, put("error", "oops"), "error", "success-with-error"),
    case("request", Reply, edit(ok=False, error=5), "error", "int-error"),
    case("request", Reply, put("result", 1), "result", "extra-key"),
    case("request", Reply, drop("v"), "v", "missing-version"),
    case("request", Reply, raw(msgpack.packb("ok")), "<payload>", "str-payload"),
]


def test_every_family_has_ten_malformed_cases() -> None:
    counts = Counter(p.values[0] for p in CASES)
    families = {"nav", "control", "camera", "perception", "sonar", "map"}
    families |= {"executor", "planner", "health", "request"}
    assert set(counts) == families
    assert min(counts.values()) >= 10, counts


@pytest.mark.parametrize(("family", "cls", "mutate", "field"), CASES)
def test_malformed_payload(family: str, cls: type[Message], mutate: Mutation, field: str) -> None:
    out = mutate(wire(cls))
    payload = out if isinstance(out, bytes) else msgpack.packb(out)
    with pytest.raises(DecodeError) as info:
        cls.decode(payload)
    assert info.value.field == field
    assert str(info.value).startswith(f"{cls.__name__}.{field}: ")


def test_error_text_and_hierarchy() -> None:
    bad = msgpack.packb(put("yaw", NAN)(wire(Odom)))
    with pytest.raises(DecodeError) as info:
        Odom.decode(bad)
    assert str(info.value) == "Odom.yaw: must be finite, got nan"
    assert isinstance(info.value, MessageError) and isinstance(info.value, ValueError)
    with pytest.raises(DecodeError) as info:
        Odom.from_dict([1, 2])
    assert info.value.field == "<payload>"


def test_int_is_accepted_and_converted_for_float_fields() -> None:
    msg = Odom.decode(msgpack.packb(put("x", 3)(wire(Odom))))
    assert msg.x == 3.0 and type(msg.x) is float


# --- invalid messages on encode --------------------------------------------------------------


def _w(**kw: Any) -> Waterline:
    base = {"stamp": STAMP, "rows": [1, 2], "state": [0, 1], "points": np.zeros((2, 3))}
    return Waterline(**{**base, **kw})


ENCODE_CASES = [
    (lambda: dataclasses.replace(SAMPLES[Odom](), yaw=NAN), "yaw"),
    (lambda: dataclasses.replace(SAMPLES[Odom](), v=INF), "speed"),
    (lambda: dataclasses.replace(SAMPLES[Odom](), fix_ok=None), "fix_ok"),
    (lambda: Thrust(stamp=STAMP, left=2.0, right=0.0), "left"),
    (lambda: _w(state=[0.0, 1.0]), "state"),  # float → uint8 is not a same-kind cast
    (lambda: _w(state=[0, 256]), "state"),  # does not fit uint8
    (lambda: _w(state=[0, 3]), "state"),  # not a state value
    (lambda: _w(rows=np.array([True, False])), "rows"),
    (lambda: _w(rows=[1, 2, 3]), "state"),
    (lambda: _w(points=[[1, 2], [3, 4]]), "points"),
    (lambda: _w(points=[[1, 2, 3], [4, 5]]), "points"),  # ragged
    (lambda: _w(points=np.full((2, 3), 1e39)), "points"),  # overflows float32 to inf
    (lambda: _w(stamp=NAN), "stamp"),
    (lambda: dataclasses.replace(SAMPLES[OccupancyGrid](), height=3), "prob"),
    (lambda: VehicleCommand(stamp=STAMP, op="mode"), "mode"),
    (lambda: VehicleCommand(stamp=STAMP, op="servo", channel=1), "pwm"),
    (lambda: Reply(stamp=STAMP, ok=False), "error"),
    (lambda: ExecutorEvent(stamp=STAMP, kind="k", text="t", data={"x": object()}), "data.x"),
    (lambda: ExecutorEvent(stamp=STAMP, kind="k", text="t", data={"x": [2**64]}), "data.x[0]"),
    (lambda: dataclasses.replace(SAMPLES[Health](), counters={"rx": -1}), "counters.rx"),
    (lambda: dataclasses.replace(SAMPLES[ExecutorState](), edges=["T", "?"]), "edges[1]"),
]


@pytest.mark.parametrize(("make", "field"), ENCODE_CASES)
def test_encoding_invalid_message_raises_message_error(
    make: Callable[[], Message], field: str
) -> None:
    msg = make()
    for op in (msg.encode, msg.to_dict, msg.validate):
        with pytest.raises(MessageError) as info:
            op()
        assert type(info.value) is MessageError
        assert info.value.field == field


def test_validate_passes_valid_messages() -> None:
    for make in SAMPLES.values():
        assert make().validate() is None


# --- property-based --------------------------------------------------------------------------

finite = st.floats(allow_nan=False, allow_infinity=False)


@given(
    lat=st.floats(-90, 90),
    lon=st.floats(-180, 180),
    x=finite,
    y=finite,
    yaw=finite,
    v=finite,
    omega=st.integers(-(2**53), 2**53) | finite,
    fix_ok=st.booleans(),
    hdop=st.floats(0, 1e6),
    stamp=finite,
)
def test_odom_round_trip_property(**kw: Any) -> None:
    msg = Odom(**kw)
    back = Odom.decode(msg.encode())
    for name, value in kw.items():
        assert getattr(back, name) == value
        assert type(getattr(back, name)) is (bool if name == "fix_ok" else float)


@given(
    status=st.sampled_from(["ok", "degraded", "failed"]),
    message=st.text(),
    loop_hz=st.floats(0, 1e9),
    counters=st.dictionaries(st.text(), st.integers(0, 2**64 - 1)),
    latency_ms=st.floats(0, 1e9),
)
def test_health_round_trip_property(**kw: Any) -> None:
    back = Health.decode(Health(stamp=STAMP, **kw).encode())
    assert {k: getattr(back, k) for k in kw} == kw


@given(
    st.integers(0, 12).flatmap(
        lambda w: st.tuples(
            hnp.arrays("<i4", w),
            hnp.arrays("u1", w, elements=st.integers(0, 2)),
            hnp.arrays("<f4", (w, 3), elements=st.floats(width=32, allow_infinity=False)),
        )
    )
)
def test_waterline_round_trip_property(arrays: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    rows, state, points = arrays
    back = Waterline.decode(Waterline(stamp=0.0, rows=rows, state=state, points=points).encode())
    np.testing.assert_array_equal(back.rows, rows)
    np.testing.assert_array_equal(back.state, state)
    np.testing.assert_array_equal(back.points, points)  # NaN == NaN here


@settings(max_examples=300)
@given(data=st.binary(max_size=64), cls=st.sampled_from(list(SAMPLES)))
def test_random_bytes_only_raise_decode_error(data: bytes, cls: type[Message]) -> None:
    try:
        cls.decode(data)
    except DecodeError:
        pass


msgpack_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**63), 2**64 - 1)
    | st.floats()
    | st.text()
    | st.binary(),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(), inner, max_size=3),
    max_leaves=10,
)


@settings(max_examples=300)
@given(st.data(), st.sampled_from(list(SAMPLES)), msgpack_values)
def test_random_field_values_only_raise_decode_error(
    data: st.DataObject, cls: type[Message], value: Any
) -> None:
    d = wire(cls)
    key = data.draw(st.sampled_from(sorted(d)))
    d[key] = value
    try:
        msg = cls.decode(msgpack.packb(d))
    except DecodeError as e:
        assert e.field.split(".")[0].split("[")[0] in set(d) | {"<payload>"}
    else:
        msg.validate()
