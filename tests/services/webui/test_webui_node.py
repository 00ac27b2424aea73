"""The webui node on a memory bus, its app driven by Starlette's TestClient (no uvicorn):
every REST route from published messages, the grid and camera pictures, the tiles, the
operator token (401 and nothing on the bus without it), commands answered by fake
queryables (of this vehicle and another), the WebSocket's full then incremental pushes,
and several vehicles found from their health."""

from __future__ import annotations

import os
import stat
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient
from support.executor_policies import tiny, write_policy

from common.bus import Bus
from common.mbtiles import MBTiles
from common.messages import (
    CameraImage,
    ExecutorCommand,
    ExecutorEvent,
    ExecutorState,
    Health,
    Message,
    MissionOrigin,
    OccupancyGrid,
    Odom,
    Reply,
    VehicleCommand,
    Waterline,
)
from services.webui.auth import HEADER, TOKEN_FILE
from services.webui.node import WebuiConfig, WebuiNode


class Rig:
    """A webui node (no HTTP server) on a memory bus and a TestClient of its app."""

    def __init__(self, tmp: Path, **cfg: Any) -> None:
        self.bus = Bus.memory(vehicle="heron")
        self.changed = threading.Condition()
        self.changes = 0
        config = WebuiConfig(state_dir=str(tmp / "state"), push_hz=50.0, **cfg)
        self.node = WebuiNode(self.bus, config, serve=False)
        self.node.fleet.on_change(self._on_change)
        self.client = TestClient(self.node.app)
        self.token = self.node.token.value if self.node.token else ""

    def _on_change(self, _vehicle: str) -> None:
        with self.changed:
            self.changes += 1
            self.changed.notify_all()

    def publish(self, topic: str, msg: Message, vehicle: str = "heron") -> None:
        """Publish (on another vehicle's key when asked) and wait until the fleet took it."""
        with self.changed:
            before = self.changes
        if vehicle == self.bus.vehicle:
            self.bus.publish(topic, msg)
        else:  # another boat on the same network
            self.bus._session.put(f"asv/{vehicle}/{topic}", msg.encode())
        with self.changed:
            ok = self.changed.wait_for(lambda: self.changes > before, timeout=10.0)
        assert ok, f"the webui never took {topic} of {vehicle}"

    def close(self) -> None:
        self.client.close()
        self.node.stop()
        self.bus.close()


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    r = Rig(tmp_path)
    yield r
    r.close()


def odom(x: float, y: float, yaw: float = 0.5) -> Odom:
    return Odom(lat=43.0, lon=-79.0, x=x, y=y, yaw=yaw, v=0.8, omega=0.0, fix_ok=True, hdop=0.9)


def health(status: str = "ok", message: str = "") -> Health:
    return Health(status=status, message=message, loop_hz=10.0, counters={}, latency_ms=1.0)


def exec_state(edges: list[str], node: str = "0") -> ExecutorState:
    return ExecutorState(
        policy_node=node, phase="attempting", visited=[], edges=edges, timer_left_s=41.0,
        last_event="",
    )  # fmt: skip


# --------------------------------------------------------------------------- REST


def test_state_health_and_events_routes_show_what_was_published(rig: Rig) -> None:
    rig.publish("mission/origin", MissionOrigin(lat0=43.0, lon0=-79.0, alt0=0.0))
    rig.publish("nav/odom", odom(12.5, -3.0))
    rig.publish("health/planner", health("degraded", "no map"))
    rig.publish("executor/events", ExecutorEvent(kind="start", text="mission started", data={}))
    rig.publish("executor/events", ExecutorEvent(kind="arrived", text="at target 1", data={}))

    st = rig.client.get("/api/state").json()
    assert st["vehicle"] == "heron"
    assert (st["pose"]["x"], st["pose"]["y"], st["pose"]["yaw"]) == (12.5, -3.0, 0.5)
    assert st["origin"]["lat0"] == 43.0
    assert st["health"]["planner"]["status"] == "degraded"

    h = rig.client.get("/api/health").json()
    assert h["services"]["planner"]["message"] == "no map"
    assert h["vehicle_status"] is None

    ev = rig.client.get("/api/events").json()
    assert [e["kind"] for e in ev["events"]] == ["start", "arrived"]
    first = ev["events"][0]["seq"]
    later = rig.client.get("/api/events", params={"since": first}).json()
    assert [e["text"] for e in later["events"]] == ["at target 1"]
    assert later["last_seq"] == ev["events"][1]["seq"]


