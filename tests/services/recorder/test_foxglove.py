"""``asv log export --foxglove`` (issue 23): a recorded log (written with the recorder's
``McapLog`` from real messages) is exported, read back with the ``mcap`` library's reader, and
every message is validated against the JSON Schema its channel's schema names; the content
is checked against the fixture's messages (lat/lon, covariance from hdop, image bytes through
base64, the grid's cells, the paths' points, the transforms, the logs)."""

from __future__ import annotations

import base64
import json
import math
from pathlib import Path
from typing import Any

import cv2
import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from common.messages import (
    CameraImage,
    ExecutorEvent,
    GlobalPath,
    Health,
    LocalPath,
    OccupancyGrid,
    Odom,
    SonarDepth,
)
from services.recorder import foxglove
from services.recorder.cli import write_foxglove
from services.recorder.mcapfile import McapLog, frame_meta

T0 = 1_700_000_000.0  # s
V = "fx"
JPEG = cv2.imencode(".jpg", np.arange(8 * 8 * 3, dtype=np.uint8).reshape(8, 8, 3))[1].tobytes()
PROB = np.array([[0, 128, 255], [10, 20, 30]], dtype=np.uint8)  # 2 rows (north) x 3 cols (east)


def _odom(i: int) -> Odom:
    return Odom(
        lat=45.0 + i * 1e-5,
        lon=-75.0 - i * 2e-5,
        x=1.5 * i,
        y=-0.5 * i,
        yaw=math.pi / 2,
        v=1.0,
        omega=0.0,
        fix_ok=i != 3,  # one fix without a usable GNSS fix
        hdop=0.8,
        stamp=T0 + i,
    )


def write_fixture(path: Path) -> Path:
    """A small finished log: 5 odom fixes, a camera frame and a throttled frame's metadata,
    an occupancy grid, local and global paths (a line and a hold), events, health (ok, ok,
    degraded) and a sonar depth (no Foxglove form)."""
    img = CameraImage(
        jpeg=JPEG,
        width=8,
        height=8,
        fx=5.0,
        fy=5.0,
        cx=4.0,
        cy=4.0,
        baseline_m=0.12,
        stamp=T0 + 0.5,
    )
    msgs: list[tuple[str, float, Any]] = [("nav/odom", T0 + i, _odom(i)) for i in range(5)]
    msgs += [
        ("camera/left", T0 + 0.5, img),
        ("camera/left/meta", T0 + 0.7, None),
        (
            "map/occupancy",
            T0 + 1.0,
            OccupancyGrid(
                origin_x=-10.0,
                origin_y=-20.0,
                resolution=0.5,
                width=3,
                height=2,
                prob=PROB,
                stamp=T0 + 1.0,
            ),
        ),
        (
            "planner/local_path",
            T0 + 1.2,
            LocalPath(
                points=np.array([[0.0, 0.0], [1.0, 2.0], [3.0, 4.0]]),
                feasible=True,
                cost=5.0,
                stamp=T0 + 1.2,
            ),
        ),
        (
            "executor/global_path",
            T0 + 1.3,
            GlobalPath(
                action_id="n1/sample-2",
                points=np.array([[7.0, 8.0]]),
                speed_hint=0.0,
                goal_tolerance_m=2.0,
                edge_id=-1,
                stamp=T0 + 1.3,
            ),
        ),
        (
            "executor/events",
            T0 + 1.4,
            ExecutorEvent(kind="start", text="mission started", data={}, stamp=T0 + 1.4),
        ),
        (
            "executor/events",
            T0 + 2.4,
            ExecutorEvent(
                kind="edge_blocked",
                text="edge 0 untraversable",
                data={"edge_id": 0},
                stamp=T0 + 2.4,
            ),
        ),
        ("sonar/depth", T0 + 1.5, SonarDepth(depth_m=3.0, confidence=90, stamp=T0 + 1.5)),
    ]
    for i, st in enumerate(["ok", "ok", "degraded"]):
        h = Health(
            status=st,
            message="slow" if st != "ok" else "",
            loop_hz=1.0,
            counters={},
            latency_ms=1.0,
            stamp=T0 + 0.2 + i,
        )
        msgs.append(("health/planner", T0 + 0.2 + i, h))
    msgs.sort(key=lambda m: m[1])
    with McapLog(path, V) as log:
        for suffix, t, m in msgs:
            payload = img.encode() if m is None else m.encode()
            if m is None:
                payload = frame_meta("camera/left", payload)
            log.write(f"asv/{V}/{suffix}", payload, round(t * 1e9))
    return path


