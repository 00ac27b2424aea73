"""The dashboard's web app: FastAPI routes and the WebSocket push (issue 20).

:func:`create_app` takes a :class:`Backend` (the fleet of stores, the clock, the operator
token, a command sender, the tiles) and never touches Zenoh itself: the webui node builds
the backend on its bus, tests build one on a memory bus or with a fake sender. The routes
are those of docs/webui-api.md.

WebSocket push: each client has an ``asyncio.Event``; the fleet's change listener (called
on the subscription threads) schedules one call per vehicle into the event loop
(``call_soon_threadsafe``, coalesced while one is pending) that sets the events of that
vehicle's clients. A client's task waits for its event (or 1 s), keeps to ``push_hz`` with a
:class:`~services.webui.store.Throttle`, and sends ``changes_since`` its own last revision:
a client that was slow simply gets the changes of a longer interval, and one too far behind
a full snapshot (the store decides).
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import json
import logging
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fastapi import FastAPI, HTTPException, Query, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.concurrency import run_in_threadpool

from common.mbtiles import MBTiles
from common.messages import Reply
from services.webui.auth import HEADER, OperatorToken
from services.webui.commands import Command, CommandError, parse_command
from services.webui.fleet import Fleet, VehicleView
from services.webui.images import ImageError, camera_with_waterline, grid_png
from services.webui.store import EDGE_COLOURS, Throttle, policy_view

STATIC = Path(__file__).with_name("static")
log = logging.getLogger("asv.webui")
TILE_TYPES = {"png": "image/png", "jpg": "image/jpeg", "jpeg": "image/jpeg", "webp": "image/webp"}
UNAUTHORIZED = f"operator token missing or wrong (header {HEADER})"
ENCODED_KEEP = 64
"""Encoded WebSocket change sets kept for other clients at the same revisions."""


@dataclass
class Backend:
    """What the app serves from.

    Attributes:
        fleet: the per-vehicle stores.
        now: the clock (``common.clock.now`` in the node; s).
        token: the operator token; None = commands refused (the token file was refused).
        send: ``send(command) -> Reply``: the bus query of a checked command (blocking; run
            on a worker thread).
        view_token: viewing needs the token too.
        tiles: the base map, or None.
        push_hz: WebSocket pushes per second per client, at most.
        counters: the app's counters (clients, pushes, commands_*), read by the node's health.
    """

    fleet: Fleet
    now: Callable[[], float]
    token: OperatorToken | None
    send: Callable[[Command], Reply]
    view_token: bool = False
    tiles: MBTiles | None = None
    push_hz: float = 5.0
    counters: dict[str, int] = field(default_factory=dict)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def count(self, key: str, n: int = 1) -> None:
        with self.lock:
            self.counters[key] = self.counters.get(key, 0) + n


def _json(obj: Any, status: int = 200) -> Response:
    body = json.dumps(obj, allow_nan=False, separators=(",", ":"))
    return Response(body, status_code=status, media_type="application/json")


class _Clients:
    """The WebSocket clients' wake-up events, by vehicle (lives in the event loop)."""

    def __init__(self, fleet: Fleet) -> None:
        self.fleet = fleet
        self._vehicles_rev = fleet.vehicles_revision
        self.loop: asyncio.AbstractEventLoop | None = None
        self.by_vehicle: dict[str, set[asyncio.Event]] = {}
        self.vehicle_events: set[asyncio.Event] = set()
        self._pending: set[str] = set()
        self._lock = threading.Lock()

    def notify(self, vehicle: str) -> None:
        """From any thread: wake the clients of ``vehicle`` (coalesced)."""
        loop = self.loop
        if loop is None or loop.is_closed():
            return
        with self._lock:
            if vehicle in self._pending:
                return
            self._pending.add(vehicle)
        try:
            loop.call_soon_threadsafe(self._wake, vehicle)
        except RuntimeError:  # the loop closed meanwhile
            pass

    def _wake(self, vehicle: str) -> None:
        with self._lock:
            self._pending.discard(vehicle)
        for ev in self.by_vehicle.get(vehicle, ()):
            ev.set()
        if self.fleet.vehicles_revision != self._vehicles_rev:  # a boat came: tell everyone
            self._vehicles_rev = self.fleet.vehicles_revision
            for ev in self.vehicle_events:
                ev.set()


