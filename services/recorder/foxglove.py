"""A recorded log as Foxglove's well-known schemas, JSON-encoded: what Foxglove draws with no
plugin (``asv log export FILE --foxglove -o OUT.mcap``).

Pure: :func:`convert` takes the records of a log (:class:`services.recorder.mcapfile.Record`,
msgpack payloads as sent) and yields :class:`FoxgloveMessage` objects (topic, schema name,
times, a JSON-able dict); :func:`schemas` gives the JSON Schema of each schema name. The CLI
(:mod:`services.recorder.cli`) writes them into an MCAP (message encoding ``json``, schema
encoding ``jsonschema``, zstd chunks).

Source: Foxglove's message schemas (https://docs.foxglove.dev/docs/sdk/schemas, generated
JSON Schemas in github.com/foxglove/foxglove-sdk ``schemas/jsonschema``, MIT licence). The
schemas below are written out from those definitions (field names, types, enums, the
``{sec, nsec}`` time, bytes as base64 strings with ``contentEncoding: base64``, every field
required as the generated files have it); they are a specification, not copied code.

Mapping (topics keep the log's Zenoh keys ``asv/<vehicle>/<suffix>``; the original msgpack
channels are left out):

=============================  =========================  ===================================
log channel                    Foxglove schema            notes
=============================  =========================  ===================================
``nav/odom``                   ``foxglove.LocationFix``   the Map panel; ``frame_id``
                                                          ``base_link``; covariance from hdop
``nav/odom``                   ``foxglove.FrameTransform`` on ``asv/<v>/tf``: ``enu`` →
                                                          ``base_link`` (x, y, yaw)
``camera/left``, ``/right``    ``foxglove.CompressedImage`` JPEG, ``format`` ``jpeg``
``map/occupancy``              ``foxglove.Grid``          uint8 ``occupancy`` field
``planner/local_path``         ``foxglove.SceneUpdate``   entity ``local_path``: a line strip
``executor/global_path``       ``foxglove.SceneUpdate``   entity ``global_path``
``executor/events``            ``foxglove.Log``           name ``executor``
``health/<service>``           ``foxglove.Log``           status changes only
(``--policy``)                 ``foxglove.SceneUpdate``   ``asv/<v>/mission/graph``: edges,
                                                          targets, names, once at the start
=============================  =========================  ===================================

Frames: ``enu`` is the fixed frame (ENU metres about the mission origin, z up) of the grid,
the paths and the graph; ``base_link`` is the boat (FLU, at the GPS antenna), placed by the
``asv/<v>/tf`` transforms; camera images are in ``camera_left`` / ``camera_right`` (no
transform is published for those: the Image panel needs none).

Position covariance from ``hdop``: the horizontal standard deviation per axis is taken as
``hdop * UERE_M / sqrt(2)`` (``UERE_M`` = 3 m, a typical single-frequency GNSS user
equivalent range error; HDOP times UERE is the horizontal 2-D RMS error, split evenly over
east and north), the vertical one as ``VDOP_OVER_HDOP`` = 1.5 times the horizontal 2-D RMS;
the diagonal covariance (m²) is sent with type ``APPROXIMATED`` (1). A fix with ``fix_ok``
false is sent with zero covariance and type ``UNKNOWN`` (0).

Timestamps: every ``timestamp`` is the message's own ``stamp`` (common.clock seconds; the
record's log time when the stamp is negative) as ``{sec, nsec}``; the MCAP log and publish
times are the record's.
"""

from __future__ import annotations

import base64
import json
import math
from collections import Counter
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from common.messages import (
    CameraImage,
    ExecutorEvent,
    GlobalPath,
    Health,
    LocalPath,
    OccupancyGrid,
    Odom,
)
from services.recorder.summary import decode_message, message_type

UERE_M = 3.0
"""User equivalent range error (m) the position covariance assumes (module docstring)."""
VDOP_OVER_HDOP = 1.5
"""Vertical over horizontal dilution assumed for the ``up`` variance."""

FIXED_FRAME = "enu"
BOAT_FRAME = "base_link"
TF_SUFFIX = "tf"
GRAPH_SUFFIX = "mission/graph"