def read_back(path: Path) -> list[tuple[str, str, Any, dict[str, Any], int]]:
    """(topic, schema name, schema dict, message dict, log time) of every message."""
    out = []
    with path.open("rb") as f:
        r = make_reader(f)
        header = r.get_header()
        assert header.profile == ""
        for schema, channel, message in r.iter_messages():
            assert channel.message_encoding == "json"
            assert schema is not None and schema.encoding == "jsonschema"
            out.append(
                (
                    channel.topic,
                    schema.name,
                    json.loads(schema.data),
                    json.loads(message.data),
                    message.log_time,
                )
            )
    return out


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> list[tuple[str, str, Any, Any, int]]:
    d = tmp_path_factory.mktemp("fox")
    src = write_fixture(d / "log.mcap")
    policy = {
        "graph": {
            "n_nodes": 3,
            "start": 0,
            "targets": [2],
            "xy": [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]],
            "edges": [{"u": 0, "v": 1, "length": 10.0}],
            "stochastic_edges": [{"u": 1, "v": 2, "length": 10.0, "p_block": 0.3, "kind": "pinch"}],
            "nodes": [{"name": "dock"}, {"name": "pinch"}, {"name": "T2"}],
        }
    }
    write_foxglove(src, d / "fox.mcap", policy=policy)
    return read_back(d / "fox.mcap")


def by_topic(msgs: list[tuple[str, str, Any, Any, int]], suffix: str) -> list[Any]:
    return [m for m in msgs if m[0] == f"asv/{V}/{suffix}"]


def test_every_message_validates_against_the_schema_its_channel_names(exported: list) -> None:
    assert exported
    for topic, name, schema, msg, _t in exported:
        assert name.startswith("foxglove.") and schema["title"] == name, (topic, name)
        jsonschema.Draft202012Validator.check_schema(schema)
        jsonschema.Draft202012Validator(schema).validate(msg)


def test_schema_names_and_channels(exported: list) -> None:
    names = {(t.split("/", 2)[2], n) for t, n, *_ in exported}
    assert names == {
        ("nav/odom", "foxglove.LocationFix"),
        ("tf", "foxglove.FrameTransform"),
        ("camera/left", "foxglove.CompressedImage"),
        ("map/occupancy", "foxglove.Grid"),
        ("planner/local_path", "foxglove.SceneUpdate"),
        ("executor/global_path", "foxglove.SceneUpdate"),
        ("mission/graph", "foxglove.SceneUpdate"),
        ("executor/events", "foxglove.Log"),
        ("health/planner", "foxglove.Log"),
    }  # camera/left/meta and sonar/depth are left out


