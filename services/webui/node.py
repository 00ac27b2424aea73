"""``asv run webui [--listen 127.0.0.1:8080] [--policy FILE] [--tiles lake.mbtiles]``: the
field dashboard (DESIGN "webui", issue 20); the wiring only.

* One subscription set over every vehicle (``asv/*/<topic>``, :meth:`Bus.subscribe_fleet`)
  for each topic the store shows (``inputs``: :meth:`DashboardStore.topics`) and
  ``health/*``; every
  decoded sample goes to :class:`~.fleet.Fleet` with the clock time it arrived. Topics the
  page does not show (camera/right, camera/depth, sonar/scan) are not subscribed to, so the
  webui never decodes their arrays.
* :func:`~.app.create_app` serves the page, the REST routes and the WebSocket
  (docs/webui-api.md) from uvicorn on a thread of this process, on ``listen`` (loopback by
  default; port 0 = a free port, :attr:`WebuiNode.url` tells which).
* Operator commands (``POST /api/command`` with the token) → ``executor/command`` or
  ``vehicle/command`` of the chosen vehicle (``Service.query``), the reply handed back to the
  page. The token (:mod:`.auth`) is read or created in ``state_dir`` at start; a refused
  token file → ``main`` exits 2 with the reason before opening the bus (a node constructed
  on a bus in tests reports health ``failed`` and refuses commands with 401).
* ``tick`` (1 clock-Hz): health staleness of every vehicle (:meth:`Fleet.tick`) and this
  node's own health: ok "serving on URL: N vehicle(s), K client(s)"; degraded while no
  vehicle's health has come.

Counters: ``clients`` (connected WebSockets), ``pushes``, ``commands_ok``,
``commands_refused``, ``commands_unauthorized``, ``commands_invalid``, ``policy_errors``.
"""

from __future__ import annotations

import argparse
import socket
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import uvicorn

from common import clock
from common.config import ConfigError, load, require_positive
from common.fileio import state_dir
from common.mbtiles import MBTiles, MBTilesError
from common.messages import (
    CameraImage,
    ControlCmd,
    ExecutorCommand,
    ExecutorEvent,
    ExecutorState,
    GlobalPath,
    Health,
    LocalPath,
    MissionOrigin,
    OccupancyGrid,
    Odom,
    Reply,
    SimTruth,
    SonarDepth,
    SonarObstacles,
    Thrust,
    VehicleCommand,
    VehicleStatus,
    Waterline,
)
from common.service import Service, ServiceConfig, log_level, run_service, service_argparser
from mission.policy import Policy, PolicyError
from services.webui.app import Backend, create_app
from services.webui.auth import TOKEN_FILE, OperatorToken, TokenError, load_or_create
from services.webui.commands import Command
from services.webui.fleet import Fleet
from services.webui.store import StoreConfig


@dataclass
class WebuiConfig(ServiceConfig):
    """The dashboard's settings (TOML-overridable; the store's limits in [store])."""

    listen: str = "127.0.0.1:8080"
    """HOST:PORT of the web server; loopback by default (port 0 = any free port)."""
    policy: str = ""
    """Policy file shown for this vehicle until the executor names another (load event)."""
    tiles: str = ""
    """MBTiles file of the base map ("" = no base map)."""
    state_dir: str = ""
    """Folder of the operator token; "" = ``$XDG_STATE_HOME/asv-nav/webui``."""
    token_file: str = ""
    """The operator token file; "" = ``<state_dir>/operator-token``."""
    view_token: bool = False
    """Viewing needs the operator token too (not only commands)."""
    push_hz: float = 5.0
    """WebSocket pushes per second per client, at most."""
    command_timeout_s: float = 5.0
    """How long a command waits for the queryable's answer (s)."""
    tick_hz: float = 1.0
    """Health staleness checks per clock second."""
    store: StoreConfig = field(default_factory=StoreConfig)

    def __post_init__(self) -> None:
        require_positive(self, ("push_hz", "command_timeout_s", "tick_hz"))
        host, sep, port = self.listen.rpartition(":")
        if not sep or not host or not port.isdigit() or int(port) > 65535:
            raise ConfigError(f"listen must be HOST:PORT, got {self.listen!r}")

    def token_path(self) -> Path:
        if self.token_file:
            return Path(self.token_file).expanduser()
        base = Path(self.state_dir).expanduser() if self.state_dir else state_dir("webui")
        return base / TOKEN_FILE

    def host_port(self) -> tuple[str, int]:
        host, _, port = self.listen.rpartition(":")
        return host.strip("[]"), int(port)


