"""Typed bus messages: one class per topic of the DESIGN "Bus" table, plus request/reply types.

Source: DESIGN "Bus" (the topic table: fields, units, ranges, QoS). Only the definitions
live here. The engine they are built on (the ``Message`` base class, field specs
``num``/``arr``, validation, the msgpack wire format with ``v`` = ``SCHEMA_VERSION`` and
``stamp``, numpy array packing, ``MessageError``/``DecodeError``) is :mod:`common.schema`;
its public names are re-exported, so ``from common.messages import X`` works for them too.

The fields named ``v`` (forward speed) in :class:`Odom`, :class:`ControlCmd` and
:class:`SimTruth` travel under the key ``"speed"``: ``"v"`` is the schema version on every
payload. Error ``field`` names are wire keys, so ``"v"`` always means the version.
"""

import functools
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import numpy as np

from common.schema import (
    SCHEMA_VERSION,
    Arr,
    DecodeError,
    Finite,
    Message,
    MessageError,
    Num,
    Qos,
    arr,
    num,
)

__all__ = [
    "MESSAGE_TYPES",
    "SCHEMA_VERSION",
    "TOPIC_TYPES",
    "Arr",
    "CameraImage",
    "ControlCmd",
    "DecodeError",
    "DepthImage",
    "ExecutorCommand",
    "ExecutorEvent",
    "ExecutorState",
    "Finite",
    "GlobalPath",
    "Health",
    "LocalPath",
    "Message",
    "MessageError",
    "MissionOrigin",
    "Num",
    "OccupancyGrid",
    "Odom",
    "Qos",
    "ReplanRequest",
    "Reply",
    "SimTruth",
    "SonarDepth",
    "SonarObstacles",
    "SonarScan",
    "Thrust",
    "VehicleCommand",
    "VehicleStatus",
    "Waterline",
    "arr",
    "num",
    "type_for_topic",
]


@dataclass(kw_only=True)
class MissionOrigin(Message):
    """ENU origin of the mission, latched (republished at 1 Hz).

    lat0, lon0: WGS84 degrees. alt0: metres, height above the WGS84 ellipsoid.
    """

    TOPIC = "mission/origin"
    lat0: float = num(-90, 90)
    lon0: float = num(-180, 180)
    alt0: float = num()


@dataclass(kw_only=True)
class Odom(Message):
    """Vehicle pose and speed.

    lat, lon: WGS84 degrees. x, y: ENU metres about the mission origin. yaw: rad, ENU,
    0 = east, CCW positive, wrapped to (-pi, pi]. v: m/s forward (body x; wire key "speed").
    omega: rad/s, CCW positive. fix_ok: GNSS fix usable. hdop: horizontal dilution (unitless).
    """

    TOPIC = "nav/odom"
    lat: float = num(-90, 90)
    lon: float = num(-180, 180)
    x: float
    y: float
    yaw: float
    v: float = num(key="speed")
    omega: float
    fix_ok: bool
    hdop: float = num(ge=0)


@dataclass(kw_only=True)
class VehicleStatus(Message):
    """Autopilot status.

    armed: motors armed. mode: autopilot mode name (e.g. "MANUAL", "HOLD"). battery_v: volts.
    battery_pct: percent, 0..100. link_ok: MAVLink heartbeats arriving.
    """

    TOPIC = "vehicle/status"
    armed: bool
    mode: str
    battery_v: float = num(ge=0)
    battery_pct: float = num(0, 100)
    link_ok: bool


@dataclass(kw_only=True)
class VehicleCommand(Message):
    """Request to the vehicle bridge (queryable; answered with :class:`Reply`).

    op: "arm" | "disarm" | "mode" | "servo". mode: "MANUAL" | "HOLD", set iff op == "mode".
    channel: servo output number (1-based), pwm: microseconds 800..2200, both set iff
    op == "servo".
    """

    TOPIC = "vehicle/command"
    PRESENT_WHEN = {"mode": ("op", "mode"), "channel": ("op", "servo"), "pwm": ("op", "servo")}
    op: Literal["arm", "disarm", "mode", "servo"]
    mode: Literal["MANUAL", "HOLD"] | None = None
    channel: int | None = num(1, 32, default=None)
    pwm: int | None = num(800, 2200, default=None)


@dataclass(kw_only=True)
class Thrust(Message):
    """Normalised thrust of the left and right thrusters, -1 (full reverse) .. 1 (full ahead)."""

    TOPIC = "control/thrust"
    QOS = "realtime"
    left: float = num(-1, 1)
    right: float = num(-1, 1)


@dataclass(kw_only=True)
class ControlCmd(Message):
    """The MPC's first command: v m/s forward (wire key "speed"), omega rad/s CCW."""

    TOPIC = "control/cmd"
    v: float = num(key="speed")
    omega: float


@dataclass(kw_only=True)
class CameraImage(Message):
    """One camera frame (used on ``camera/left`` and ``camera/right``).

    jpeg: JPEG-encoded image. width, height: pixels. fx, fy, cx, cy: pinhole intrinsics in
    pixels (optical frame x right, y down, z forward). baseline_m: stereo baseline, metres.
    """

    QOS = "sensor"
    jpeg: bytes
    width: int = num(gt=0)
    height: int = num(gt=0)
    fx: float = num(gt=0)
    fy: float = num(gt=0)
    cx: float
    cy: float
    baseline_m: float = num(ge=0)