def test_unknown_vehicle_is_404_with_the_known_ones(rig: Rig) -> None:
    r = rig.client.get("/api/state", params={"vehicle": "nobody"})
    assert r.status_code == 404
    assert "nobody" in r.json()["detail"] and "heron" in r.json()["detail"]


def test_policy_is_404_until_known_then_follows_the_load_event(rig: Rig, tmp_path: Path) -> None:
    r = rig.client.get("/api/policy")
    assert r.status_code == 404 and "no policy" in r.json()["detail"]
    path = write_policy(tmp_path / "p.policy.json", tiny())
    rig.publish("executor/events", ExecutorEvent(kind="load", text="", data={"path": str(path)}))
    n = len(tiny()["graph"]["stochastic_edges"])
    rig.publish("executor/state", exec_state(["U"] + ["A"] * (n - 1), node="0"))
    pol = rig.client.get("/api/policy").json()
    assert pol["path"] == str(path) and pol["policy_revision"] == 1
    edges = pol["stochastic_edges"]
    assert (edges[0]["status"], edges[0]["colour"]) == ("U", "#e00000")
    assert all((e["status"], e["colour"]) == ("A", "#ffc800") for e in edges[1:])


def test_a_load_event_naming_an_unreadable_policy_keeps_the_shown_one(
    rig: Rig, tmp_path: Path
) -> None:
    path = write_policy(tmp_path / "p.policy.json", tiny())
    rig.publish("executor/events", ExecutorEvent(kind="load", text="", data={"path": str(path)}))
    bad = tmp_path / "broken.policy.json"
    bad.write_text("{not json")
    rig.publish("executor/events", ExecutorEvent(kind="load", text="", data={"path": str(bad)}))
    pol = rig.client.get("/api/policy").json()
    assert pol["path"] == str(path)
    rig.node.tick()
    assert rig.node.counters["policy_errors"] == 1


def test_grid_png_is_north_up_with_occupied_cells_opaque(rig: Rig) -> None:
    prob = np.full((4, 6), OccupancyGrid.UNKNOWN, dtype=np.uint8)
    prob[0, :] = OccupancyGrid.FREE  # the southern row (row = +y north)
    prob[3, 5] = OccupancyGrid.OCCUPIED  # the north-east corner cell
    grid = OccupancyGrid(origin_x=-3.0, origin_y=-2.0, resolution=1.0, width=6, height=4, prob=prob)
    assert rig.client.get("/api/grid.png").status_code == 404
    rig.publish("map/occupancy", grid)
    r = rig.client.get("/api/grid.png")
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    assert float(r.headers["X-Grid-Origin-X"]) == -3.0 and r.headers["X-Grid-Width"] == "6"
    img = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_UNCHANGED)
    assert img.shape == (4, 6, 4)
    assert tuple(img[0, 5]) == (0, 0, 0, 255)  # image top row = north: the occupied cell
    assert img[3, :, 3].max() == 0  # bottom row = south: free, transparent
    assert 0 < img[1, 1, 3] < 255  # unknown: see-through grey