class WebuiNode(Service):
    """The field dashboard: every vehicle's topics → the web page; operator commands."""

    name = "webui"
    Config = WebuiConfig
    inputs = {  # what the store shows (DashboardStore.topics), of every vehicle
        "mission/origin": MissionOrigin,
        "nav/odom": Odom,
        "vehicle/status": VehicleStatus,
        "executor/state": ExecutorState,
        "executor/events": ExecutorEvent,
        "executor/global_path": GlobalPath,
        "planner/local_path": LocalPath,
        "sonar/depth": SonarDepth,
        "sonar/obstacles": SonarObstacles,
        "map/occupancy": OccupancyGrid,
        "camera/left": CameraImage,
        "perception/waterline": Waterline,
        "control/cmd": ControlCmd,
        "control/thrust": Thrust,
        "sim/truth": SimTruth,
        "health/*": Health,
    }
    calls = {"executor/command": ExecutorCommand, "vehicle/command": VehicleCommand}

    config: WebuiConfig

    def __init__(self, bus: Any, config: WebuiConfig | None = None, serve: bool = True) -> None:
        self._serve = serve
        super().__init__(bus, config)

    def setup(self) -> None:
        cfg = self.config
        self.fleet = Fleet(self.bus.vehicle, cfg.store)
        self.token: OperatorToken | None = None
        try:
            self.token = load_or_create(cfg.token_path())
        except TokenError as e:
            self.set_status("failed", f"{e}: commands refused")
        if self.token is not None and self.token.created:
            print(
                f"asv webui: operator token created in {self.token.path} (mode 0600): "
                f"{self.token.value}",
                file=sys.stderr,
                flush=True,
            )
        if cfg.policy:
            self.fleet.set_policy(self.bus.vehicle, Policy.load(cfg.policy), cfg.policy)
        self.tiles = MBTiles(cfg.tiles) if cfg.tiles else None
        self.backend = Backend(
            fleet=self.fleet,
            now=clock.now,
            token=self.token,
            send=self._send,
            view_token=cfg.view_token,
            tiles=self.tiles,
            push_hz=cfg.push_hz,
        )
        self.app = create_app(self.backend)
        on = self._on_sample
        self.subscribe_fleet("mission/origin", on)
        self.subscribe_fleet("nav/odom", on)
        self.subscribe_fleet("vehicle/status", on)
        self.subscribe_fleet("executor/state", on)
        self.subscribe_fleet("executor/events", on)
        self.subscribe_fleet("executor/global_path", on)
        self.subscribe_fleet("planner/local_path", on)
        self.subscribe_fleet("sonar/depth", on)
        self.subscribe_fleet("sonar/obstacles", on)
        self.subscribe_fleet("map/occupancy", on)
        self.subscribe_fleet("camera/left", on)
        self.subscribe_fleet("perception/waterline", on)
        self.subscribe_fleet("control/cmd", on)
        self.subscribe_fleet("control/thrust", on)
        self.subscribe_fleet("sim/truth", on)
        self.subscribe_fleet("health/*", on)
        self.timer(cfg.tick_hz, self.tick, name="tick", main=True)
        self._server: uvicorn.Server | None = None
        self._server_thread: threading.Thread | None = None
        self._sock: socket.socket | None = None
        self.url = ""

    # ------------------------------------------------------------------ bus side
    def _on_sample(self, vehicle: str, suffix: str, msg: Any) -> None:
        self.fleet.update(vehicle, suffix, msg, clock.now())

    def _send(self, cmd: Command) -> Reply:
        timeout, vid = self.config.command_timeout_s, cmd.vehicle
        if cmd.target == "executor":
            return self.query("executor/command", cmd.request, timeout=timeout, vehicle=vid)
        return self.query("vehicle/command", cmd.request, timeout=timeout, vehicle=vid)

    def tick(self, now: float | None = None) -> None:
        """Staleness of every vehicle's health, and this node's own status."""
        t = clock.now() if now is None else now
        self.fleet.tick(t)
        for k, v in self.backend.counters.items():
            self.counters[k] = v
        errors = 0
        for vid in self.fleet.known():
            with self.fleet.read(vid) as view:
                if view is not None:
                    errors += view.counters["policy_errors"]
        self.counters["policy_errors"] = errors
        if self.token is None:
            return  # failed stays failed, with the token's reason
        vehicles = self.fleet.vehicles(t)
        clients = self.backend.counters.get("clients", 0)
        where = self.url or "(not serving)"
        if not any(v["services"] for v in vehicles):
            self.set_status("degraded", f"serving on {where}: no vehicle's health yet")
        else:
            self.set_status(
                "ok", f"serving on {where}: {len(vehicles)} vehicle(s), {clients} client(s)"
            )

    # ------------------------------------------------------------------ web side
    def start(self) -> None:
        super().start()
        if self._serve and self._server is None:
            self.serve_http()

    def serve_http(self) -> str:
        """Start uvicorn on ``listen`` in a thread; returns the URL (also :attr:`url`).

        The socket is bound and listening on return, so a client may connect at once (the
        kernel queues it until uvicorn's loop accepts)."""
        host, port = self.config.host_port()
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, port))
        sock.listen(128)
        self._sock = sock
        bound = sock.getsockname()[1]
        shown = f"[{host}]" if family == socket.AF_INET6 else host
        self.url = f"http://{shown}:{bound}"
        config = uvicorn.Config(
            self.app,
            log_level="warning",
            access_log=False,
            ws="websockets",
            ws_per_message_deflate=False,  # small JSON on loopback/Wi-Fi: not worth the CPU
            lifespan="off",
        )
        self._server = uvicorn.Server(config)
        self._server_thread = threading.Thread(
            target=self._server.run, kwargs={"sockets": [sock]}, name="webui:http", daemon=True
        )
        self._server_thread.start()
        self.log.info("dashboard on %s (vehicle %s)", self.url, self.bus.vehicle)
        return self.url

    def teardown(self) -> None:
        if self._server is not None:
            self._server.should_exit = True
        if self._server_thread is not None:
            self._server_thread.join(timeout=5.0)
        if self._sock is not None:
            self._sock.close()
        if self.tiles is not None:
            self.tiles.close()


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    ov: dict[str, Any] = {}
    for name in ("listen", "policy", "tiles", "state_dir"):
        value = getattr(args, name, None)
        if value:
            ov[name] = value
    return ov