INTRINSICS = ("width", "height", "fx", "fy", "cx", "cy", "baseline_m")
"""The intrinsics fields of a :class:`CameraImage`."""


def intrinsics_of(camera: object) -> dict[str, float | int]:
    """The :data:`INTRINSICS` fields read off ``camera`` (any object with those attributes:
    a rendered rig, a rectifier), for ``CameraImage(jpeg=..., **intrinsics_of(cam))``."""
    return {k: getattr(camera, k) for k in INTRINSICS}


@dataclass(kw_only=True)
class DepthImage(Message):
    """Depth in metres along the optical z axis, H×W, aligned to the left image; NaN = none."""

    TOPIC = "camera/depth"
    QOS = "sensor"
    depth: np.ndarray = arr("float16", ("H", "W"), finite="nan_ok", ge=0)


@dataclass(kw_only=True)
class Waterline(Message):
    """The waterline found in the left image, one entry per image column (W columns).

    rows: image row (pixels from the top) of the waterline per column. state: HIT (0),
    FREE (1, water up to the horizon) or INVALID (2). points: boat FLU metres (x forward,
    y left, z up) of the waterline point, NaN where not hit.
    """

    TOPIC = "perception/waterline"
    HIT: ClassVar[int] = 0
    FREE: ClassVar[int] = 1
    INVALID: ClassVar[int] = 2
    rows: np.ndarray = arr("int32", ("W",))
    state: np.ndarray = arr("uint8", ("W",), le=2)
    points: np.ndarray = arr("float32", ("W", 3), finite="nan_ok")


@dataclass(kw_only=True)
class SonarScan(Message):
    """One Ping360 ping.

    angle: rad, boat frame, CCW, 0 = bow. range_m: metres covered by the samples.
    intensities: echo strength per sample, evenly spaced from the transducer to range_m.
    """

    TOPIC = "sonar/scan"
    QOS = "sensor"
    angle: float
    range_m: float = num(gt=0)
    intensities: np.ndarray = arr("uint8", ("n",))


@dataclass(kw_only=True)
class SonarObstacles(Message):
    """Obstacles found by the sonar.

    points: n×2 boat FLU metres (x forward, y left). clear_angles: rad, boat frame, CCW,
    0 = bow: directions free of obstacles up to clear_range_m metres.
    """

    TOPIC = "sonar/obstacles"
    points: np.ndarray = arr("float32", ("n", 2))
    clear_angles: np.ndarray = arr("float32", ("m",))
    clear_range_m: float = num(ge=0)


@dataclass(kw_only=True)
class SonarDepth(Message):
    """Water depth under the Ping1D: depth_m metres, confidence percent 0..100."""

    TOPIC = "sonar/depth"
    depth_m: float = num(ge=0)
    confidence: int = num(0, 100)


@dataclass(kw_only=True)
class OccupancyGrid(Message):
    """Rolling occupancy grid.

    origin_x, origin_y: ENU metres of the outer corner of cell [0, 0]. resolution: metres per
    cell. width, height: cells. prob: height×width, row = +y (north), col = +x (east);
    FREE (0) .. OCCUPIED (255), UNKNOWN = 128.
    """

    TOPIC = "map/occupancy"
    QOS = "sensor"
    FREE: ClassVar[int] = 0
    UNKNOWN: ClassVar[int] = 128
    OCCUPIED: ClassVar[int] = 255
    origin_x: float
    origin_y: float
    resolution: float = num(gt=0)
    width: int = num(gt=0)
    height: int = num(gt=0)
    prob: np.ndarray = arr("uint8", ("height", "width"))


@dataclass(kw_only=True)
class GlobalPath(Message):
    """The path of the executor's current action.

    action_id: policy action id. points: n×2 ENU metres. speed_hint: m/s. goal_tolerance_m:
    metres. edge_id: id of the stochastic edge being attempted, or -1.
    """

    TOPIC = "executor/global_path"
    action_id: str
    points: np.ndarray = arr("float64", ("n", 2))
    speed_hint: float = num(ge=0)
    goal_tolerance_m: float = num(ge=0)
    edge_id: int = num(ge=-1)


@dataclass(kw_only=True)
class ExecutorState(Message):
    """Where the executor is in the policy.

    policy_node: id of the current policy node. phase: see the Literal. visited: target node
    ids. edges: per stochastic edge id, "A" (ambiguous, unknown), "T" (traversable) or "U"
    (untraversable). timer_left_s: seconds left on the current attempt. last_event: text.
    paused: an operator pause is in force (DESIGN's table has no such field; the phase stays
    what it was, so the dashboard needs it to say "paused").
    """

    TOPIC = "executor/state"
    policy_node: str
    phase: Literal["idle", "moving", "attempting", "sampling", "returning", "done", "aborted"]
    visited: list[int] = num(ge=0)
    edges: list[Literal["A", "T", "U"]]
    timer_left_s: float = num(ge=0)
    last_event: str
    paused: bool = False