def test_camera_jpg_has_the_waterline_drawn_red_at_its_rows(rig: Rig) -> None:
    h, w = 120, 160
    frame = np.full((h, w, 3), 200, dtype=np.uint8)
    ok, jpg = cv2.imencode(".jpg", frame)
    cam = CameraImage(
        jpeg=jpg.tobytes(), width=w, height=h, fx=100.0, fy=100.0, cx=80.0, cy=60.0,
        baseline_m=0.12,
    )  # fmt: skip
    rows = np.full(w, 70, dtype=np.int32)
    state = np.full(w, Waterline.HIT, dtype=np.uint8)
    state[:40] = Waterline.INVALID
    wl = Waterline(rows=rows, state=state, points=np.full((w, 3), np.nan, np.float32))
    rig.publish("camera/left", cam)
    rig.publish("perception/waterline", wl)
    r = rig.client.get("/api/camera.jpg")
    assert r.status_code == 200 and r.headers["content-type"] == "image/jpeg"
    img = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR).astype(int)
    b, g, rr = img[70, 100]
    assert rr > 180 and g < 90 and b < 90, img[70, 100]  # a hit column: red at its row
    assert abs(img[70, 10] - 200).max() < 30  # an invalid column: untouched
    assert abs(img[20, 100] - 200).max() < 30  # above the line: untouched


def test_tiles_are_served_in_xyz_order_from_the_mbtiles_file(tmp_path: Path) -> None:
    path = tmp_path / "lake.mbtiles"
    with MBTiles(path, "w") as mb:
        mb.put(3, 2, 1, b"\x89PNG tile 3/2/1")
        mb.set_metadata(format="png", minzoom=3, maxzoom=3, bounds=[-80, 40, -78, 44])
    r = Rig(tmp_path, tiles=str(path))
    try:
        got = r.client.get("/tiles/3/2/1")
        assert got.status_code == 200 and got.content == b"\x89PNG tile 3/2/1"
        assert got.headers["content-type"] == "image/png"
        assert r.client.get("/tiles/3/2/6").status_code == 404  # the TMS row of y = 1
        cfg = r.client.get("/api/config").json()
        assert cfg["tiles"]["maxzoom"] == 3 and cfg["tiles"]["bounds"] == [-80, 40, -78, 44]
    finally:
        r.close()


def test_without_a_tiles_file_tiles_are_404_and_config_says_none(rig: Rig) -> None:
    assert rig.client.get("/tiles/1/0/0").status_code == 404
    assert rig.client.get("/api/config").json()["tiles"] is None


def test_index_and_static_files_are_served(rig: Rig) -> None:
    r = rig.client.get("/")
    assert r.status_code == 200 and "<html" in r.text.lower()
    leaflet = rig.client.get("/static/vendor/leaflet/leaflet.js")
    assert leaflet.status_code == 200 and "Leaflet" in leaflet.text[:2000]


# --------------------------------------------------------------------------- token


def test_the_token_file_is_made_once_with_mode_0600(rig: Rig, tmp_path: Path) -> None:
    path = tmp_path / "state" / TOKEN_FILE
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert path.read_text().strip() == rig.token and len(rig.token) >= 32
    again = WebuiNode(Bus.memory(), WebuiConfig(state_dir=str(tmp_path / "state")), serve=False)
    try:
        assert again.token is not None and again.token.value == rig.token
        assert not again.token.created
    finally:
        again.stop()
        again.bus.close()


def test_a_token_file_readable_by_others_is_refused_and_commands_are_401(
    tmp_path: Path,
) -> None:
    state = tmp_path / "state"
    state.mkdir()
    (state / TOKEN_FILE).write_text("x" * 40)
    os.chmod(state / TOKEN_FILE, 0o644)
    r = Rig(tmp_path)
    try:
        assert r.node.token is None and r.node.status == "failed"
        assert "chmod 600" in r.node.message
        got = r.client.post(
            "/api/command", json={"target": "executor", "op": "pause"}, headers={HEADER: "x" * 40}
        )
        assert got.status_code == 401
    finally:
        r.close()


class FakeQueryable:
    """A queryable on the bus that records requests and answers ``reply``."""

    def __init__(self, bus: Bus, topic: str, reply: Reply) -> None:
        self.requests: list[Message] = []
        self.reply = reply
        bus.serve(topic, self._handle)

    def _handle(self, req: Message) -> Reply:
        self.requests.append(req)
        return self.reply


