"""The vehicle bridge's logic: MAVLink telemetry → state, failsafe, command acks (no Zenoh).

Functional core, imperative shell: :class:`VehicleState` (parsing), :class:`Failsafe`
(timeouts, with an injected clock) and :class:`AckTracker` are plain objects driven by
the node; :class:`MavLink` is the only part doing I/O (pymavlink, MAVLink 2 forced).

Conventions (DESIGN "Frames, units, time"; ArduPilot's MAVLink):

- GLOBAL_POSITION_INT: lat/lon in 1e-7 deg, alt mm, vx north / vy east cm/s (NED),
  hdg compass centidegrees clockwise from north (UINT16_MAX = unknown).
- ATTITUDE: yaw rad NED (clockwise from north), yawspeed rad/s clockwise positive.
  ENU yaw = pi/2 - yaw_ned (``common.geo.ned_yaw_to_enu_yaw``), omega = -yawspeed.
- Forward speed v = projection of the horizontal velocity on the heading:
  ``v = v_east cos(yaw) + v_north sin(yaw)`` (ENU yaw).
- GPS_RAW_INT: fix usable iff fix_type >= 3 (3D); HDOP = eph / 100 (UINT16_MAX = unknown,
  reported as :data:`HDOP_UNKNOWN`).
- HEARTBEAT of the autopilot (``target_system``/``target_component``): armed iff base_mode
  has MAV_MODE_FLAG_SAFETY_ARMED; mode = Rover custom_mode name (0 MANUAL, 4 HOLD, ...).
- SYS_STATUS voltage_battery mV / battery_remaining %; BATTERY_STATUS voltages (mV, the
  sum of the valid entries is the pack voltage) / battery_remaining %; -1 and UINT16_MAX
  mean unknown and leave the previous value.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav2

from common.geo import (
    Origin,
    compass_deg_to_enu_yaw,
    geodetic_to_enu,
    ned_yaw_to_enu_yaw,
    wrap_angle,
)
from common.messages import Odom

UINT16_MAX = 0xFFFF
HDOP_UNKNOWN = 99.99
GCS_SYSID, COMPANION_COMPID = 255, 191  # SYSID_MYGCS; MAV_COMP_ID_ONBOARD_COMPUTER
MODE_NUMBERS: dict[str, int] = {
    e.name.removeprefix("ROVER_MODE_"): k
    for k, e in mav2.enums["ROVER_MODE"].items()
    if not e.name.endswith("ENUM_END")
}
MODE_NAMES: dict[int, str] = {v: k for k, v in MODE_NUMBERS.items()}
RESULT_NAMES: dict[int, str] = {
    k: e.name.removeprefix("MAV_RESULT_") for k, e in mav2.enums["MAV_RESULT"].items()
}
SET_MODE_ACK = mav2.MAVLINK_MSG_ID_SET_MODE  # ArduPilot acks SET_MODE with command = 11


def mode_name(base_mode: int, custom_mode: int) -> str:
    """Rover mode name of a HEARTBEAT's (base_mode, custom_mode); "UNKNOWN" without custom."""
    if not int(base_mode) & mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return "UNKNOWN"
    return MODE_NAMES.get(int(custom_mode), f"MODE_{int(custom_mode)}")


# ----------------------------------------------------------------------------- state


