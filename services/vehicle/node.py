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

What is believed (each rejection counted in health, never acted on):

- UDP datagrams only from the autopilot's address (``link.PeerUdp``; ``udpout`` bound to
  ``bind``, default the interface that reaches the autopilot): others
  ``mavlink_foreign_addr``;
- with ``signing_key_file``, signed packets only (``signing``): ``mavlink_unsigned``,
  ``mavlink_bad_signature``;
- messages only from the autopilot, (``target_system``, ``target_component``), ArduPilot's
  (1, 1) by default: others ``mavlink_foreign_id``;
- positions the boat can have reached (``jumps.JumpGuard``: ``max_jump_mps``,
  ``jump_slack_m``, ``jump_recover_fixes``): a jump is ``odom_jump`` (then ``odom_held``
  while the spell lasts), no ``nav/odom`` from it, health "degraded" ("position jump
  rejected: 60123 m in 0.10 s from the last accepted fix (limit 10 m/s × dt + 5 m);
  nav/odom held"); ``odom_recovered`` / ``odom_reanchored`` when it ends (health stays
  degraded, "...; recovered, nav/odom resumed", for ``JUMP_HOLD_S`` more, so the 1 Hz
  health shows even a one-fix outlier); ``odom_invalid`` for a fix off the globe.