@pytest.mark.parametrize(
    "headers",
    [{}, {HEADER: ""}, {HEADER: "wrong-token-wrong-token"}, {"Cookie": "X-ASV-Token=abc"}],
    ids=["none", "empty", "wrong", "cookie"],
)
def test_a_command_without_the_token_is_401_and_nothing_reaches_the_bus(
    rig: Rig, headers: dict[str, str]
) -> None:
    executor = FakeQueryable(rig.bus, "executor/command", Reply(ok=True))
    r = rig.client.post("/api/command", json={"target": "executor", "op": "pause"}, headers=headers)
    assert r.status_code == 401 and "token" in r.json()["detail"]
    # the same request with the token does reach it: the queryable was there to be reached
    ok = rig.client.post(
        "/api/command", json={"target": "executor", "op": "pause"}, headers={HEADER: rig.token}
    )
    assert ok.status_code == 200 and ok.json()["ok"] is True
    assert [q.op for q in executor.requests] == ["pause"]


def test_commands_reach_their_queryable_and_the_answer_comes_back(rig: Rig) -> None:
    executor = FakeQueryable(rig.bus, "executor/command", Reply(ok=False, error="not attempting"))
    vehicle = FakeQueryable(rig.bus, "vehicle/command", Reply(ok=True))
    auth = {HEADER: rig.token}
    r = rig.client.post(
        "/api/command", json={"target": "executor", "op": "force", "outcome": "U"}, headers=auth
    )
    assert r.json() == {"ok": False, "error": "not attempting", "target": "executor", "op": "force"}
    assert isinstance(executor.requests[0], ExecutorCommand)
    assert executor.requests[0].outcome == "U"
    r = rig.client.post(
        "/api/command", json={"target": "vehicle", "op": "mode", "mode": "HOLD"}, headers=auth
    )
    assert r.json()["ok"] is True
    assert isinstance(vehicle.requests[0], VehicleCommand) and vehicle.requests[0].mode == "HOLD"
    r = rig.client.post(
        "/api/command", json={"target": "executor", "op": "skip", "target_id": 2}, headers=auth
    )
    assert executor.requests[-1].target_id == 2


@pytest.mark.parametrize(
    "body",
    [
        {"target": "executor", "op": "load", "path": "/etc/passwd"},
        {"target": "vehicle", "op": "servo"},
        {"target": "executor", "op": "force", "outcome": "maybe"},
        {"target": "executor", "op": "skip"},
        {"target": "planner", "op": "pause"},
        {"target": "executor", "op": "pause", "extra": 1},
        ["pause"],
    ],
    ids=["load", "servo", "bad-outcome", "skip-no-id", "bad-target", "extra-field", "list"],
)
def test_an_invalid_command_is_422_with_the_reason_and_sends_nothing(rig: Rig, body: Any) -> None:
    executor = FakeQueryable(rig.bus, "executor/command", Reply(ok=True))
    vehicle = FakeQueryable(rig.bus, "vehicle/command", Reply(ok=True))
    r = rig.client.post("/api/command", json=body, headers={HEADER: rig.token})
    assert r.status_code == 422 and r.json()["detail"]
    assert executor.requests == [] and vehicle.requests == []


def test_a_command_nobody_answers_is_ok_false_with_the_timeout(tmp_path: Path) -> None:
    r = Rig(tmp_path, command_timeout_s=0.3)
    try:
        got = r.client.post(
            "/api/command", json={"target": "executor", "op": "pause"}, headers={HEADER: r.token}
        )
        assert got.status_code == 200
        assert got.json()["ok"] is False and "no reply" in got.json()["error"]
    finally:
        r.close()


def test_view_token_protects_viewing_too(tmp_path: Path) -> None:
    r = Rig(tmp_path, view_token=True)
    try:
        assert r.client.get("/api/state").status_code == 401
        assert r.client.get("/api/state", headers={HEADER: r.token}).status_code == 200
        assert r.client.get("/api/state", params={"token": r.token}).status_code == 200
        assert r.client.get("/").status_code == 200  # the page itself, to type the token in
    finally:
        r.close()