@dataclass
class VehicleState:
    """What the autopilot last told us; ``handle(msg, now)`` folds one MAVLink message in.

    Times (``t_*``) are the caller's clock (monotonic seconds) when the message arrived;
    None = never. Only messages from ``target_system`` are used; the link heartbeat is
    the HEARTBEAT of (``target_system``, ``target_component``).
    """

    target_system: int = 1
    target_component: int = 1
    attitude_max_age_s: float = 1.0  # older ATTITUDE → yaw from GLOBAL_POSITION_INT.hdg
    gps_max_age_s: float = 2.0  # older GPS_RAW_INT → fix not usable

    lat: float | None = None
    lon: float | None = None
    alt_m: float = 0.0
    v_north: float = 0.0
    v_east: float = 0.0
    hdg_yaw: float | None = None  # ENU yaw from hdg
    att_yaw: float | None = None  # ENU yaw from ATTITUDE
    omega: float = 0.0
    fix_type: int = 0
    hdop: float = HDOP_UNKNOWN
    armed: bool = False
    mode: str = "UNKNOWN"
    battery_v: float = 0.0
    battery_pct: float = 0.0
    t_heartbeat: float | None = None
    t_position: float | None = None
    t_attitude: float | None = None
    t_gps: float | None = None

    def handle(self, msg: Any, now: float) -> str | None:
        """Fold in one message; its type when used, None when ignored (other system, unused)."""
        mtype = msg.get_type()
        if msg.get_srcSystem() != self.target_system:
            return None
        if mtype == "HEARTBEAT":
            if msg.get_srcComponent() != self.target_component:
                return None
            if msg.autopilot == mav2.MAV_AUTOPILOT_INVALID:
                return None  # a companion/GCS on the autopilot's system id, not the autopilot
            self.armed = bool(msg.base_mode & mav2.MAV_MODE_FLAG_SAFETY_ARMED)
            self.mode = mode_name(msg.base_mode, msg.custom_mode)
            self.t_heartbeat = now
        elif mtype == "GLOBAL_POSITION_INT":
            self.lat, self.lon = msg.lat * 1e-7, msg.lon * 1e-7
            self.alt_m = msg.alt * 1e-3
            self.v_north, self.v_east = msg.vx * 1e-2, msg.vy * 1e-2
            self.hdg_yaw = (
                None if msg.hdg == UINT16_MAX else float(compass_deg_to_enu_yaw(msg.hdg / 100.0))
            )
            self.t_position = now
        elif mtype == "ATTITUDE":
            self.att_yaw = float(ned_yaw_to_enu_yaw(msg.yaw))
            self.omega = -float(msg.yawspeed)
            self.t_attitude = now
        elif mtype == "GPS_RAW_INT":
            self.fix_type = int(msg.fix_type)
            self.hdop = HDOP_UNKNOWN if msg.eph == UINT16_MAX else msg.eph / 100.0
            self.t_gps = now
        elif mtype == "SYS_STATUS":
            if msg.voltage_battery != UINT16_MAX:
                self.battery_v = msg.voltage_battery / 1000.0
            if 0 <= msg.battery_remaining <= 100:
                self.battery_pct = float(msg.battery_remaining)
        elif mtype == "BATTERY_STATUS":
            cells = [c for c in msg.voltages if c != UINT16_MAX]
            if cells:
                self.battery_v = sum(cells) / 1000.0
            if 0 <= msg.battery_remaining <= 100:
                self.battery_pct = float(msg.battery_remaining)
        else:
            return None
        return mtype

    # -- derived -------------------------------------------------------------------
    def yaw(self, now: float) -> float | None:
        """ENU yaw: ATTITUDE when fresh, else the GLOBAL_POSITION_INT heading, else None."""
        if self.att_yaw is not None and self.t_attitude is not None:
            if now - self.t_attitude <= self.attitude_max_age_s:
                return self.att_yaw
        return self.hdg_yaw if self.hdg_yaw is not None else self.att_yaw

    def yaw_rate(self, now: float) -> float:
        """ENU yaw rate (CCW) from ATTITUDE, 0 when it is stale."""
        if self.t_attitude is None or now - self.t_attitude > self.attitude_max_age_s:
            return 0.0
        return self.omega

    def fix_ok(self, now: float) -> bool:
        return (
            self.fix_type >= mav2.GPS_FIX_TYPE_3D_FIX
            and self.t_gps is not None
            and now - self.t_gps <= self.gps_max_age_s
        )

    def speed(self, yaw: float) -> float:
        """Forward speed (m/s): the ENU velocity projected on the heading ``yaw``."""
        return self.v_east * math.cos(yaw) + self.v_north * math.sin(yaw)

    def odom(self, origin: Origin, now: float, stamp: float | None = None) -> Odom | None:
        """``nav/odom`` about ``origin``; None before a position and a heading arrived."""
        yaw = self.yaw(now)
        if self.lat is None or self.lon is None or yaw is None:
            return None
        e, n, _ = geodetic_to_enu(self.lat, self.lon, self.alt_m, origin)
        kw = {} if stamp is None else {"stamp": stamp}
        return Odom(
            lat=self.lat,
            lon=self.lon,
            x=float(e),
            y=float(n),
            yaw=float(wrap_angle(yaw)),
            v=self.speed(yaw),
            omega=self.yaw_rate(now),
            fix_ok=self.fix_ok(now),
            hdop=float(self.hdop),
            **kw,
        )


