"""``asv run vehicle``: the MAVLink bridge between the bus and the autopilot.

The companion side of the paper's "Local Path Tracking and Control": the controller's
``control/thrust`` becomes RC_CHANNELS_OVERRIDE (ArduPilot skid-steer inverse mixing,
``services.vehicle.mixing``) at ``rc_hz``; autopilot telemetry becomes ``nav/odom`` (on
every GLOBAL_POSITION_INT, about the latest ``mission/origin``) and ``vehicle/status``
(``status_hz``); ``vehicle/command`` arms, disarms, sets MANUAL/HOLD and moves servos,
each answered after the autopilot's COMMAND_ACK.

The process only; the logic is in pure modules: ``telemetry`` (MAVLink → state, odom,
status), ``failsafe`` (thrust timeout, link watchdog), ``acks`` (COMMAND_ACK tracking),
``mixing``; ``link`` is the pymavlink connection and its ``common.device_link`` state machine.

Threads: one reader (blocking MAVLink receive with a short timeout; it also reopens the
connection when the failsafe asks), timers for the RC loop (main, reported in health),
the companion HEARTBEAT and the status; subscription workers and Zenoh's query thread.

Failsafe (``failsafe.Failsafe``): a thrust command older than ``thrust_timeout_s`` → a
neutral override (1500/1500) within one RC period; no autopilot HEARTBEAT for
``link_timeout_s`` → health "degraded" ("autopilot link lost: no HEARTBEAT for 2 s;
retrying every 2 s"), ``link_ok`` false, neutral override, and the connection is reopened
(again every ``link_timeout_s`` while the link stays down).
"""

from __future__ import annotations

import sys
import threading
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mav2

from common import clock
from common.config import ConfigError, require_positive
from common.geo import Origin
from common.messages import MissionOrigin, Odom, Reply, Thrust, VehicleCommand, VehicleStatus
from common.service import Service, ServiceConfig, run_service, service_argparser
from services.vehicle.acks import SET_MODE_ACK, AckTracker, await_ack
from services.vehicle.failsafe import Failsafe, Tick
from services.vehicle.link import MavLink, parse_url
from services.vehicle.mixing import PWM_TRIM, thrust_to_rc
from services.vehicle.telemetry import VehicleState


@dataclass
class VehicleConfig(ServiceConfig):
    """Bridge settings (TOML-overridable).

    url: MAVLink endpoint (``udpout:HOST:PORT``, ``udpin:HOST:PORT``, ``tcp:HOST:PORT`` or a
    serial device ``/dev/ttyUSB0,57600``). target_system/target_component: the autopilot.
    pilot_steer_type: the autopilot's PILOT_STEER_TYPE (3 = steering unchanged when
    reversing, as the simulator; 0 = ArduPilot's default, flipped).
    """

    url: str = "udpout:127.0.0.1:14550"
    baud: int = 57600
    target_system: int = 1
    target_component: int = 1
    heartbeat_hz: float = 1.0
    status_hz: float = 1.0
    rc_hz: float = 10.0
    link_timeout_s: float = 2.0
    thrust_timeout_s: float = 0.3
    command_timeout_s: float = 1.5
    command_resend_s: float = 0.5
    pilot_steer_type: int = 3