"""

from __future__ import annotations

import math
import sys
import threading
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav2

from common import clock
from common.config import ConfigError, require_positive
from common.freshness import stale_command
from common.geo import Origin
from common.messages import MissionOrigin, Odom, Reply, Thrust, VehicleCommand, VehicleStatus
from common.service import Service, ServiceConfig, run_service, service_argparser
from services.vehicle.acks import SET_MODE_ACK, AckTracker, await_ack
from services.vehicle.failsafe import Failsafe, Tick
from services.vehicle.jumps import Fix, JumpGuard
from services.vehicle.link import Address, MavLink, udp_ends
from services.vehicle.mixing import PWM_TRIM, thrust_to_rc
from services.vehicle.signing import load_signing_key, signature_failure
from services.vehicle.telemetry import VehicleState

WAITING = "waiting for the autopilot heartbeat"
MAX_NOTED_SOURCES = 64  # foreign sources logged at warning; later ones at debug
JUMP_HOLD_S = 2.0  # s health stays degraded after a jump spell ends (the 1 Hz health shows it)


@dataclass
class VehicleConfig(ServiceConfig):
    """Bridge settings (TOML-overridable).

    url: MAVLink endpoint (``udpout:HOST:PORT``, ``udpin:HOST:PORT``, ``tcp:HOST:PORT`` or a
    serial device ``/dev/ttyUSB0,57600``). target_system/target_component: the autopilot
    (ArduPilot's SYSID_THISMAV 1, MAV_COMP_ID_AUTOPILOT1); messages from any other id are
    dropped. pilot_steer_type: the autopilot's PILOT_STEER_TYPE (3 = steering unchanged
    when reversing, as the simulator; 0 = ArduPilot's default, flipped).

    bind (``udpout`` only): ``HOST`` or ``HOST:PORT`` the socket binds; "" = the local
    address the route to the autopilot leaves from (127.0.0.1 for a loopback autopilot),
    any port. peer (UDP only): ``HOST:PORT`` the autopilot's datagrams come from, all others
    dropped; "" = the URL's address for ``udpout``, none (anyone) for ``udpin``.
    signing_key_file: a file holding the 32-byte MAVLink 2 signing key (64 hex digits or
    base64), readable by its owner only; "" = no signing. max_jump_mps (m/s) /
    jump_slack_m (m): a fix farther from the last accepted one than ``max_jump_mps × dt +
    jump_slack_m`` is a jump; jump_recover_fixes: that many rejected fixes in a row,
    consistent with each other, are believed (``services.vehicle.jumps``; the 15 m slack
    stays above the simulator's GPS error steps, 5.7 m at tree-cover edges).
    max_command_age_s: a ``vehicle/command`` stamped further than this (clock s) from the
    bridge's clock, or with ``stamp`` 0, is refused (``common.freshness``: replays).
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
    bind: str = ""
    peer: str = ""
    signing_key_file: str = ""
    max_jump_mps: float = 10.0
    jump_slack_m: float = 15.0
    jump_recover_fixes: int = 10
    max_command_age_s: float = 10.0

    def __post_init__(self) -> None:
        """Refuse a bad value at load (``asv run vehicle`` exits 2), the key file included."""
        try:
            udp_ends(self.url, self.bind, self.peer)
        except ValueError as e:
            text = str(e)
            raise ConfigError(
                text if text.startswith(("bind", "peer", "url")) else f"url: {e}"
            ) from e
        if self.pilot_steer_type not in (0, 3):
            raise ConfigError("pilot_steer_type: must be 0 or 3")
        for key, top in (("target_system", 255), ("target_component", 255)):
            _require_int(key, getattr(self, key), 1, top)
        _require_int("jump_recover_fixes", self.jump_recover_fixes, 1)
        if not (isinstance(self.jump_slack_m, int | float) and 0 <= self.jump_slack_m < math.inf):
            raise ConfigError(f"jump_slack_m must be a number >= 0, got {self.jump_slack_m!r}")
        require_positive(
            self,
            (
                "heartbeat_hz",
                "status_hz",
                "rc_hz",
                "link_timeout_s",
                "thrust_timeout_s",
                "command_timeout_s",
                "command_resend_s",
                "max_jump_mps",
                "max_command_age_s",
            ),
        )
        if self.signing_key_file:
            load_signing_key(self.signing_key_file)


def _require_int(key: str, value: object, low: int, high: int | None = None) -> None:
    """ConfigError unless ``value`` is an integer in ``low``..``high`` (no upper bound: None)."""
    ok = isinstance(value, int) and not isinstance(value, bool) and value >= low
    if not (ok and (high is None or value <= high)):  # type: ignore[operator]
        span = f"in {low}..{high}" if high is not None else f">= {low}"
        raise ConfigError(f"{key} must be an integer {span}, got {value!r}")


class VehicleNode(Service):
    """Vehicle bridge: MAVLink autopilot <-> nav/odom, vehicle/status, control/thrust."""

    name = "vehicle"
    Config = VehicleConfig
    inputs = {Thrust.TOPIC: Thrust, MissionOrigin.TOPIC: MissionOrigin}
    outputs = {Odom.TOPIC: Odom, VehicleStatus.TOPIC: VehicleStatus}
    serves = {VehicleCommand.TOPIC: VehicleCommand}

    def setup(self) -> None:
        cfg: VehicleConfig = self.config  # type: ignore[assignment]
        key = load_signing_key(cfg.signing_key_file) if cfg.signing_key_file else None
        self._noted: set[Any] = set()  # foreign sources already logged
        self.link = MavLink(
            cfg.url,
            target_system=cfg.target_system,
            target_component=cfg.target_component,
            baud=cfg.baud,
            bind=cfg.bind,
            peer=cfg.peer,
            signing_key=key,
            on_foreign=self._foreign_addr,
        )
        if self.link.udp is not None and self.link.udp.peer is None:
            self.log.warning("%s without peer: datagrams from any address accepted", cfg.url)
        self.autopilot_id = (cfg.target_system, cfg.target_component)
        self.jumps = JumpGuard(cfg.max_jump_mps, cfg.jump_slack_m, cfg.jump_recover_fixes)
        self._jump_note: tuple[str, float] = ("", -math.inf)  # health text, shown until (s)
        self._link_up = False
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
        for k in (
            "mavlink_rx",
            "mavlink_bad",
            "mavlink_foreign_addr",
            "mavlink_foreign_id",
            "mavlink_unsigned",
            "mavlink_bad_signature",
            "odom_jump",
            "rc_sent",
            "stale_thrust",
            "reconnects",
        ):
            self.counters[k] = 0

        self.subscribe(Thrust.TOPIC, self.on_thrust)
        self.subscribe(MissionOrigin.TOPIC, self.on_origin)
        self.serve(VehicleCommand.TOPIC, self.on_command)
        self.timer(cfg.rc_hz, self.rc_loop, name="rc", main=True)
        self.timer(cfg.heartbeat_hz, self.send_heartbeat, name="heartbeat")
        self.timer(cfg.status_hz, self.publish_status, name="status")
        self.set_status("ok", WAITING)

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
            self.log.info("MAVLink %s", self.link.describe())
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
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            failure = signature_failure(msg) if self.link.signing else None
            self.count(f"mavlink_{failure}" if failure else "mavlink_bad")
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if src != self.autopilot_id:
            self._foreign("mavlink_foreign_id", src, f"system {src[0]} component {src[1]}")
            return
        self.count("mavlink_rx")
        now = clock.monotonic()
        if mtype == "GLOBAL_POSITION_INT" and not self._position_believed(msg, now):
            return
        with self._state_lock:
            used = self.state.handle(msg, now)
        if used is None:
            if mtype == "COMMAND_ACK":
                self.acks.on_ack(int(msg.command), int(msg.result))
            return
        if used == "HEARTBEAT":
            self.failsafe.heartbeat()
        elif used == "GLOBAL_POSITION_INT":
            self.publish_odom(now)

    def _position_believed(self, msg, now: float) -> bool:  # noqa: ANN001
        """The jump guard's verdict on a GLOBAL_POSITION_INT (counted, logged)."""
        fix = Fix(msg.lat * 1e-7, msg.lon * 1e-7, msg.time_boot_ms * 1e-3, now)
        v = self.jumps.check(fix)
        if v.event not in ("first", "ok"):
            self.count(f"odom_{v.event}")
        if v.event == "jump":
            self._jump_note = (f"{v.reason}; nav/odom held", math.inf)
        elif v.event in ("recovered", "reanchored"):
            self._jump_note = (f"{v.reason}; {v.event}, nav/odom resumed", now + JUMP_HOLD_S)
        if v.event == "recovered":
            self.log.info(
                "position jump over: a fix consistent with the last accepted one after %d rejected",
                v.rejected,
            )
        elif v.event == "reanchored":
            self.log.warning(
                "position jump over: %d fixes in a row agree %.0f m from the last accepted "
                "one (%d rejected); nav/odom follows them",
                self.jumps.recover_fixes,
                v.distance_m,
                v.rejected,
            )
        elif v.event == "invalid":
            self.log.debug("GLOBAL_POSITION_INT off the globe: %.7f, %.7f", fix.lat, fix.lon)
        return v.accepted

    def _foreign_addr(self, addr: Address) -> None:
        self._foreign("mavlink_foreign_addr", addr, f"{addr[0]}:{addr[1]}")

    def _foreign(self, counter: str, source: Any, text: str) -> None:
        """Count a rejected source; the first packet of each (up to MAX_NOTED_SOURCES) is
        logged at warning, the rest at debug."""
        self.count(counter)
        new = source not in self._noted and len(self._noted) < MAX_NOTED_SOURCES
        if new:
            self._noted.add(source)
        (self.log.warning if new else self.log.debug)(
            "MAVLink from %s dropped: not the autopilot (%s)", text, counter
        )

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
        stale = stale_command(req.stamp, clock.now(), cfg.max_command_age_s)
        if stale is not None:  # a replay (common.freshness)
            self.count("command_stale")
            return Reply(ok=False, error=stale)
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
        self._refresh_status(tick)
        if tick.reconnect:
            self._reconnect.set()
        steer, throttle = thrust_to_rc(tick.left, tick.right, cfg.pilot_steer_type)
        if self.link.rc_override(steer, throttle):
            self.count("rc_sent")

    def _refresh_status(self, tick: Tick) -> None:
        """Health from the link and the jump guard: link lost, else a position jump (while
        fixes are rejected and ``JUMP_HOLD_S`` after), else ok (with the waiting note before
        the first heartbeat); vehicle/status on a change."""
        link_up = tick.link == "ok"
        if link_up and not self._link_up:
            self._outage_reconnects = 0
            self.log.info("autopilot link up")
        self._link_up = link_up
        jump, until = self._jump_note
        if tick.link == "lost":
            want = ("degraded", self.failsafe.link.status_text)
        elif clock.monotonic() < until:
            want = ("degraded", jump)
        else:
            want = ("ok", "" if link_up else WAITING)
        if want != (self.status, self.message):
            self.set_status(*want)  # type: ignore[arg-type]
            self.publish_status()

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