# -------------------------------------------------------------------------- failsafe

LinkState = Literal["waiting", "ok", "lost"]


@dataclass(frozen=True)
class Tick:
    """One failsafe decision.

    left/right: the thrust to send now (zero unless fresh and the link is up). fresh: a
    thrust command newer than ``thrust_timeout_s``. link: "waiting" (no autopilot heartbeat
    since start, for less than ``link_timeout_s``), "ok" or "lost". reconnect: reopen the
    connection now. became_stale / link_lost / link_restored: transitions on this tick.
    """

    left: float
    right: float
    fresh: bool
    link: LinkState
    reconnect: bool
    became_stale: bool
    link_lost: bool
    link_restored: bool

    @property
    def link_ok(self) -> bool:
        return self.link == "ok"


class Failsafe:
    """Thrust freshness and autopilot link watchdog, on an injected clock.

    - ``thrust(l, r)`` when a ``control/thrust`` arrives; older than ``thrust_timeout_s``
      (by the time it was *received*, so clocks of other machines do not matter) →
      zero thrust.
    - ``heartbeat()`` on each autopilot HEARTBEAT; none for ``link_timeout_s`` → link
      "lost": zero thrust, and ``reconnect`` once per ``link_timeout_s`` while it stays
      lost (also when no heartbeat ever came). ``reopened()`` restarts that period.
    """

    def __init__(
        self,
        thrust_timeout_s: float = 0.5,
        link_timeout_s: float = 2.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not (thrust_timeout_s > 0 and link_timeout_s > 0):
            raise ValueError("Failsafe: timeouts must be > 0")
        self.thrust_timeout_s = thrust_timeout_s
        self.link_timeout_s = link_timeout_s
        self.clock = clock
        self._lock = threading.Lock()
        self._cmd = (0.0, 0.0)
        self._t_cmd: float | None = None
        self._t_hb: float | None = None
        self._t_open = clock()
        self._was_fresh = False
        self._was_link: LinkState = "waiting"

    def thrust(self, left: float, right: float) -> None:
        with self._lock:
            self._cmd = (float(left), float(right))
            self._t_cmd = self.clock()

    def heartbeat(self) -> None:
        with self._lock:
            self._t_hb = self.clock()

    def reopened(self) -> None:
        with self._lock:
            self._t_open = self.clock()

    def link_state(self, now: float | None = None) -> LinkState:
        now = self.clock() if now is None else now
        if self._t_hb is not None and now - self._t_hb <= self.link_timeout_s:
            return "ok"
        if self._t_hb is None and self._was_link == "waiting":
            if now - self._t_open <= self.link_timeout_s:
                return "waiting"
        return "lost"

    def fresh(self, now: float | None = None) -> bool:
        now = self.clock() if now is None else now
        return self._t_cmd is not None and now - self._t_cmd <= self.thrust_timeout_s

    def tick(self) -> Tick:
        """Decide what to send now and whether to reconnect (call at the RC rate)."""
        with self._lock:
            now = self.clock()
            fresh = self.fresh(now)
            link = self.link_state(now)
            reconnect = False
            if link == "lost":
                since = max(self._t_hb if self._t_hb is not None else -math.inf, self._t_open)
                if now - since >= self.link_timeout_s:
                    reconnect = True
                    self._t_open = now
            left, right = self._cmd if (fresh and link == "ok") else (0.0, 0.0)
            out = Tick(
                left=left,
                right=right,
                fresh=fresh,
                link=link,
                reconnect=reconnect,
                became_stale=self._was_fresh and not fresh,
                link_lost=self._was_link != "lost" and link == "lost",
                link_restored=self._was_link == "lost" and link == "ok",
            )
            self._was_fresh, self._was_link = fresh, link
            return out


# ---------------------------------------------------------------------- command acks


class _Waiter:
    def __init__(self, command: int) -> None:
        self.command = command
        self.result: int | None = None
        self.event = threading.Event()


class AckTracker:
    """Matches COMMAND_ACKs (by command id) to the threads waiting for them."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._waiting: dict[int, list[_Waiter]] = {}

    def expect(self, command: int) -> _Waiter:
        """Register interest before sending ``command`` (so a fast ack is never missed)."""
        w = _Waiter(command)
        with self._lock:
            self._waiting.setdefault(command, []).append(w)
        return w

    def cancel(self, w: _Waiter) -> None:
        with self._lock:
            lst = self._waiting.get(w.command, [])
            if w in lst:
                lst.remove(w)

    def on_ack(self, command: int, result: int) -> bool:
        """Deliver an ack; True when someone was waiting. IN_PROGRESS keeps them waiting."""
        if result == mav2.MAV_RESULT_IN_PROGRESS:
            return bool(self._waiting.get(command))
        with self._lock:
            waiters = self._waiting.pop(command, [])
        for w in waiters:
            w.result = result
            w.event.set()
        return bool(waiters)


def await_ack(
    tracker: AckTracker,
    command: int,
    send: Callable[[int], None],
    timeout_s: float = 1.5,
    resend_s: float = 0.5,
) -> tuple[bool, str | None]:
    """Send (``send(confirmation)``), resending every ``resend_s`` until acked or
    ``timeout_s``; (ok, error) with the MAV_RESULT name or "no COMMAND_ACK" on failure."""
    w = tracker.expect(command)
    t_end = time.monotonic() + timeout_s
    confirmation = 0
    try:
        while True:
            send(confirmation)
            left = t_end - time.monotonic()
            if w.event.wait(max(0.0, min(resend_s, left))):
                break
            if time.monotonic() >= t_end:
                return False, f"no COMMAND_ACK within {timeout_s:g} s"
            confirmation = min(confirmation + 1, 255)
    finally:
        tracker.cancel(w)
    assert w.result is not None
    if w.result == mav2.MAV_RESULT_ACCEPTED:
        return True, None
    return False, f"autopilot answered {RESULT_NAMES.get(w.result, str(w.result))}"


# ---------------------------------------------------------------------------- MAVLink


def parse_url(url: str, default_baud: int = 57600) -> tuple[str, int]:
    """pymavlink device string and baud of a bridge URL.

    ``udpout:host:port``, ``udpin:host:port``, ``tcp:host:port`` pass through; a serial
    device may carry its baud after a comma (``/dev/ttyUSB0,57600``).
    """
    url = url.strip()
    if not url:
        raise ValueError("empty MAVLink URL")
    if url.startswith(("udpout:", "udpin:", "udp:", "tcp:", "tcpin:")):
        scheme, _, rest = url.partition(":")
        host, _, port = rest.rpartition(":")
        if not host or not port.isdigit():
            raise ValueError(f"MAVLink URL {url!r}: expected {scheme}:HOST:PORT")
        return url, default_baud
    if ":" in url:
        raise ValueError(f"MAVLink URL {url!r}: scheme must be udpout, udpin, udp, tcp or tcpin")
    dev, _, baud = url.partition(",")
    if baud and not baud.isdigit():
        raise ValueError(f"MAVLink URL {url!r}: baud {baud!r} is not a number")
    return dev, int(baud) if baud else default_baud


class MavLink:
    """One MAVLink 2 connection as the companion (sysid 255, compid 191).

    Sends are serialised by a lock (timers, the command handler and the RC loop share
    it); ``recv`` and ``reopen`` belong to one reader thread.
    """

    def __init__(
        self,
        url: str,
        source_system: int = GCS_SYSID,
        source_component: int = COMPANION_COMPID,
        target_system: int = 1,
        target_component: int = 1,
        baud: int = 57600,
    ) -> None:
        self.url = url
        self.device, self.baud = parse_url(url, baud)
        self.source_system, self.source_component = source_system, source_component
        self.target_system, self.target_component = target_system, target_component
        self._lock = threading.Lock()
        self.conn: Any = None
        self.opens = 0

    # -- lifecycle -------------------------------------------------------------
    def open(self) -> None:
        """Open the connection (raises OSError/ValueError when it cannot)."""
        conn = mavutil.mavlink_connection(
            self.device,
            baud=self.baud,
            source_system=self.source_system,
            source_component=self.source_component,
            retries=0,  # tcp: one attempt; the node retries on its own schedule
            autoreconnect=False,
        )
        # MAVLink 2 on this link whatever pymavlink's global dialect is (as the emulator).
        conn.mav = mav2.MAVLink(
            conn, srcSystem=self.source_system, srcComponent=self.source_component
        )
        conn.mav.robust_parsing = True
        conn.WIRE_PROTOCOL_VERSION = "2.0"
        conn.first_byte = False
        with self._lock:
            self.conn = conn
        self.opens += 1

    def close(self) -> None:
        with self._lock:
            conn, self.conn = self.conn, None
        if conn is not None:
            try:
                conn.close()
            except OSError:
                pass

    def reopen(self) -> None:
        self.close()
        self.open()

    @property
    def is_open(self) -> bool:
        return self.conn is not None

    # -- receive ---------------------------------------------------------------
    def recv(self, timeout: float = 0.1) -> Any:
        """The next message (BAD_DATA included), or None after ``timeout`` s of silence."""
        conn = self.conn
        if conn is None:
            time.sleep(timeout)
            return None
        msg = conn.recv_msg()
        if msg is None:
            conn.select(timeout)
            msg = conn.recv_msg()
        return msg

    # -- send --------------------------------------------------------------------
    def _send(self, fn_name: str, *args: Any) -> bool:
        with self._lock:
            if self.conn is None:
                return False
            getattr(self.conn.mav, fn_name)(*args)
            return True

    def heartbeat(self) -> bool:
        """The companion's HEARTBEAT (ONBOARD_CONTROLLER, AUTOPILOT_INVALID, ACTIVE)."""
        return self._send(
            "heartbeat_send",
            mav2.MAV_TYPE_ONBOARD_CONTROLLER,
            mav2.MAV_AUTOPILOT_INVALID,
            0,
            0,
            mav2.MAV_STATE_ACTIVE,
        )

    def rc_override(self, steer_pwm: int, throttle_pwm: int) -> bool:
        """RC_CHANNELS_OVERRIDE: ch1 steering, ch3 throttle; other channels unchanged."""
        u = UINT16_MAX
        return self._send(
            "rc_channels_override_send",
            self.target_system,
            self.target_component,
            int(steer_pwm),
            u,
            int(throttle_pwm),
            u,
            u,
            u,
            u,
            u,
        )

    def command_long(self, command: int, *params: float, confirmation: int = 0) -> bool:
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        return self._send(
            "command_long_send",
            self.target_system,
            self.target_component,
            command,
            confirmation,
            *p,
        )

    def set_mode(self, custom_mode: int) -> bool:
        return self._send(
            "set_mode_send",
            self.target_system,
            mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            int(custom_mode),
        )