@dataclass(kw_only=True)
class ExecutorEvent(Message):
    """An append-only mission event: kind, human text, and msgpack-able data (any floats)."""

    TOPIC = "executor/events"
    kind: str
    text: str
    data: dict[str, Any]


@dataclass(kw_only=True)
class ExecutorCommand(Message):
    """An operator command to the executor (queryable; answered with :class:`Reply`).

    op: "load" | "start" | "pause" | "resume" | "abort" | "skip" | "force". path: the policy
    file, set iff op == "load". target_id: graph node id of the target, set iff op ==
    "skip". outcome: "T" or "U" for the current attempt, set iff op == "force".
    """

    TOPIC = "executor/command"
    PRESENT_WHEN = {
        "path": ("op", "load"),
        "target_id": ("op", "skip"),
        "outcome": ("op", "force"),
    }
    op: Literal["load", "start", "pause", "resume", "abort", "skip", "force"]
    path: str | None = None
    target_id: int | None = num(ge=0, default=None)
    outcome: Literal["T", "U"] | None = None


@dataclass(kw_only=True)
class LocalPath(Message):
    """The planner's path: points n×2 ENU metres; cost metres, +inf when infeasible."""

    TOPIC = "planner/local_path"
    points: np.ndarray = arr("float64", ("n", 2))
    feasible: bool
    cost: float = num(ge=0, finite="inf_ok")


@dataclass(kw_only=True)
class ReplanRequest(Message):
    """Ask the planner to replan now (queryable; answered with :class:`Reply`)."""

    TOPIC = "planner/replan"
    reason: str


@dataclass(kw_only=True)
class Health(Message):
    """Service health on ``health/<service>``.

    status: "ok" | "degraded" | "failed". message: text. loop_hz: achieved loop rate, Hz.
    counters: name → count (>= 0). latency_ms: processing latency, milliseconds.
    """

    status: Literal["ok", "degraded", "failed"]
    message: str
    loop_hz: float = num(ge=0)
    counters: dict[str, int] = num(ge=0)
    latency_ms: float = num(ge=0)


@dataclass(kw_only=True)
class SimTruth(Message):
    """Simulator ground truth: x, y ENU metres; yaw rad (ENU, CCW); v m/s forward (wire key
    "speed"); collisions: count since start; in_contact: touching an obstacle or shore now."""

    TOPIC = "sim/truth"
    x: float
    y: float
    yaw: float
    v: float = num(key="speed")
    collisions: int = num(ge=0)
    in_contact: bool


@dataclass(kw_only=True)
class SimFault(Message):
    """Request to the simulator (queryable ``sim/fault``; answered with :class:`Reply`): switch
    fault ``kind`` (``sim.scenario.FAULT_KINDS``: link_loss, sonar_dropout, echo_dropout,
    gps_outage, sonar_spikes) on now for ``duration_s`` simulator seconds, as a scenario's
    ``[[fault]]`` timed at the moment the request arrives. For tests and fault drills only:
    no onboard service serves or calls it."""

    TOPIC = "sim/fault"
    kind: Literal["link_loss", "sonar_dropout", "echo_dropout", "gps_outage", "sonar_spikes"]
    duration_s: float = num(gt=0, le=3600)


@dataclass(kw_only=True)
class Reply(Message):
    """Answer of a queryable: ok, and error text exactly when not ok."""

    PRESENT_WHEN = {"error": ("ok", False)}
    ok: bool
    error: str | None = None


# --- registry --------------------------------------------------------------------------------

MESSAGE_TYPES: tuple[type[Message], ...] = (
    MissionOrigin,
    Odom,
    VehicleStatus,
    VehicleCommand,
    Thrust,
    ControlCmd,
    CameraImage,
    DepthImage,
    Waterline,
    SonarScan,
    SonarObstacles,
    SonarDepth,
    OccupancyGrid,
    GlobalPath,
    ExecutorState,
    ExecutorEvent,
    ExecutorCommand,
    LocalPath,
    ReplanRequest,
    Health,
    SimTruth,
    SimFault,
    Reply,
)

# Key suffix (under asv/<vehicle>/) → type; "*" matches exactly one key segment.
TOPIC_TYPES: dict[str, type[Message]] = {
    **{c.TOPIC: c for c in MESSAGE_TYPES if c.TOPIC is not None},
    "camera/left": CameraImage,
    "camera/right": CameraImage,
    "health/*": Health,
}


@functools.lru_cache(maxsize=4096)
def type_for_topic(suffix: str) -> type[Message] | None:
    """The message type of a key suffix such as "nav/odom" or "health/planner", else None.

    Cached: the registry is fixed at import, and this runs on every publish and sample.
    """
    parts = suffix.split("/")
    for pattern, cls in TOPIC_TYPES.items():
        pat = pattern.split("/")
        if len(pat) == len(parts) and all(
            p == s or (p == "*" and s != "") for p, s in zip(pat, parts, strict=True)
        ):
            return cls
    return None