LOCATION_FIX = "foxglove.LocationFix"
COMPRESSED_IMAGE = "foxglove.CompressedImage"
GRID = "foxglove.Grid"
SCENE_UPDATE = "foxglove.SceneUpdate"
FRAME_TRANSFORM = "foxglove.FrameTransform"
LOG = "foxglove.Log"

# Foxglove enums
COVARIANCE_UNKNOWN, COVARIANCE_APPROXIMATED = 0, 1
LINE_STRIP, LINE_LOOP, LINE_LIST = 0, 1, 2
UINT8 = 1
LOG_INFO, LOG_WARNING, LOG_ERROR = 2, 3, 4

WARNING_KINDS = ("edge_blocked", "abort", "aborted", "refused", "sample_unconfirmed", "collision")
"""Executor event kinds logged at WARNING (kinds ending in ``_error`` are ERROR)."""


# --------------------------------------------------------------------------- JSON Schemas


def _obj(title: str | None, props: Mapping[str, Any], description: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    if title:
        out["title"] = title
    if description:
        out["description"] = description
    out["type"] = "object"
    out["properties"] = dict(props)
    out["required"] = list(props)
    return out


def _num(description: str = "") -> dict[str, Any]:
    return {"type": "number", **({"description": description} if description else {})}


def _str(description: str = "") -> dict[str, Any]:
    return {"type": "string", **({"description": description} if description else {})}


def _bool() -> dict[str, Any]:
    return {"type": "boolean"}


def _bytes() -> dict[str, Any]:
    return {"type": "string", "contentEncoding": "base64"}


def _uint() -> dict[str, Any]:
    return {"type": "integer", "minimum": 0}


def _array(items: Mapping[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": dict(items)}


def _enum(title: str, values: Sequence[tuple[str, int]]) -> dict[str, Any]:
    return {"title": title, "oneOf": [{"title": n, "const": v} for n, v in values]}


def _time() -> dict[str, Any]:
    # Foxglove's time: not "required" inside (as its generated schemas have it)
    return {
        "type": "object",
        "title": "time",
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
        },
    }


def _duration() -> dict[str, Any]:
    return {
        "type": "object",
        "title": "duration",
        "properties": {
            "sec": {"type": "integer"},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
        },
    }


def _vector3() -> dict[str, Any]:
    return _obj("foxglove.Vector3", {"x": _num(), "y": _num(), "z": _num()})


def _vector2() -> dict[str, Any]:
    return _obj("foxglove.Vector2", {"x": _num(), "y": _num()})


def _point3() -> dict[str, Any]:
    return _obj("foxglove.Point3", {"x": _num(), "y": _num(), "z": _num()})


def _quaternion() -> dict[str, Any]:
    return _obj("foxglove.Quaternion", {"x": _num(), "y": _num(), "z": _num(), "w": _num()})


def _pose() -> dict[str, Any]:
    return _obj("foxglove.Pose", {"position": _vector3(), "orientation": _quaternion()})


def _color() -> dict[str, Any]:
    return _obj("foxglove.Color", {"r": _num(), "g": _num(), "b": _num(), "a": _num()})


def _scene_entity() -> dict[str, Any]:
    arrow = _obj(
        "foxglove.ArrowPrimitive",
        {
            "pose": _pose(),
            "shaft_length": _num(),
            "shaft_diameter": _num(),
            "head_length": _num(),
            "head_diameter": _num(),
            "color": _color(),
        },
    )
    cube = _obj("foxglove.CubePrimitive", {"pose": _pose(), "size": _vector3(), "color": _color()})
    sphere = _obj(
        "foxglove.SpherePrimitive", {"pose": _pose(), "size": _vector3(), "color": _color()}
    )
    cylinder = _obj(
        "foxglove.CylinderPrimitive",
        {
            "pose": _pose(),
            "size": _vector3(),
            "bottom_scale": _num(),
            "top_scale": _num(),
            "color": _color(),
        },
    )
    line = _obj(
        "foxglove.LinePrimitive",
        {
            "type": _enum(
                "foxglove.LineType",
                [("LINE_STRIP", LINE_STRIP), ("LINE_LOOP", LINE_LOOP), ("LINE_LIST", LINE_LIST)],
            ),
            "pose": _pose(),
            "thickness": _num(),
            "scale_invariant": _bool(),
            "points": _array(_point3()),
            "color": _color(),
            "colors": _array(_color()),
            "indices": _array(_uint()),
        },
    )
    triangles = _obj(
        "foxglove.TriangleListPrimitive",
        {
            "pose": _pose(),
            "points": _array(_point3()),
            "color": _color(),
            "colors": _array(_color()),
            "indices": _array(_uint()),
        },
    )
    text = _obj(
        "foxglove.TextPrimitive",
        {
            "pose": _pose(),
            "billboard": _bool(),
            "font_size": _num(),
            "scale_invariant": _bool(),
            "color": _color(),
            "text": _str(),
        },
    )
    model = _obj(
        "foxglove.ModelPrimitive",
        {
            "pose": _pose(),
            "scale": _vector3(),
            "color": _color(),
            "override_color": _bool(),
            "url": _str(),
            "media_type": _str(),
            "data": _bytes(),
        },
    )
    return _obj(
        "foxglove.SceneEntity",
        {
            "timestamp": _time(),
            "frame_id": _str(),
            "id": _str(),
            "lifetime": _duration(),
            "frame_locked": _bool(),
            "metadata": _array(_obj("foxglove.KeyValuePair", {"key": _str(), "value": _str()})),
            "arrows": _array(arrow),
            "cubes": _array(cube),
            "spheres": _array(sphere),
            "cylinders": _array(cylinder),
            "lines": _array(line),
            "triangles": _array(triangles),
            "texts": _array(text),
            "models": _array(model),
        },
    )


def schemas() -> dict[str, dict[str, Any]]:
    """Foxglove schema name → its JSON Schema (module docstring), for every schema the export
    uses. A fresh copy each call."""
    location = _obj(
        LOCATION_FIX,
        {
            "timestamp": _time(),
            "frame_id": _str(),
            "latitude": _num("Latitude in degrees"),
            "longitude": _num("Longitude in degrees"),
            "altitude": _num("Altitude in meters"),
            "position_covariance": {
                "type": "array",
                "items": {"type": "number"},
                "minItems": 9,
                "maxItems": 9,
                "description": "Position covariance (m^2), ENU, row-major",
            },
            "position_covariance_type": _enum(
                "foxglove.PositionCovarianceType",
                [("UNKNOWN", 0), ("APPROXIMATED", 1), ("DIAGONAL_KNOWN", 2), ("KNOWN", 3)],
            ),
            "color": _color(),
        },
        "A navigation satellite fix for any Global Navigation Satellite System",
    )
    image = _obj(
        COMPRESSED_IMAGE,
        {"timestamp": _time(), "frame_id": _str(), "data": _bytes(), "format": _str()},
        "A compressed image",
    )
    field = _obj(
        "foxglove.PackedElementField",
        {
            "name": _str(),
            "offset": _uint(),
            "type": _enum(
                "foxglove.NumericType",
                [
                    ("UNKNOWN", 0),
                    ("UINT8", 1),
                    ("INT8", 2),
                    ("UINT16", 3),
                    ("INT16", 4),
                    ("UINT32", 5),
                    ("INT32", 6),
                    ("FLOAT32", 7),
                    ("FLOAT64", 8),
                ],
            ),
        },
    )
    grid = _obj(
        GRID,
        {
            "timestamp": _time(),
            "frame_id": _str(),
            "pose": _pose(),
            "column_count": _uint(),
            "cell_size": _vector2(),
            "row_stride": _uint(),
            "cell_stride": _uint(),
            "fields": _array(field),
            "data": _bytes(),
        },
        "A 2D grid of data",
    )
    deletion = _obj(
        "foxglove.SceneEntityDeletion",
        {
            "timestamp": _time(),
            "type": _enum("foxglove.SceneEntityDeletionType", [("MATCHING_ID", 0), ("ALL", 1)]),
            "id": _str(),
        },
    )
    scene = _obj(
        SCENE_UPDATE,
        {"deletions": _array(deletion), "entities": _array(_scene_entity())},
        "An update to the entities displayed in a 3D scene",
    )
    tf = _obj(
        FRAME_TRANSFORM,
        {
            "timestamp": _time(),
            "parent_frame_id": _str(),
            "child_frame_id": _str(),
            "translation": _vector3(),
            "rotation": _quaternion(),
        },
        "A transform between two reference frames in 3D space",
    )
    log = _obj(
        LOG,
        {
            "timestamp": _time(),
            "level": _enum(
                "foxglove.LogLevel",
                [
                    ("UNKNOWN", 0),
                    ("DEBUG", 1),
                    ("INFO", 2),
                    ("WARNING", 3),
                    ("ERROR", 4),
                    ("FATAL", 5),
                ],
            ),
            "message": _str(),
            "name": _str(),
            "file": _str(),
            "line": _uint(),
        },
        "A log message",
    )
    out = {s["title"]: s for s in (location, image, grid, scene, tf, log)}
    for s in out.values():
        s["$comment"] = "Written from Foxglove's schema definitions (foxglove-sdk, MIT)"
    return out


def schema_bytes(name: str) -> bytes:
    """The JSON Schema of ``name`` as the bytes an MCAP Schema record holds."""
    return json.dumps(schemas()[name], separators=(",", ":")).encode("utf-8")


# --------------------------------------------------------------------------- messages


@dataclass(frozen=True)
class FoxgloveMessage:
    """One message of the export: ``topic``, Foxglove ``schema_name``, the record's times (ns)
    and ``message`` (a JSON-able dict valid against ``schemas()[schema_name]``)."""

    topic: str
    schema_name: str
    log_time_ns: int
    publish_time_ns: int
    message: dict[str, Any]

    def encode(self) -> bytes:
        """The message as compact UTF-8 JSON (NaN/inf refused: JSON has none)."""
        return json.dumps(self.message, separators=(",", ":"), allow_nan=False).encode("utf-8")


def stamp_time(stamp: float, fallback_ns: int) -> dict[str, int]:
    """Clock seconds as Foxglove's ``{sec, nsec}`` (``fallback_ns`` when ``stamp`` is negative
    or not finite)."""
    if math.isfinite(stamp) and stamp >= 0:
        ns = round(stamp * 1e9)
    else:
        ns = max(0, int(fallback_ns))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _v3(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> dict[str, float]:
    return {"x": float(x), "y": float(y), "z": float(z)}


def _identity() -> dict[str, dict[str, float]]:
    return {"position": _v3(), "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def _rgba(r: float, g: float, b: float, a: float = 1.0) -> dict[str, float]:
    return {"r": r, "g": g, "b": b, "a": a}


def yaw_quaternion(yaw: float) -> dict[str, float]:
    """The unit quaternion of a rotation by ``yaw`` rad about +z (ENU, CCW)."""
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2.0), "w": math.cos(yaw / 2.0)}


def position_covariance(odom: Odom) -> tuple[list[float], int]:
    """The ENU position covariance (9 floats, m², row-major) and its Foxglove type for a fix
    (module docstring: from ``hdop``)."""
    if not odom.fix_ok:
        return [0.0] * 9, COVARIANCE_UNKNOWN
    h = odom.hdop * UERE_M  # horizontal 2-D RMS, m
    var_en = h * h / 2.0
    var_u = (VDOP_OVER_HDOP * h) ** 2
    return [var_en, 0.0, 0.0, 0.0, var_en, 0.0, 0.0, 0.0, var_u], COVARIANCE_APPROXIMATED


def location_fix(odom: Odom, log_time_ns: int) -> dict[str, Any]:
    """``foxglove.LocationFix`` of an odometry message (altitude 0: the boat is on the water)."""
    cov, kind = position_covariance(odom)
    return {
        "timestamp": stamp_time(odom.stamp, log_time_ns),
        "frame_id": BOAT_FRAME,
        "latitude": float(odom.lat),
        "longitude": float(odom.lon),
        "altitude": 0.0,
        "position_covariance": cov,
        "position_covariance_type": kind,
        "color": _rgba(0.12, 0.25, 0.75),
    }


def frame_transform(odom: Odom, log_time_ns: int) -> dict[str, Any]:
    """``foxglove.FrameTransform`` ``enu`` → ``base_link`` of an odometry message."""
    return {
        "timestamp": stamp_time(odom.stamp, log_time_ns),
        "parent_frame_id": FIXED_FRAME,
        "child_frame_id": BOAT_FRAME,
        "translation": _v3(odom.x, odom.y, 0.0),
        "rotation": yaw_quaternion(odom.yaw),
    }


def compressed_image(img: CameraImage, frame_id: str, log_time_ns: int) -> dict[str, Any]:
    """``foxglove.CompressedImage`` of a camera frame (JPEG bytes as base64)."""
    return {
        "timestamp": stamp_time(img.stamp, log_time_ns),
        "frame_id": frame_id,
        "data": base64.b64encode(img.jpeg).decode("ascii"),
        "format": "jpeg",
    }


def grid(g: OccupancyGrid, log_time_ns: int) -> dict[str, Any]:
    """``foxglove.Grid`` of the occupancy grid: one uint8 ``occupancy`` field (0 free .. 255
    occupied, 128 unknown), row 0 at the grid's south edge (+y rows, +x columns, as
    ``map/occupancy``), ``pose`` the outer corner of cell [0, 0] in ``enu``."""
    prob = np.ascontiguousarray(g.prob, dtype=np.uint8)
    return {
        "timestamp": stamp_time(g.stamp, log_time_ns),
        "frame_id": FIXED_FRAME,
        "pose": {
            "position": _v3(g.origin_x, g.origin_y, 0.0),
            "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
        },
        "column_count": int(g.width),
        "cell_size": {"x": float(g.resolution), "y": float(g.resolution)},
        "row_stride": int(g.width),
        "cell_stride": 1,
        "fields": [{"name": "occupancy", "offset": 0, "type": UINT8}],
        "data": base64.b64encode(prob.tobytes()).decode("ascii"),
    }


def line(
    points: np.ndarray,
    color: Mapping[str, float],
    *,
    kind: int = LINE_STRIP,
    thickness: float = 0.3,
    z: float = 0.0,
) -> dict[str, Any]:
    """A ``foxglove.LinePrimitive`` through ENU points (n×2 m) at height ``z`` m;
    ``thickness`` in metres (not scale-invariant)."""
    pts = np.asarray(points, float).reshape(-1, 2)
    return {
        "type": kind,
        "pose": _identity(),
        "thickness": float(thickness),
        "scale_invariant": False,
        "points": [_v3(x, y, z) for x, y in pts],
        "color": dict(color),
        "colors": [],
        "indices": [],
    }


def sphere(x: float, y: float, diameter: float, color: Mapping[str, float]) -> dict[str, Any]:
    """A ``foxglove.SpherePrimitive`` of ``diameter`` m centred at ENU ``(x, y, 0)``."""
    pose = _identity()
    pose["position"] = _v3(x, y, 0.0)
    return {"pose": pose, "size": _v3(diameter, diameter, diameter), "color": dict(color)}


def text(x: float, y: float, label: str, color: Mapping[str, float]) -> dict[str, Any]:
    """A billboard ``foxglove.TextPrimitive`` (14 px) at ENU ``(x, y, 2 m)``."""
    pose = _identity()
    pose["position"] = _v3(x, y, 2.0)
    return {
        "pose": pose,
        "billboard": True,
        "font_size": 14.0,
        "scale_invariant": True,
        "color": dict(color),
        "text": label,
    }


def entity(
    entity_id: str,
    timestamp: Mapping[str, int],
    *,
    lines: Sequence[Mapping[str, Any]] = (),
    spheres: Sequence[Mapping[str, Any]] = (),
    texts: Sequence[Mapping[str, Any]] = (),
    metadata: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """A ``foxglove.SceneEntity`` in ``enu`` (lifetime 0: until replaced)."""
    return {
        "timestamp": dict(timestamp),
        "frame_id": FIXED_FRAME,
        "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [{"key": k, "value": str(v)} for k, v in (metadata or {}).items()],
        "arrows": [],
        "cubes": [],
        "spheres": list(spheres),
        "cylinders": [],
        "lines": list(lines),
        "triangles": [],
        "texts": list(texts),
        "models": [],
    }


def scene_update(*entities: Mapping[str, Any]) -> dict[str, Any]:
    """A ``foxglove.SceneUpdate`` adding (or replacing, by id) ``entities``."""
    return {"deletions": [], "entities": [dict(e) for e in entities]}


LOCAL_COLOUR = _rgba(0.17, 0.63, 0.17)
INFEASIBLE_COLOUR = _rgba(0.84, 0.15, 0.16)
GLOBAL_COLOUR = _rgba(0.12, 0.47, 0.71)
EDGE_COLOUR = _rgba(0.5, 0.5, 0.5, 0.8)
STOCHASTIC_COLOUR = _rgba(1.0, 0.5, 0.05)
TARGET_COLOUR = _rgba(0.84, 0.15, 0.16)


def path_update(msg: LocalPath | GlobalPath, log_time_ns: int) -> dict[str, Any]:
    """The ``foxglove.SceneUpdate`` of a local (``local_path``) or global (``global_path``)
    path: one line strip at z 0 (a one-point path, a hold, as a sphere)."""
    ts = stamp_time(msg.stamp, log_time_ns)
    pts = np.asarray(msg.points, float).reshape(-1, 2)
    if isinstance(msg, LocalPath):
        eid, colour = "local_path", LOCAL_COLOUR if msg.feasible else INFEASIBLE_COLOUR
        meta = {"feasible": str(msg.feasible).lower(), "cost_m": f"{msg.cost:.2f}"}
    else:
        eid, colour = "global_path", GLOBAL_COLOUR
        meta = {"action_id": msg.action_id, "edge_id": str(msg.edge_id)}
    if len(pts) == 1:
        return scene_update(
            entity(eid, ts, spheres=[sphere(pts[0, 0], pts[0, 1], 1.5, colour)], metadata=meta)
        )
    return scene_update(entity(eid, ts, lines=[line(pts, colour)], metadata=meta))


def graph_update(graph: Mapping[str, Any], timestamp: Mapping[str, int]) -> dict[str, Any]:
    """The ``foxglove.SceneUpdate`` of a mission graph (``*.graph.json`` / a policy's
    ``graph``, with ``xy``): deterministic edges grey and stochastic ones orange (each an entity
    of line segments; an edge's ``path`` when it has one), targets as red spheres, node names
    as labels. An empty update when the graph has no ``xy``."""
    xy = graph.get("xy")
    if not xy:
        return scene_update()
    xy = np.asarray(xy, float).reshape(-1, 2)

    def segments(edges: Iterable[Mapping[str, Any]]) -> np.ndarray:
        out = []
        for e in edges:
            p = np.asarray(e.get("path") or [xy[e["u"]], xy[e["v"]]], float).reshape(-1, 2)
            for a, b in zip(p, p[1:], strict=False):
                out += [a, b]
        return np.asarray(out, float).reshape(-1, 2)

    nodes = graph.get("nodes") or []
    targets = [int(t) for t in graph.get("targets", [])]
    names = [
        str(nodes[i].get("name") or i) if i < len(nodes) and isinstance(nodes[i], dict) else str(i)
        for i in range(len(xy))
    ]
    ents = [
        entity(
            "edges",
            timestamp,
            lines=[line(segments(graph.get("edges", [])), EDGE_COLOUR, kind=LINE_LIST)],
        ),
        entity(
            "stochastic_edges",
            timestamp,
            lines=[
                line(
                    segments(graph.get("stochastic_edges", [])),
                    STOCHASTIC_COLOUR,
                    kind=LINE_LIST,
                    thickness=0.8,
                )
            ],
        ),
        entity(
            "nodes",
            timestamp,
            spheres=[sphere(xy[t, 0], xy[t, 1], 4.0, TARGET_COLOUR) for t in targets],
            texts=[text(x, y, names[i], _rgba(1, 1, 1)) for i, (x, y) in enumerate(xy)],
        ),
    ]
    return scene_update(*ents)


def log_message(name: str, level: int, message: str, stamp: float, log_time_ns: int) -> dict:
    """A ``foxglove.Log`` line from ``name`` (no file/line: 0)."""
    return {
        "timestamp": stamp_time(stamp, log_time_ns),
        "level": level,
        "message": message,
        "name": name,
        "file": "",
        "line": 0,
    }


def event_level(kind: str) -> int:
    """The Log level of an executor event kind (``WARNING_KINDS``, ``*_error``)."""
    if kind.endswith("_error"):
        return LOG_ERROR
    return LOG_WARNING if kind in WARNING_KINDS else LOG_INFO


HEALTH_LEVEL = {"ok": LOG_INFO, "degraded": LOG_WARNING, "failed": LOG_ERROR}


def convert(
    records: Iterable[Any],  # mcapfile.Record
    *,
    graph: Mapping[str, Any] | None = None,
    stats: Counter[str] | None = None,
) -> Iterator[FoxgloveMessage]:
    """The Foxglove messages of ``records`` (module docstring's mapping), in record order.
    ``graph``: a mission graph to publish once, at the first record's time, on
    ``asv/<vehicle>/mission/graph``. ``stats`` (if given) counts per Foxglove topic what was
    written, plus ``skipped:<suffix>`` for records with no Foxglove form and
    ``undecodable:<suffix>`` for payloads that do not decode."""
    st = stats if stats is not None else Counter()
    health: dict[str, str] = {}
    graph_done = graph is None

    def out(topic: str, schema: str, rec: Any, msg: dict[str, Any]) -> FoxgloveMessage:
        st[topic] += 1
        return FoxgloveMessage(topic, schema, rec.log_time_ns, rec.publish_time_ns, msg)

    for rec in records:
        base = rec.key[: len(rec.key) - len(rec.suffix)].rstrip("/")
        if not graph_done:
            graph_done = True
            ts = stamp_time(-1.0, rec.log_time_ns)
            yield out(f"{base}/{GRAPH_SUFFIX}", SCENE_UPDATE, rec, graph_update(graph, ts))
        msg = decode_message(rec)
        t = rec.log_time_ns
        if msg is None:
            known = message_type(rec.schema_name, rec.suffix) is not None
            st[f"{'undecodable' if known else 'skipped'}:{rec.suffix}"] += 1
            continue
        if isinstance(msg, Odom):
            yield out(rec.key, LOCATION_FIX, rec, location_fix(msg, t))
            yield out(f"{base}/{TF_SUFFIX}", FRAME_TRANSFORM, rec, frame_transform(msg, t))
        elif isinstance(msg, CameraImage):
            frame = rec.suffix.replace("/", "_")
            yield out(rec.key, COMPRESSED_IMAGE, rec, compressed_image(msg, frame, t))
        elif isinstance(msg, OccupancyGrid):
            yield out(rec.key, GRID, rec, grid(msg, t))
        elif isinstance(msg, LocalPath | GlobalPath):
            yield out(rec.key, SCENE_UPDATE, rec, path_update(msg, t))
        elif isinstance(msg, ExecutorEvent):
            lm = log_message(
                "executor", event_level(msg.kind), f"{msg.kind}: {msg.text}", msg.stamp, t
            )
            yield out(rec.key, LOG, rec, lm)
        elif isinstance(msg, Health):
            svc = rec.suffix.split("/", 1)[-1]
            if health.get(svc) == msg.status:
                continue
            health[svc] = msg.status
            text_ = f"{msg.status}: {msg.message}" if msg.message else msg.status
            lm = log_message(svc, HEALTH_LEVEL[msg.status], text_, msg.stamp, t)
            yield out(rec.key, LOG, rec, lm)
        else:
            st[f"skipped:{rec.suffix}"] += 1