def create_app(backend: Backend, static_dir: Path = STATIC) -> FastAPI:
    """The FastAPI app of the dashboard (routes in docs/webui-api.md)."""
    fleet = backend.fleet
    clients = _Clients(fleet)
    fleet.on_change(clients.notify)
    images: dict[tuple[str, str], tuple[tuple[int, ...], bytes]] = {}
    # WebSocket change sets by (vehicle, from rev, to rev, from policy rev, to policy rev):
    # the clients of one vehicle push at the same grid instants and share the encoding
    encoded: collections.OrderedDict[tuple[str, int, int, int, int], str] = (
        collections.OrderedDict()
    )

    app = FastAPI(title="asv-nav dashboard", docs_url="/api/docs", openapi_url="/api/openapi.json")
    app.state.backend = backend
    app.state.clients = clients

    def viewer(request: Request | WebSocket) -> None:
        if not backend.view_token:
            return
        given = request.headers.get(HEADER) or request.query_params.get("token")
        if backend.token is None or not backend.token.check(given):
            raise HTTPException(401, UNAUTHORIZED)

    def view_of(vehicle: str | None) -> str:
        vid = vehicle or fleet.own
        with fleet.read(vid) as v:
            if v is None:
                known = ", ".join(fleet.known())
                raise HTTPException(404, f"unknown vehicle {vid}; known: {known}")
        return vid

    @contextlib.contextmanager
    def reading(request: Request, vehicle: str | None) -> Iterator[tuple[str, VehicleView]]:
        """A vehicle-scoped route's checks (viewing token, known vehicle), then its view
        under the fleet's lock: ``(vehicle id, view)``."""
        viewer(request)
        vid = view_of(vehicle)
        with fleet.read(vid) as v:
            assert v is not None  # vehicles are never forgotten
            yield vid, v

    meta = backend.tiles.metadata() if backend.tiles is not None else {}  # read once
    tile_type = TILE_TYPES.get(str(meta.get("format") or "png").lower(), "image/png")

    def tiles_meta() -> dict[str, Any] | None:
        if backend.tiles is None:
            return None
        keys = ("minzoom", "maxzoom", "bounds", "center", "format", "name", "attribution")
        return {k: meta.get(k) for k in keys}

    # ------------------------------------------------------------------ page
    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(static_dir / "index.html", headers={"Cache-Control": "no-cache"})

    if static_dir.is_dir():
        app.mount("/static", StaticFiles(directory=static_dir), name="static")

    @app.get("/tiles/{z}/{x}/{y}")
    def tile(z: int, x: int, y: str, request: Request) -> Response:
        viewer(request)
        if backend.tiles is None:
            raise HTTPException(404, "no tiles configured (asv run webui --tiles FILE.mbtiles)")
        y_num = y.split(".", 1)[0]  # /tiles/z/x/y.png is accepted too
        if not y_num.isdigit() or z < 0 or x < 0:
            raise HTTPException(404, f"no tile {z}/{x}/{y}")
        data = backend.tiles.get(z, x, int(y_num))
        if data is None:
            raise HTTPException(404, f"no tile {z}/{x}/{y_num} in the tiles file")
        return Response(
            data,
            media_type=tile_type,
            headers={"Cache-Control": "max-age=86400"},
        )

    # ------------------------------------------------------------------ REST
    @app.get("/api/config")
    def config(request: Request) -> Response:
        viewer(request)
        return _json(
            {
                "vehicle": fleet.own,
                "vehicles": fleet.known(),
                "push_hz": backend.push_hz,
                "view_token": backend.view_token,
                "commands": backend.token is not None,
                "edge_colours": EDGE_COLOURS,
                "tiles": tiles_meta(),
            }
        )

    @app.get("/api/vehicles")
    def vehicles(request: Request) -> Response:
        viewer(request)
        return _json({"vehicles": fleet.vehicles(backend.now()), "default": fleet.own})

    @app.get("/api/state")
    def state(request: Request, vehicle: str | None = None) -> Response:
        with reading(request, vehicle) as (vid, v):
            snap = _with_id(v.store.snapshot(backend.now()), vid)
            snap["policy_revision"] = v.policy_revision
        return _json(snap)

    @app.get("/api/policy")
    def policy(request: Request, vehicle: str | None = None) -> Response:
        with reading(request, vehicle) as (vid, v):
            if v.policy is None:
                why = f": {v.policy_error}" if v.policy_error else ""
                raise HTTPException(404, f"no policy known for {vid} yet{why}")
            out = policy_view(v.policy, v.store.latest_state())
            out.update(vehicle=vid, policy_revision=v.policy_revision, path=v.policy_path)
        return _json(out)

    @app.get("/api/health")
    def health(request: Request, vehicle: str | None = None) -> Response:
        now = backend.now()
        with reading(request, vehicle) as (vid, v):
            snap = v.store.snapshot(now)
        return _json(
            {
                "vehicle": vid,
                "now": snap["now"],
                "services": snap["health"],
                "vehicle_status": snap["vehicle"],
                "depth": snap["depth"],
            }
        )

    @app.get("/api/events")
    def events(request: Request, vehicle: str | None = None, since: int = Query(0)) -> Response:
        with reading(request, vehicle) as (vid, v):
            out = {"vehicle": vid, "events": v.store.events_since(since)}
            out["last_seq"] = v.store.last_seq
        return _json(out)

    def cached(vid: str, kind: str, key: tuple[int, ...], make: Callable[[], bytes]) -> bytes:
        got = images.get((vid, kind))
        if got is not None and got[0] == key:
            return got[1]
        data = make()
        images[(vid, kind)] = (key, data)
        return data

    @app.get("/api/grid.png")
    def grid(request: Request, vehicle: str | None = None) -> Response:
        with reading(request, vehicle) as (vid, v):
            g = v.store.latest_grid()
            rev = v.store.section_revision("map")
        if g is None:
            raise HTTPException(404, f"no map/occupancy from {vid} yet")
        png = cached(vid, "grid", (rev,), lambda: grid_png(g))
        return Response(
            png,
            media_type="image/png",
            headers={
                "Cache-Control": "no-cache",
                "X-Grid-Origin-X": repr(float(g.origin_x)),
                "X-Grid-Origin-Y": repr(float(g.origin_y)),
                "X-Grid-Resolution": repr(float(g.resolution)),
                "X-Grid-Width": str(int(g.width)),
                "X-Grid-Height": str(int(g.height)),
                "X-Revision": str(rev),
            },
        )

    @app.get("/api/camera.jpg")
    def camera(request: Request, vehicle: str | None = None) -> Response:
        with reading(request, vehicle) as (vid, v):
            frame, wl = v.store.latest_frame()
            key = (
                v.store.section_revision("camera"),
                v.store.section_revision("waterline"),
            )
        if frame is None:
            raise HTTPException(404, f"no camera/left frame from {vid} yet")
        try:
            jpg = cached(vid, "camera", key, lambda: camera_with_waterline(frame, wl))
        except ImageError as e:
            raise HTTPException(502, str(e)) from e
        return Response(jpg, media_type="image/jpeg", headers={"Cache-Control": "no-cache"})

    @app.post("/api/command")
    async def command(request: Request) -> Response:
        given = request.headers.get(HEADER)
        if backend.token is None or not backend.token.check(given):
            backend.count("commands_unauthorized")
            return _json({"detail": UNAUTHORIZED}, 401)
        try:
            body = await request.json()
        except ValueError:
            backend.count("commands_invalid")
            return _json({"detail": "the body is not JSON"}, 422)
        try:
            cmd = parse_command(body, fleet.own)
        except CommandError as e:
            backend.count("commands_invalid")
            return _json({"detail": str(e)}, 422)
        reply = await run_in_threadpool(backend.send, cmd)
        backend.count("commands_ok" if reply.ok else "commands_refused")
        log.info(
            "operator command %s %s to %s: %s",
            cmd.target,
            cmd.op,
            cmd.vehicle,
            "ok" if reply.ok else f"refused: {reply.error}",
        )
        return _json({"ok": reply.ok, "error": reply.error, "target": cmd.target, "op": cmd.op})

    @app.exception_handler(HTTPException)
    async def _http_error(_request: Request, exc: HTTPException) -> JSONResponse:
        return JSONResponse({"detail": exc.detail}, status_code=exc.status_code)

    # ------------------------------------------------------------------ WebSocket
    @app.websocket("/ws")
    async def ws(websocket: WebSocket, vehicle: str | None = None) -> None:
        try:
            viewer(websocket)
            vid = view_of(vehicle)
        except HTTPException as e:
            await websocket.close(code=4401 if e.status_code == 401 else 4404, reason=e.detail)
            return
        await websocket.accept()
        clients.loop = asyncio.get_running_loop()
        wake = asyncio.Event()
        clients.by_vehicle.setdefault(vid, set()).add(wake)
        clients.vehicle_events.add(wake)
        backend.count("clients")
        throttle = Throttle(backend.push_hz, aligned=True)
        loop = asyncio.get_running_loop()
        rev, policy_rev, vehicles_rev = 0, -1, fleet.vehicles_revision
        reader = asyncio.create_task(_drain(websocket))

        def behind(v: VehicleView) -> bool:
            """The vehicle changed after what this client was last sent."""
            return v.store.revision != rev or v.policy_revision != policy_rev

        def pending() -> tuple[str, int, int] | None:
            """What this client has not seen yet, as (JSON text, revision, policy revision);
            None when nothing changed. Clients at the same revisions share one encoding."""
            with fleet.read(vid) as v:
                assert v is not None
                if not behind(v):
                    return None
                key = (vid, rev, v.store.revision, policy_rev, v.policy_revision)
                text = encoded.get(key)
                if text is None:
                    now = backend.now()
                    msg = v.store.changes_since(rev, now)
                    if msg is None:
                        msg = {"revision": v.store.revision, "now": now, "full": False}
                    msg = _with_id(msg, vid)
                    msg.update(type="state", policy_revision=v.policy_revision)
                    text = json.dumps(msg, allow_nan=False, separators=(",", ":"))
                    encoded[key] = text
                    while len(encoded) > ENCODED_KEEP:
                        encoded.popitem(last=False)
                return text, v.store.revision, v.policy_revision

        try:
            while not reader.done():
                got = pending()
                if got is not None:
                    wait = throttle.wait_s(loop.time())
                    if wait > 0:  # keep to push_hz: what changes meanwhile goes along
                        await asyncio.sleep(wait)
                        got = pending() or got
                    throttle.ready(loop.time())
                    text, rev, policy_rev = got
                    await websocket.send_text(text)
                    backend.count("pushes")
                if fleet.vehicles_revision != vehicles_rev:
                    vehicles_rev = fleet.vehicles_revision
                    out = {"type": "vehicles", "vehicles": fleet.vehicles(backend.now())}
                    await websocket.send_text(json.dumps(out, allow_nan=False))
                wake.clear()
                with fleet.read(vid) as v:
                    if v is not None and behind(v):
                        continue  # changed while we were sending
                waiter = asyncio.create_task(wake.wait())
                await asyncio.wait({waiter, reader}, timeout=1.0, return_when="FIRST_COMPLETED")
                waiter.cancel()
        except (WebSocketDisconnect, RuntimeError, ConnectionError):
            pass
        finally:
            reader.cancel()
            clients.by_vehicle.get(vid, set()).discard(wake)
            clients.vehicle_events.discard(wake)
            backend.count("clients", -1)

    return app


def _with_id(snap: dict[str, Any], vid: str) -> dict[str, Any]:
    """A store snapshot or change set for the page: the vehicle status section (the
    store's ``vehicle``) as ``vehicle_status``, ``vehicle`` the vehicle's id."""
    if "vehicle" in snap:
        snap["vehicle_status"] = snap.pop("vehicle")
    snap["vehicle"] = vid
    return snap


async def _drain(websocket: WebSocket) -> None:
    """Read (and ignore) what a client sends until it disconnects."""
    try:
        while True:
            await websocket.receive_text()
    except (WebSocketDisconnect, RuntimeError, ConnectionError):
        return
