"""ArduPilot-Rover-like autopilot emulator (boat frame, skid steering) over MAVLink 2 / UDP.

The simulator gives the onboard ``vehicle`` bridge (pymavlink, system id 255)
the same MAVLink interface a Pixhawk running ArduPilot Rover with
``FRAME_CLASS=2`` (boat) and two skid-steer thrusters would (DESIGN "Device
interfaces"). It listens on ``udpin:127.0.0.1:14550``-style endpoints and,
like any pymavlink ``udpin`` socket, sends to every address it has received
from (so nothing is sent before the bridge's first packet).

Emulated ArduPilot Rover behaviour (references: Rover/mode.cpp,
Rover/failsafe.cpp, Rover/Rover.cpp ``gcs_failsafe_check``,
Rover/AP_Arming_Rover.cpp, libraries/GCS_MAVLink ``handle_set_mode`` /
``handle_rc_channels_override``):

- HEARTBEAT: ``MAV_TYPE_SURFACE_BOAT``, ``MAV_AUTOPILOT_ARDUPILOTMEGA``,
  custom_mode = Rover mode number (MANUAL 0, HOLD 4), base_mode has
  ``CUSTOM_MODE_ENABLED``, ``MANUAL_INPUT_ENABLED`` in MANUAL and
  ``SAFETY_ARMED`` when armed; system_status STANDBY / ACTIVE / CRITICAL
  (failsafe active).
- Modes: only MANUAL and HOLD exist here; SET_MODE (acked, as ArduPilot does,
  with a COMMAND_ACK whose ``command`` is 11, the SET_MODE message id) and
  ``MAV_CMD_DO_SET_MODE`` with ``CUSTOM_MODE_ENABLED``. Any other mode number
  (AUTO, GUIDED, ...) is answered ``MAV_RESULT_FAILED`` like a mode whose
  entry checks fail. HOLD outputs zero thrust.
- Arming: ``MAV_CMD_COMPONENT_ARM_DISARM`` (param1 1 arm / 0 disarm) →
  ACCEPTED. Rover skips the GPS pre-arm checks in modes that need neither
  position nor velocity (MANUAL, HOLD), so by default arming needs no fix.
  ``AutopilotConfig.arming_requires_fix=True`` emulates a mode/parameter set
  that does: without a fix arming answers ``MAV_RESULT_FAILED`` (what
  ArduPilot returns for failed pre-arm checks, not DENIED) unless param2 is
  the force magic 2989. Disarming is always accepted. Commands are accepted
  from any system id (as ArduPilot does); unknown commands → UNSUPPORTED.
- RC_CHANNELS_OVERRIDE: accepted only from ``gcs_sysid`` (ArduPilot
  ``SYSID_MYGCS``, default 255); others are ignored and counted in
  ``counters["ignored_sysid"]``. Per MAVLink, a field of UINT16_MAX leaves the
  channel unchanged and 0 releases it. Each channel override expires after
  ``rc_timeout_s`` (ArduPilot ``RC_OVERRIDE_TIME``); a released/expired
  channel reads trim (1500), i.e. neutral, since no RC receiver is emulated.
- Pilot input (``Mode::get_pilot_input`` / ``get_pilot_desired_steering_and_
  throttle``): PWM → [-1, 1] with RC_MIN 1100, RC_TRIM 1500, RC_MAX 1900 and
  an optional dead zone (``rc_deadzone_pwm``, ArduPilot's RCx_DZ; default 0
  so that s = (ch1 - 1500) / 400 and t = (ch3 - 1500) / 400 exactly).
  ``pilot_steer_type`` is PILOT_STEER_TYPE: 3 (default here: steering
  direction unchanged when reversing, left = t + s always) or 0 (ArduPilot's
  own default: steering sign flips while throttle < 0). The real boat must
  carry the same PILOT_STEER_TYPE as this config.
- Skid-steer mixing: if |s| + |t| > 1, both are divided by |s| + |t|
  (Rover's ``Mode::get_pilot_desired_steering_and_throttle`` does this for
  skid-steering vehicles, so AP_MotorsUGV then never saturates), then
  left = t + s, right = t - s (AP_MotorsUGV ``output_skid_steering``).
  Positive steering = turn right (clockwise), so the left thruster runs
  faster. Thrust is honoured only when armed and in MANUAL; disarmed or
  HOLD → (0, 0).
- GCS failsafe: after a first HEARTBEAT from ``gcs_sysid``, if none arrives for
  ``failsafe_timeout_s`` (one number standing for ArduPilot's
  FS_GCS_TIMEOUT + FS_TIMEOUT) with FS_ACTION = Hold: RC overrides are
  cleared and the mode becomes HOLD; it stays HOLD when heartbeats return
  until a mode change. As in Rover, it does not trigger while already in HOLD,
  but switching out of HOLD while the loss persists triggers it again.
- MAV_CMD_DO_SET_SERVO: (time, channel, pwm) appended to ``servo_events``;
  channels 1..16, except the thruster outputs ``motor_servo_channels``
  (ArduPilot refuses DO_SET_SERVO on channels assigned to a function) →
  FAILED.
- Signing (ArduPilot's MAVLink 2 signing, ``GCS_Signing.cpp``): with
  ``signing_key_file`` (the bridge's key file format, ``services.vehicle.signing``)
  every packet sent is signed and every packet received must carry a valid signature,
  except RADIO_STATUS / RADIO (which ArduPilot accepts unsigned from SiK radios);
  rejected ones are counted in ``counters["unsigned"]`` / ``counters["bad_signature"]``
  (not in ``"bad"``) and ignored. The key is configured, not set over the link.
- Telemetry at configured rates: HEARTBEAT, SYS_STATUS, BATTERY_STATUS,
  GPS_RAW_INT (noisy fix: lat/lon 1e7 deg, eph = HDOP x 100, fix_type 3, or
  1 = NO_FIX with the last fixed position during an outage, as a connected
  receiver without fix reports), GLOBAL_POSITION_INT (the sample's "EKF"
  position; vx north / vy east cm/s NED, hdg compass cdeg), ATTITUDE (NED
  yaw, clockwise-positive yawspeed; roll/pitch 0).

Simplified / not emulated: no parameters protocol, missions, GUIDED/AUTO,
MANUAL_CONTROL, SET_MESSAGE_INTERVAL / REQUEST_DATA_STREAM (rates are fixed
by config), STATUSTEXT, RC receiver and throttle failsafe, battery failsafe,
EKF (GLOBAL_POSITION_INT is the sample as given, also during a GPS outage),
throttle slew rate / MOT_THR_MAX, SETUP_SIGNING and ArduPilot's exemption of its USB
channel (0) from signing. Battery: open-circuit voltage
linear in state of charge from ``v_full`` (16.8 V, 4S) to ``v_empty``
(13.2 V), no sag; power = idle + (full - idle) x mean(|left|, |right|),
integrated in ``update``; current = power / voltage.

Faults: ``link_down = True`` drops every received packet (counted in
``counters["dropped"]``) and sends nothing; the GCS failsafe then fires as on
a real link loss.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav2

from common.geo import enu_yaw_to_compass_deg, enu_yaw_to_ned_yaw
from services.vehicle.signing import (
    ARDUPILOT_UNSIGNED_OK,
    attach_mavlink2,
    load_signing_key,
    signature_failure,
)

MODE_NUMBERS = {"MANUAL": mav2.ROVER_MODE_MANUAL, "HOLD": mav2.ROVER_MODE_HOLD}
MODE_NAMES = {v: k for k, v in MODE_NUMBERS.items()}
FORCE_ARM_MAGIC = 2989.0
UINT16_MAX = 0xFFFF
PWM_MIN, PWM_TRIM, PWM_MAX = 1100, 1500, 1900
STEER_CH, THROTTLE_CH = 1, 3
_SENSORS = (
    mav2.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mav2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mav2.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mav2.MAV_SYS_STATUS_SENSOR_GPS
    | mav2.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mav2.MAV_SYS_STATUS_SENSOR_BATTERY
    | mav2.MAV_SYS_STATUS_AHRS
)


@dataclass
class AutopilotConfig:
    """Emulator settings; names in comments are the ArduPilot parameters they stand for."""

    endpoint: str = "udpin:127.0.0.1:14550"
    system_id: int = 1  # SYSID_THISMAV
    component_id: int = 1  # MAV_COMP_ID_AUTOPILOT1
    gcs_sysid: int = 255  # SYSID_MYGCS
    failsafe_timeout_s: float = 3.0  # FS_GCS_TIMEOUT (+ FS_TIMEOUT)
    rc_timeout_s: float = 0.4  # RC_OVERRIDE_TIME (0.4 on the boat: neutral within 0.5 s)
    rc_deadzone_pwm: int = 0  # RC1_DZ / RC3_DZ
    pilot_steer_type: int = 3  # PILOT_STEER_TYPE: 0 default (reversed when reversing), 3 unchanged
    arming_requires_fix: bool = False
    motor_servo_channels: tuple[int, ...] = (1, 3)  # SERVOn_FUNCTION = ThrottleLeft/Right
    signing_key_file: str = ""  # the MAVLink 2 signing key (as the bridge's); "" = off
    rates_hz: dict[str, float] = field(
        default_factory=lambda: {
            "HEARTBEAT": 1.0,
            "SYS_STATUS": 1.0,
            "BATTERY_STATUS": 1.0,
            "GPS_RAW_INT": 5.0,
            "GLOBAL_POSITION_INT": 10.0,
            "ATTITUDE": 10.0,
        }
    )
    capacity_wh: float = 100.0
    v_full: float = 16.8
    v_empty: float = 13.2
    idle_w: float = 5.0
    full_thrust_w: float = 400.0

    def __post_init__(self) -> None:
        if self.pilot_steer_type not in (0, 3):
            raise ValueError("AutopilotConfig.pilot_steer_type: only 0 and 3 are emulated")
        if not (self.capacity_wh > 0 and self.v_full > self.v_empty > 0):
            raise ValueError("AutopilotConfig: need capacity_wh > 0 and v_full > v_empty > 0")
        for name, hz in self.rates_hz.items():
            if not (math.isfinite(hz) and hz >= 0):
                raise ValueError(f"AutopilotConfig.rates_hz[{name!r}] must be >= 0, got {hz}")


@dataclass
class NavSample:
    """The simulated vehicle state the autopilot reports.

    ``lat``/``lon``/``alt_m``: the "EKF" position (WGS84 deg, m); ``yaw``: ENU
    rad; ``yaw_rate``: rad/s CCW; ``vx_east``/``vy_north``: m/s; the GNSS
    receiver: ``fix_ok``, ``hdop``, noisy ``gps_lat``/``gps_lon``, ``satellites``.
    """

    lat: float
    lon: float
    alt_m: float = 0.0
    yaw: float = 0.0
    yaw_rate: float = 0.0
    vx_east: float = 0.0
    vy_north: float = 0.0
    fix_ok: bool = True
    hdop: float = 0.8
    gps_lat: float | None = None
    gps_lon: float | None = None
    satellites: int = 12


class Autopilot:
    """The emulator. Call ``poll(now)`` and ``update(now, sample)`` from the sim loop."""

    def __init__(self, cfg: AutopilotConfig | None = None) -> None:
        self.cfg = cfg or AutopilotConfig()
        key_file = self.cfg.signing_key_file
        key = load_signing_key(key_file, "AutopilotConfig.signing_key_file") if key_file else None
        self.conn = mavutil.mavlink_connection(
            self.cfg.endpoint,
            source_system=self.cfg.system_id,
            source_component=self.cfg.component_id,
        )
        self.signing = key is not None
        # MAVLink 2 on this link regardless of how (or whether) pymavlink's global
        # dialect was chosen, without touching os.environ for other modules.
        self.mav = attach_mavlink2(
            self.conn,
            self.cfg.system_id,
            self.cfg.component_id,
            key,
            unsigned_ok=lambda mav, msg_id: msg_id in ARDUPILOT_UNSIGNED_OK,
        )

        self.armed = False
        self.mode = "MANUAL"
        self.link_down = False
        self.failsafe_active = False  # heartbeat loss in progress
        self.servo_events: list[tuple[float, int, int]] = []
        self.counters = {
            "rx": 0,
            "ignored_sysid": 0,
            "bad": 0,
            "unsigned": 0,
            "bad_signature": 0,
            "tx": 0,
            "dropped": 0,
        }

        self._rc: dict[int, tuple[int, float]] = {}  # channel -> (pwm, time set)
        self._last_gcs_hb: float | None = None
        self._fs_triggered = False
        self._boot: float | None = None
        self._now = 0.0
        self._next_due: dict[str, float] = {}
        self._last_update: float | None = None
        self._sample: NavSample | None = None
        self._last_fix: tuple[float, float, float] | None = None  # gps lat, lon, alt
        self._home_alt: float | None = None
        self.energy_used_wh = 0.0
        self.charge_used_mah = 0.0
        self.power_w = 0.0

    # ------------------------------------------------------------------ API

    def close(self) -> None:
        self.conn.close()

    def poll(self, now: float) -> int:
        """Read and handle every pending packet without blocking; returns how many were read."""
        self._tick(now)
        n = 0
        for _ in range(10000):
            try:
                msg = self.conn.recv_msg()
            except Exception:  # noqa: BLE001 - a malformed datagram must not kill the sim
                self.counters["bad"] += 1
                continue
            if msg is None:
                break
            n += 1
            if self.link_down:
                self.counters["dropped"] += 1
                continue
            if msg.get_type() == "BAD_DATA":
                self.counters[(signature_failure(msg) if self.signing else None) or "bad"] += 1
                continue
            self.counters["rx"] += 1
            self._handle(msg, now)
        self._check_failsafe(now)
        return n

    def update(self, now: float, sample: NavSample | None = None) -> None:
        """Integrate the battery, run the failsafe check, send due telemetry."""
        self._tick(now)
        if sample is not None:
            self._sample = sample
            if sample.fix_ok:
                glat = sample.lat if sample.gps_lat is None else sample.gps_lat
                glon = sample.lon if sample.gps_lon is None else sample.gps_lon
                self._last_fix = (glat, glon, sample.alt_m)
                if self._home_alt is None:
                    self._home_alt = sample.alt_m
        self._check_failsafe(now)
        left, right = self.thrust(now)
        self.power_w = self.cfg.idle_w + (self.cfg.full_thrust_w - self.cfg.idle_w) * 0.5 * (
            abs(left) + abs(right)
        )
        if self._last_update is not None and now > self._last_update:
            dt = now - self._last_update
            volts = self.voltage()
            self.energy_used_wh = min(
                self.cfg.capacity_wh, self.energy_used_wh + self.power_w * dt / 3600.0
            )
            self.charge_used_mah += (self.power_w / volts) * dt / 3.6
        self._last_update = now
        for name, hz in self.cfg.rates_hz.items():
            if hz <= 0:
                continue
            due = self._next_due.get(name, now)
            if now + 1e-9 < due:
                continue
            period = 1.0 / hz
            self._next_due[name] = due + period if now - due < period else now + period
            self._send_telemetry(name, now)

    def thrust(self, now: float | None = None) -> tuple[float, float]:
        """(left, right) thruster commands in [-1, 1] (0 unless armed and in MANUAL)."""
        t_now = self._now if now is None else now
        if not self.armed or self.mode != "MANUAL":
            return 0.0, 0.0
        steer = self._pwm_to_norm(self._rc_pwm(STEER_CH, t_now))
        thr = self._pwm_to_norm(self._rc_pwm(THROTTLE_CH, t_now))
        if self.cfg.pilot_steer_type == 0 and thr < 0:
            steer = -steer
        sat = abs(steer) + abs(thr)
        if sat > 1.0:
            steer /= sat
            thr /= sat
        left = max(-1.0, min(1.0, thr + steer))
        right = max(-1.0, min(1.0, thr - steer))
        return left, right

    def voltage(self) -> float:
        return self.cfg.v_empty + (self.cfg.v_full - self.cfg.v_empty) * self.state_of_charge()

    def state_of_charge(self) -> float:
        return max(0.0, 1.0 - self.energy_used_wh / self.cfg.capacity_wh)

    @property
    def custom_mode(self) -> int:
        return MODE_NUMBERS[self.mode]

    # ------------------------------------------------------------ internals

    def _tick(self, now: float) -> None:
        if self._boot is None:
            self._boot = now
        self._now = now

    def _boot_ms(self, now: float) -> int:
        return max(0, int(round((now - (self._boot or now)) * 1000.0))) & 0xFFFFFFFF

    def _rc_pwm(self, ch: int, now: float) -> int:
        v = self._rc.get(ch)
        if v is None or v[0] == 0 or now - v[1] > self.cfg.rc_timeout_s:
            return PWM_TRIM
        return v[0]

    def _pwm_to_norm(self, pwm: int) -> float:
        """ArduPilot RC_Channel::pwm_to_angle_dz_trim, normalised to [-1, 1]."""
        dz = self.cfg.rc_deadzone_pwm
        p = min(max(pwm, PWM_MIN), PWM_MAX)
        hi, lo = PWM_TRIM + dz, PWM_TRIM - dz
        if p > hi:
            return (p - hi) / (PWM_MAX - hi)
        if p < lo:
            return (p - lo) / (lo - PWM_MIN)
        return 0.0

    def _check_failsafe(self, now: float) -> None:
        if self._last_gcs_hb is None:
            return
        lost = now - self._last_gcs_hb >= self.cfg.failsafe_timeout_s
        self.failsafe_active = lost
        if not lost:
            self._fs_triggered = False
            return
        if not self._fs_triggered and self.mode != "HOLD":
            self._fs_triggered = True
            self._rc.clear()
            self.mode = "HOLD"

    def _for_us(self, target_system: int) -> bool:
        return target_system in (0, self.cfg.system_id)

    def _handle(self, msg, now: float) -> None:  # noqa: ANN001
        t = msg.get_type()
        src = msg.get_srcSystem()
        if t == "HEARTBEAT":
            if src == self.cfg.gcs_sysid:
                self._last_gcs_hb = now
        elif t == "RC_CHANNELS_OVERRIDE":
            if src != self.cfg.gcs_sysid:
                self.counters["ignored_sysid"] += 1
                return
            if not self._for_us(msg.target_system):
                return
            for ch in range(1, 9):
                v = getattr(msg, f"chan{ch}_raw")
                if v != UINT16_MAX:
                    self._rc[ch] = (int(v), now)
        elif t == "SET_MODE":
            if not self._for_us(msg.target_system):
                return
            result = self._set_mode_common(msg.base_mode, msg.custom_mode)
            self._ack(mav2.MAVLINK_MSG_ID_SET_MODE, result, msg)
        elif t in ("COMMAND_LONG", "COMMAND_INT"):
            if not self._for_us(msg.target_system):
                return
            result = self._command(msg, now)
            self._ack(msg.command, result, msg)

    def _set_mode_common(self, base_mode: int, custom_mode: int) -> int:
        if not int(base_mode) & mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return mav2.MAV_RESULT_UNSUPPORTED
        name = MODE_NAMES.get(int(custom_mode))
        if name is None:
            return mav2.MAV_RESULT_FAILED
        self.mode = name
        return mav2.MAV_RESULT_ACCEPTED

    def _command(self, msg, now: float) -> int:  # noqa: ANN001
        cmd = msg.command
        if cmd == mav2.MAV_CMD_COMPONENT_ARM_DISARM:
            if msg.param1 == 1.0:
                fix = self._sample is not None and self._sample.fix_ok
                if self.cfg.arming_requires_fix and not fix and msg.param2 != FORCE_ARM_MAGIC:
                    return mav2.MAV_RESULT_FAILED
                self.armed = True
                return mav2.MAV_RESULT_ACCEPTED
            if msg.param1 == 0.0:
                self.armed = False
                return mav2.MAV_RESULT_ACCEPTED
            return mav2.MAV_RESULT_DENIED
        if cmd == mav2.MAV_CMD_DO_SET_MODE:
            return self._set_mode_common(int(msg.param1), int(msg.param2))
        if cmd == mav2.MAV_CMD_DO_SET_SERVO:
            ch, pwm = int(msg.param1), int(msg.param2)
            if not 1 <= ch <= 16 or ch in self.cfg.motor_servo_channels:
                return mav2.MAV_RESULT_FAILED
            self.servo_events.append((now, ch, pwm))
            return mav2.MAV_RESULT_ACCEPTED
        return mav2.MAV_RESULT_UNSUPPORTED

    def _ack(self, command: int, result: int, msg) -> None:  # noqa: ANN001
        self._send(
            self.mav.command_ack_send,
            command,
            result,
            0,
            0,
            msg.get_srcSystem(),
            msg.get_srcComponent(),
        )

    def _send(self, fn, *args, **kwargs) -> None:  # noqa: ANN001
        if self.link_down:
            return
        fn(*args, **kwargs)
        self.counters["tx"] += 1

    def _send_telemetry(self, name: str, now: float) -> None:
        s = self._sample
        if name == "HEARTBEAT":
            base = mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            if self.mode == "MANUAL":
                base |= mav2.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
            if self.armed:
                base |= mav2.MAV_MODE_FLAG_SAFETY_ARMED
            if self.failsafe_active:
                status = mav2.MAV_STATE_CRITICAL
            else:
                status = mav2.MAV_STATE_ACTIVE if self.armed else mav2.MAV_STATE_STANDBY
            self._send(
                self.mav.heartbeat_send,
                mav2.MAV_TYPE_SURFACE_BOAT,
                mav2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                base,
                self.custom_mode,
                status,
            )
        elif name == "SYS_STATUS":
            health = (
                _SENSORS
                if (s is not None and s.fix_ok)
                else _SENSORS & ~mav2.MAV_SYS_STATUS_SENSOR_GPS
            )
            self._send(
                self.mav.sys_status_send,
                _SENSORS,
                _SENSORS,
                health,
                100,
                int(round(self.voltage() * 1000)),
                int(round(self.power_w / self.voltage() * 100)),
                int(round(self.state_of_charge() * 100)),
                0,
                0,
                0,
                0,
                0,
                0,
            )
        elif name == "BATTERY_STATUS":
            voltages = [min(65534, int(round(self.voltage() * 1000)))] + [UINT16_MAX] * 9
            self._send(
                self.mav.battery_status_send,
                0,
                mav2.MAV_BATTERY_FUNCTION_ALL,
                mav2.MAV_BATTERY_TYPE_LIPO,
                0x7FFF,  # temperature unknown
                voltages,
                int(round(self.power_w / self.voltage() * 100)),
                int(round(self.charge_used_mah)),
                int(round(self.energy_used_wh * 36.0)),  # hJ
                int(round(self.state_of_charge() * 100)),
            )
        elif s is None:
            return
        elif name == "GPS_RAW_INT":
            speed = math.hypot(s.vx_east, s.vy_north)
            cog = enu_yaw_to_compass_deg(math.atan2(s.vy_north, s.vx_east))
            if s.fix_ok and self._last_fix is not None:
                lat, lon, alt = self._last_fix
                fix_type, eph = mav2.GPS_FIX_TYPE_3D_FIX, min(65534, int(round(s.hdop * 100)))
            else:
                lat, lon, alt = self._last_fix or (0.0, 0.0, 0.0)
                fix_type, eph = mav2.GPS_FIX_TYPE_NO_FIX, UINT16_MAX
            self._send(
                self.mav.gps_raw_int_send,
                int(now * 1e6),
                fix_type,
                int(round(lat * 1e7)),
                int(round(lon * 1e7)),
                int(round(alt * 1000)),
                eph,
                UINT16_MAX,
                int(round(speed * 100)),
                int(round(cog * 100)) % 36000,
                int(s.satellites),
            )
        elif name == "GLOBAL_POSITION_INT":
            hdg = int(round(enu_yaw_to_compass_deg(s.yaw) * 100)) % 36000
            rel = s.alt_m - (self._home_alt if self._home_alt is not None else s.alt_m)
            self._send(
                self.mav.global_position_int_send,
                self._boot_ms(now),
                int(round(s.lat * 1e7)),
                int(round(s.lon * 1e7)),
                int(round(s.alt_m * 1000)),
                int(round(rel * 1000)),
                int(round(s.vy_north * 100)),  # NED x = north
                int(round(s.vx_east * 100)),  # NED y = east
                0,
                hdg,
            )
        elif name == "ATTITUDE":
            self._send(
                self.mav.attitude_send,
                self._boot_ms(now),
                0.0,
                0.0,
                float(enu_yaw_to_ned_yaw(s.yaw)),
                0.0,
                0.0,
                -float(s.yaw_rate),
            )