# --------------------------------------------------------------------------- fleet


def test_other_vehicles_are_found_from_their_health_and_commanded_by_id(rig: Rig) -> None:
    assert [v["id"] for v in rig.client.get("/api/vehicles").json()["vehicles"]] == ["heron"]
    rig.publish("nav/odom", odom(5.0, 6.0), vehicle="otter")
    assert [v["id"] for v in rig.client.get("/api/vehicles").json()["vehicles"]] == ["heron"]
    rig.publish("health/vehicle", health(), vehicle="otter")
    listed = rig.client.get("/api/vehicles").json()["vehicles"]
    assert [v["id"] for v in listed] == ["heron", "otter"]
    assert listed[1]["services"] == 1
    st = rig.client.get("/api/state", params={"vehicle": "otter"}).json()
    assert st["pose"]["x"] == 5.0  # kept from before it was listed
    assert rig.client.get("/api/state").json()["pose"] is None  # heron's own is apart

    served: list[Message] = []

    def on_query(query: Any) -> None:
        served.append(ExecutorCommand.decode(query.payload.to_bytes()))
        query.reply(query.key_expr, Reply(ok=True).encode())

    q = rig.bus._session.declare_queryable("asv/otter/executor/command", on_query)
    try:
        r = rig.client.post(
            "/api/command",
            json={"vehicle": "otter", "target": "executor", "op": "resume"},
            headers={HEADER: rig.token},
        )
        assert r.json()["ok"] is True and [c.op for c in served] == ["resume"]
    finally:
        q.undeclare()


# --------------------------------------------------------------------------- WebSocket


@pytest.mark.timeout(60)
def test_websocket_pushes_a_full_snapshot_then_the_changes(rig: Rig) -> None:
    rig.publish("nav/odom", odom(1.0, 2.0))
    with rig.client.websocket_connect("/ws") as ws:
        first = ws.receive_json()
        assert first["type"] == "state" and first["full"] is True
        assert first["pose"]["x"] == 1.0 and first["vehicle"] == "heron"
        rig.publish("nav/odom", odom(30.0, 2.0))
        msg = ws.receive_json()
        while "pose" not in msg or msg["pose"]["x"] != 30.0:  # a health tick may come first
            msg = ws.receive_json()
        assert msg["full"] is False and msg["revision"] > first["revision"]
        assert "events" not in msg and "map" not in msg  # only what changed
        assert msg["track_append"] == [[30.0, 2.0]]


@pytest.mark.timeout(60)
def test_websocket_of_an_unknown_vehicle_is_closed_with_the_reason(rig: Rig) -> None:
    from starlette.websockets import WebSocketDisconnect

    with pytest.raises(WebSocketDisconnect) as e:
        with rig.client.websocket_connect("/ws?vehicle=nobody") as ws:
            ws.receive_json()
    assert e.value.code == 4404


# --------------------------------------------------------------------------- main


def test_main_prints_the_token_and_refuses_bad_files_before_the_bus(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from services.webui.node import main

    state = tmp_path / "state"
    assert main(["--print-token", "--state-dir", str(state)]) == 0
    token = capsys.readouterr().out.strip()
    assert token == (state / TOKEN_FILE).read_text().strip()
    bad = tmp_path / "bad.policy.json"
    bad.write_text("[]")
    assert main(["--state-dir", str(state), "--policy", str(bad)]) == 2
    assert "bad.policy.json" in capsys.readouterr().err
    not_tiles = tmp_path / "x.mbtiles"
    not_tiles.write_text("not sqlite")
    assert main(["--state-dir", str(state), "--tiles", str(not_tiles)]) == 2
    assert "x.mbtiles" in capsys.readouterr().err
    assert main(["--state-dir", str(state), "--listen", "nonsense"]) == 2
    assert "HOST:PORT" in capsys.readouterr().err