def test_the_schemas_have_foxgloves_published_fields() -> None:
    # From docs.foxglove.dev/docs/sdk/schemas (field lists), written out here independently.
    s = foxglove.schemas()
    want = {
        "foxglove.LocationFix": [
            "timestamp",
            "frame_id",
            "latitude",
            "longitude",
            "altitude",
            "position_covariance",
            "position_covariance_type",
            "color",
        ],
        "foxglove.CompressedImage": ["timestamp", "frame_id", "data", "format"],
        "foxglove.Grid": [
            "timestamp",
            "frame_id",
            "pose",
            "column_count",
            "cell_size",
            "row_stride",
            "cell_stride",
            "fields",
            "data",
        ],
        "foxglove.SceneUpdate": ["deletions", "entities"],
        "foxglove.FrameTransform": [
            "timestamp",
            "parent_frame_id",
            "child_frame_id",
            "translation",
            "rotation",
        ],
        "foxglove.Log": ["timestamp", "level", "message", "name", "file", "line"],
    }
    for name, fields in want.items():
        assert list(s[name]["properties"]) == fields, name
    assert s["foxglove.CompressedImage"]["properties"]["data"]["contentEncoding"] == "base64"
    assert s["foxglove.Grid"]["properties"]["data"]["contentEncoding"] == "base64"
    ent = s["foxglove.SceneUpdate"]["properties"]["entities"]["items"]["properties"]
    assert list(ent) == [
        "timestamp",
        "frame_id",
        "id",
        "lifetime",
        "frame_locked",
        "metadata",
        "arrows",
        "cubes",
        "spheres",
        "cylinders",
        "lines",
        "triangles",
        "texts",
        "models",
    ]
    line = ent["lines"]["items"]["properties"]
    assert list(line) == [
        "type",
        "pose",
        "thickness",
        "scale_invariant",
        "points",
        "color",
        "colors",
        "indices",
    ]
    ts = s["foxglove.LocationFix"]["properties"]["timestamp"]["properties"]
    assert set(ts) == {"sec", "nsec"} and ts["nsec"]["maximum"] == 999_999_999
    # a wrong message is refused: the schemas constrain something
    bad = {"timestamp": {"sec": 1, "nsec": 2}, "frame_id": "x", "data": 5, "format": "jpeg"}
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, s["foxglove.CompressedImage"])


def test_location_fixes_carry_the_odometry(exported: list) -> None:
    fixes = by_topic(exported, "nav/odom")
    assert len(fixes) == 5
    for i, (*_, m, t) in enumerate(fixes):
        assert m["latitude"] == 45.0 + i * 1e-5 and m["longitude"] == -75.0 - i * 2e-5
        assert m["timestamp"] == {"sec": 1_700_000_000 + i, "nsec": 0}
        assert t == round((T0 + i) * 1e9)
        assert m["frame_id"] == "base_link"
    # hdop 0.8, UERE 3 m: horizontal 2-D RMS 2.4 m → 2.88 m² per axis; up (1.5 * 2.4)² = 12.96
    cov = fixes[0][3]["position_covariance"]
    assert cov == pytest.approx([2.88, 0, 0, 0, 2.88, 0, 0, 0, 12.96])
    assert fixes[0][3]["position_covariance_type"] == 1
    assert fixes[3][3]["position_covariance_type"] == 0  # fix_ok False
    assert fixes[3][3]["position_covariance"] == [0.0] * 9


def test_transforms_place_the_boat_in_enu(exported: list) -> None:
    tfs = by_topic(exported, "tf")
    assert len(tfs) == 5
    m = tfs[2][3]
    assert (m["parent_frame_id"], m["child_frame_id"]) == ("enu", "base_link")
    assert m["translation"] == {"x": 3.0, "y": -1.0, "z": 0.0}
    q = m["rotation"]  # yaw pi/2 about z
    assert (q["x"], q["y"]) == (0.0, 0.0)
    assert q["z"] == pytest.approx(math.sqrt(0.5)) and q["w"] == pytest.approx(math.sqrt(0.5))


def test_image_bytes_round_trip_through_base64(exported: list) -> None:
    (img,) = by_topic(exported, "camera/left")
    m = img[3]
    assert base64.b64decode(m["data"]) == JPEG
    assert m["format"] == "jpeg" and m["frame_id"] == "camera_left"
    assert m["timestamp"] == {"sec": 1_700_000_000, "nsec": 500_000_000}