def main(argv: list[str] | None = None) -> int:
    ap = service_argparser("webui", "the field dashboard (a web page on the bus)")
    ap.add_argument("--listen", default=None, help="HOST:PORT (default 127.0.0.1:8080)")
    ap.add_argument("--policy", default=None, help="policy file shown until the executor loads")
    ap.add_argument("--tiles", default=None, help="MBTiles base map (asv tiles build|fetch)")
    ap.add_argument(
        "--state-dir", default=None, help="folder of the operator token (default $XDG_STATE_HOME)"
    )
    ap.add_argument(
        "--print-token", action="store_true", help="print the operator token (made if new), exit"
    )
    # Refuse a bad config, token, policy or tiles file before any network is opened.
    args, _ = ap.parse_known_args(argv)
    try:
        clock.configure()
        if args.log_level:
            log_level(args.log_level)
        cfg = load(WebuiConfig, args.config, _overrides(args))
        if cfg.policy:
            Policy.load(cfg.policy)
        if cfg.tiles:
            MBTiles(cfg.tiles).close()
        token = load_or_create(cfg.token_path())  # last: nothing written for a refusal
    except (clock.ClockError, ConfigError, TokenError, PolicyError, MBTilesError, OSError) as e:
        print(f"asv run webui: {e}", file=sys.stderr)
        return 2
    if args.print_token:
        print(token.value)
        return 0
    if token.created:
        print(
            f"asv run webui: operator token created in {token.path} (mode 0600; shown once, "
            f"`asv run webui --print-token` shows it again): {token.value}",
            file=sys.stderr,
            flush=True,
        )
    argv = [a for a in (argv if argv is not None else sys.argv[1:]) if a != "--print-token"]
    return run_service(WebuiNode, argv, ap, _overrides)


if __name__ == "__main__":
    raise SystemExit(main())