class VehicleNode(Service):
    """Vehicle bridge: MAVLink autopilot <-> nav/odom, vehicle/status, control/thrust."""

    name = "vehicle"
    Config = VehicleConfig
    inputs = {Thrust.TOPIC: Thrust, MissionOrigin.TOPIC: MissionOrigin}
    outputs = {Odom.TOPIC: Odom, VehicleStatus.TOPIC: VehicleStatus}
    serves = {VehicleCommand.TOPIC: VehicleCommand}

    def setup(self) -> None:
        cfg: VehicleConfig = self.config  # type: ignore[assignment]
        try:
            parse_url(cfg.url)
        except ValueError as e:
            raise ConfigError(f"url: {e}") from e
        if cfg.pilot_steer_type not in (0, 3):
            raise ConfigError("pilot_steer_type: must be 0 or 3")
        require_positive(
            cfg,
            (
                "heartbeat_hz",
                "status_hz",
                "rc_hz",
                "link_timeout_s",
                "thrust_timeout_s",
                "command_timeout_s",
                "command_resend_s",
            ),
        )
        self.link = MavLink(
            cfg.url,
            target_system=cfg.target_system,
            target_component=cfg.target_component,
            baud=cfg.baud,
        )
        self.state = VehicleState(cfg.target_system, cfg.target_component)
        self.failsafe = Failsafe(cfg.thrust_timeout_s, cfg.link_timeout_s, clock.monotonic)
        self.acks = AckTracker()
        self.origin: Origin | None = None
        self._state_lock = threading.Lock()
        self._reconnect = threading.Event()
        self._outage_reconnects = 0
        self._reader_stop = threading.Event()
        self._reader = threading.Thread(target=self._read_loop, name="vehicle:mavlink", daemon=True)
        self.last_tick: Tick | None = None
        for k in ("mavlink_rx", "mavlink_bad", "rc_sent", "stale_thrust", "reconnects"):
            self.counters[k] = 0

        self.subscribe(Thrust.TOPIC, self.on_thrust)
        self.subscribe(MissionOrigin.TOPIC, self.on_origin)
        self.serve(VehicleCommand.TOPIC, self.on_command)
        self.timer(cfg.rc_hz, self.rc_loop, name="rc", main=True)
        self.timer(cfg.heartbeat_hz, self.send_heartbeat, name="heartbeat")
        self.timer(cfg.status_hz, self.publish_status, name="status")
        self.set_status("ok", "waiting for the autopilot heartbeat")

    # -- lifecycle -------------------------------------------------------------------
    def start(self) -> None:
        if self._started:
            return
        try:
            self.link.open()
        except (OSError, ValueError) as e:  # e.g. serial device absent: retried by failsafe
            self.log.warning("cannot open %s: %s (will retry)", self.link.url, e)
            self.failsafe.reopened(ok=False)
        else:
            self.failsafe.reopened()
        self._reader.start()
        super().start()

    def teardown(self) -> None:
        self._reader_stop.set()
        if self._reader.is_alive() and threading.current_thread() is not self._reader:
            self._reader.join(timeout=2.0)
        try:
            if self.link.is_open:  # leave the thrusters neutral
                self.link.rc_override(PWM_TRIM, PWM_TRIM)
        except OSError:
            pass
        self.link.close()

    # -- MAVLink reader ----------------------------------------------------------------
    def _read_loop(self) -> None:
        while not self._reader_stop.is_set():
            if self._reconnect.is_set():
                self._reconnect.clear()
                self._do_reconnect()
            try:
                msg = self.link.recv(0.1)
            except Exception as e:  # noqa: BLE001 - a dead port must not kill the reader
                self.count("mavlink_errors")
                self.log.debug("recv failed: %s", e)
                self._reader_stop.wait(0.1)
                continue
            if msg is None:
                continue
            self.on_mavlink(msg)

    def _do_reconnect(self) -> None:
        self.count("reconnects")
        self._outage_reconnects += 1
        log = self.log.info if self._outage_reconnects == 1 else self.log.debug
        log("reopening %s (attempt %d of this outage)", self.link.url, self._outage_reconnects)
        try:
            self.link.reopen()
        except (OSError, ValueError) as e:
            self.log.warning("reopen %s failed: %s", self.link.url, e)
            self.failsafe.reopened(ok=False)
        else:
            self.failsafe.reopened()

    def on_mavlink(self, msg) -> None:  # noqa: ANN001
        if msg.get_type() == "BAD_DATA":
            self.count("mavlink_bad")
            return
        self.count("mavlink_rx")
        now = clock.monotonic()
        with self._state_lock:
            used = self.state.handle(msg, now)
        if used is None:
            if msg.get_type() == "COMMAND_ACK" and msg.get_srcSystem() == self.state.target_system:
                self.acks.on_ack(int(msg.command), int(msg.result))
            return
        if used == "HEARTBEAT":
            self.failsafe.heartbeat()
        elif used == "GLOBAL_POSITION_INT":
            self.publish_odom(now)

    def publish_odom(self, now: float) -> None:
        origin = self.origin
        if origin is None:
            self.count("odom_no_origin")
            return
        with self._state_lock:
            odom: Odom | None = self.state.odom(origin, now)
        if odom is None:
            self.count("odom_no_heading")
            return
        self.publish(Odom.TOPIC, odom)

    # -- bus inputs --------------------------------------------------------------------
    def on_thrust(self, msg: Thrust) -> None:
        self.failsafe.thrust(msg.left, msg.right)

    def on_origin(self, msg: MissionOrigin) -> None:
        origin = Origin(msg.lat0, msg.lon0, msg.alt0)
        if origin != self.origin:
            self.log.info("mission origin %.7f, %.7f, %.1f m", msg.lat0, msg.lon0, msg.alt0)
            self.origin = origin

    def on_command(self, req: VehicleCommand) -> Reply:
        cfg: VehicleConfig = self.config  # type: ignore[assignment]
        if self.failsafe.link_state() != "ok":
            return Reply(ok=False, error="autopilot link down")
        if req.op in ("arm", "disarm"):
            cmd = mav2.MAV_CMD_COMPONENT_ARM_DISARM
            arm = 1.0 if req.op == "arm" else 0.0

            def send(conf: int) -> None:
                self.link.command_long(cmd, arm, confirmation=conf)

        elif req.op == "mode":
            if req.mode not in ("MANUAL", "HOLD"):
                return Reply(ok=False, error=f"mode must be MANUAL or HOLD, got {req.mode!r}")
            cmd, number = SET_MODE_ACK, mav2.ROVER_MODE_MANUAL
            if req.mode == "HOLD":
                number = mav2.ROVER_MODE_HOLD

            def send(conf: int) -> None:
                self.link.set_mode(number)

        elif req.op == "servo":
            if req.channel is None or req.pwm is None:
                return Reply(ok=False, error="servo needs channel and pwm")
            cmd, ch, pwm = mav2.MAV_CMD_DO_SET_SERVO, req.channel, req.pwm

            def send(conf: int) -> None:
                self.link.command_long(cmd, ch, pwm, confirmation=conf)

        else:
            return Reply(ok=False, error=f"unknown op {req.op!r}")
        ok, error = await_ack(self.acks, cmd, send, cfg.command_timeout_s, cfg.command_resend_s)
        self.count(f"command_{req.op}_{'ok' if ok else 'failed'}")
        if not ok:
            self.log.warning("command %s failed: %s", req.op, error)
        return Reply(ok=True) if ok else Reply(ok=False, error=f"{req.op}: {error}")

    # -- timers -------------------------------------------------------------------------
    def rc_loop(self) -> None:
        cfg: VehicleConfig = self.config  # type: ignore[assignment]
        tick = self.failsafe.tick()
        self.last_tick = tick
        if tick.became_stale:
            self.count("stale_thrust")
            self.log.info("thrust stale (> %.2g s): neutral", cfg.thrust_timeout_s)
        if tick.link == "lost":
            if tick.link_lost:
                self.set_status("degraded", self.failsafe.link.status_text)
                self.publish_status()
        elif tick.link == "ok" and (self.status != "ok" or self.message):
            self._outage_reconnects = 0
            self.log.info("autopilot link up")
            self.set_status("ok", "")
            self.publish_status()
        if tick.reconnect:
            self._reconnect.set()
        steer, throttle = thrust_to_rc(tick.left, tick.right, cfg.pilot_steer_type)
        if self.link.rc_override(steer, throttle):
            self.count("rc_sent")

    def send_heartbeat(self) -> None:
        self.link.heartbeat()

    def publish_status(self) -> None:
        with self._state_lock:
            s = self.state
            msg = VehicleStatus(
                armed=s.armed,
                mode=s.mode,
                battery_v=max(0.0, s.battery_v),
                battery_pct=min(100.0, max(0.0, s.battery_pct)),
                link_ok=self.failsafe.link_state() == "ok",
            )
        self.publish(VehicleStatus.TOPIC, msg)


def main(argv: list[str] | None = None) -> int:
    ap = service_argparser("vehicle", "MAVLink bridge to the autopilot (vehicle/*, nav/odom)")
    ap.add_argument("--url", default=None, help="MAVLink URL (default udpout:127.0.0.1:14550)")
    return run_service(VehicleNode, argv, ap, lambda a: {"url": a.url} if a.url else {})


if __name__ == "__main__":
    sys.exit(main())