def test_grid_cells_pose_and_strides(exported: list) -> None:
    (g,) = by_topic(exported, "map/occupancy")
    m = g[3]
    assert m["frame_id"] == "enu"
    assert m["pose"]["position"] == {"x": -10.0, "y": -20.0, "z": 0.0}
    assert m["pose"]["orientation"] == {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
    assert (m["column_count"], m["row_stride"], m["cell_stride"]) == (3, 3, 1)
    assert m["cell_size"] == {"x": 0.5, "y": 0.5}
    assert m["fields"] == [{"name": "occupancy", "offset": 0, "type": 1}]
    assert list(base64.b64decode(m["data"])) == [0, 128, 255, 10, 20, 30]  # row 0 = south


def test_paths_as_scene_entities(exported: list) -> None:
    (lp,) = by_topic(exported, "planner/local_path")
    (ent,) = lp[3]["entities"]
    assert (ent["id"], ent["frame_id"]) == ("local_path", "enu")
    (ln,) = ent["lines"]
    assert ln["type"] == 0  # LINE_STRIP
    assert [(p["x"], p["y"]) for p in ln["points"]] == [(0, 0), (1, 2), (3, 4)]
    (gp,) = by_topic(exported, "executor/global_path")
    (ent,) = gp[3]["entities"]
    assert ent["id"] == "global_path"
    assert {"key": "action_id", "value": "n1/sample-2"} in ent["metadata"]
    (sph,) = ent["spheres"]  # a one-point path: the hold
    assert sph["pose"]["position"] == {"x": 7.0, "y": 8.0, "z": 0.0}


def test_the_policy_graph_is_published_once_first(exported: list) -> None:
    (gr,) = by_topic(exported, "mission/graph")
    assert gr[4] == min(m[4] for m in exported)
    ents = {e["id"]: e for e in gr[3]["entities"]}
    edge_pts = [(p["x"], p["y"]) for p in ents["edges"]["lines"][0]["points"]]
    assert edge_pts == [(0.0, 0.0), (10.0, 0.0)] and ents["edges"]["lines"][0]["type"] == 2
    st = [(p["x"], p["y"]) for p in ents["stochastic_edges"]["lines"][0]["points"]]
    assert st == [(10.0, 0.0), (10.0, 10.0)]
    (target,) = ents["nodes"]["spheres"]
    assert target["pose"]["position"] == {"x": 10.0, "y": 10.0, "z": 0.0}
    assert [t["text"] for t in ents["nodes"]["texts"]] == ["dock", "pinch", "T2"]


def test_events_and_health_changes_as_logs(exported: list) -> None:
    evs = [m[3] for m in by_topic(exported, "executor/events")]
    assert [(e["level"], e["message"]) for e in evs] == [
        (2, "start: mission started"),
        (3, "edge_blocked: edge 0 untraversable"),
    ]
    hs = [m[3] for m in by_topic(exported, "health/planner")]
    assert [(h["level"], h["message"], h["name"]) for h in hs] == [
        (2, "ok", "planner"),
        (3, "degraded: slow", "planner"),
    ]  # the second "ok" is no change


def test_stats_count_what_was_left_out(tmp_path: Path) -> None:
    src = write_fixture(tmp_path / "log.mcap")
    stats = write_foxglove(src, tmp_path / "out.mcap")
    assert stats[f"asv/{V}/nav/odom"] == 5 and stats[f"asv/{V}/tf"] == 5
    assert stats["skipped:sonar/depth"] == 1 and stats["skipped:camera/left/meta"] == 1
    assert f"asv/{V}/mission/graph" not in stats  # no policy: no graph


def test_stamp_time_splits_seconds_and_falls_back_to_log_time() -> None:
    assert foxglove.stamp_time(12.25, 0) == {"sec": 12, "nsec": 250_000_000}
    assert foxglove.stamp_time(-1.0, 3_000_000_007) == {"sec": 3, "nsec": 7}
    assert foxglove.stamp_time(float("nan"), 5) == {"sec": 0, "nsec": 5}
