"""services.vehicle.bridge: MAVLink parsing, the failsafe on a fake clock, acks, the link.

Messages are built with pymavlink's MAVLink 2 classes and sent through a real
pack/parse (so the source system/component are in the header, as on the wire).
Expected values are derived by hand: compass hdg 90 deg = ENU yaw 0; NED yaw 0 (north)
= ENU yaw pi/2; NED velocity x = north; yawspeed is clockwise positive.
"""

from __future__ import annotations

import math
import threading

import pytest
from helpers import free_port, wait_for
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav2

from common.geo import Origin
from services.vehicle.bridge import (
    HDOP_UNKNOWN,
    AckTracker,
    Failsafe,
    MavLink,
    VehicleState,
    await_ack,
    mode_name,
    parse_url,
)

LAT, LON = 47.3769, 8.5417
CUSTOM = mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
ARMED = mav2.MAV_MODE_FLAG_SAFETY_ARMED


def wire(msg, src: int = 1, comp: int = 1):  # noqa: ANN001, ANN201
    """Pack ``msg`` as (src, comp) would and parse it back: a message as received."""
    tx = mav2.MAVLink(None, srcSystem=src, srcComponent=comp)
    buf = msg.pack(tx)
    assert buf[0] == 0xFD  # MAVLink 2 framing
    out = mav2.MAVLink(None).parse_buffer(bytearray(buf))
    assert out and len(out) == 1
    return out[0]


def heartbeat(base: int = CUSTOM, custom: int = 0, autopilot: int = 3, **kw):  # noqa: ANN003
    m = mav2.MAVLink_heartbeat_message(mav2.MAV_TYPE_SURFACE_BOAT, autopilot, base, custom, 4, 3)
    return wire(m, **kw)


def gpi(lat=LAT, lon=LON, vx=0, vy=0, hdg=9000, alt_mm=406000, **kw):  # noqa: ANN001, ANN003, ANN201
    lat_i, lon_i = round(lat * 1e7), round(lon * 1e7)
    m = mav2.MAVLink_global_position_int_message(0, lat_i, lon_i, alt_mm, 0, vx, vy, 0, hdg)
    return wire(m, **kw)


def attitude(yaw_ned: float, yawspeed: float = 0.0):  # noqa: ANN201
    return wire(mav2.MAVLink_attitude_message(0, 0.0, 0.0, yaw_ned, 0.0, 0.0, yawspeed))


def gps_raw(fix_type: int, eph: int):  # noqa: ANN201
    m = mav2.MAVLink_gps_raw_int_message(0, fix_type, 0, 0, 0, eph, 65535, 0, 0, 10)
    return wire(m)


# ------------------------------------------------------------------------- parsing


def test_heartbeat_armed_and_mode() -> None:
    s = VehicleState()
    assert s.handle(heartbeat(CUSTOM | ARMED, 4), 1.0) == "HEARTBEAT"
    assert (s.armed, s.mode, s.t_heartbeat) == (True, "HOLD", 1.0)
    s.handle(heartbeat(CUSTOM | mav2.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED, 0), 2.0)
    assert (s.armed, s.mode) == (False, "MANUAL")
    s.handle(heartbeat(CUSTOM, 10), 3.0)
    assert s.mode == "AUTO"
    assert mode_name(0, 0) == "UNKNOWN"  # no custom mode flag
    assert mode_name(CUSTOM, 99) == "MODE_99"


def test_heartbeats_of_others_are_ignored() -> None:
    s = VehicleState()
    assert s.handle(heartbeat(CUSTOM | ARMED, 4, src=2), 1.0) is None  # another vehicle
    assert s.handle(heartbeat(CUSTOM | ARMED, 4, comp=154), 1.0) is None  # a gimbal, say
    assert s.handle(heartbeat(CUSTOM | ARMED, 4, autopilot=mav2.MAV_AUTOPILOT_INVALID), 1.0) is None
    assert s.t_heartbeat is None and not s.armed
    assert s.handle(gpi(src=255), 1.0) is None  # our own echo / a GCS
    assert s.lat is None


@pytest.mark.parametrize(
    "hdg, vx, vy, yaw, v",
    [
        (9000, 0, 100, 0.0, 1.0),  # heading east, 1 m/s east
        (0, 100, 0, math.pi / 2, 1.0),  # heading north, 1 m/s north
        (9000, 100, 0, 0.0, 0.0),  # heading east, moving north: sideways, no forward speed
        (18000, -200, 0, -math.pi / 2, 2.0),  # heading south, 2 m/s south: forward
        (27000, 0, 50, math.pi, -0.5),  # heading west, moving east: backwards 0.5 m/s
        (4500, 100, 100, math.pi / 4, math.sqrt(2)),  # north-east at sqrt(2) m/s
    ],
)
def test_position_heading_speed_from_global_position_int(hdg, vx, vy, yaw, v) -> None:  # noqa: ANN001
    s = VehicleState()
    assert s.handle(gpi(vx=vx, vy=vy, hdg=hdg), 5.0) == "GLOBAL_POSITION_INT"
    assert s.lat == pytest.approx(LAT, abs=1e-7) and s.lon == pytest.approx(LON, abs=1e-7)
    assert s.alt_m == pytest.approx(406.0)
    o = s.odom(Origin(LAT, LON, 406.0), now=5.0)
    assert o is not None
    assert math.cos(o.yaw) == pytest.approx(math.cos(yaw), abs=1e-9)
    assert math.sin(o.yaw) == pytest.approx(math.sin(yaw), abs=1e-9)
    assert -math.pi < o.yaw <= math.pi
    assert o.v == pytest.approx(v, abs=1e-9)
    assert o.x == pytest.approx(0.0, abs=0.02) and o.y == pytest.approx(0.0, abs=0.02)
    assert o.omega == 0.0  # no ATTITUDE yet
    assert not o.fix_ok and o.hdop == HDOP_UNKNOWN  # no GPS_RAW_INT yet


def test_enu_about_the_origin() -> None:
    """0.001 deg north and east of the origin: M·dφ north and N·cosφ·dλ east (WGS84)."""
    a, e2 = 6378137.0, 6.69437999014e-3
    phi = math.radians(LAT)
    w = 1.0 - e2 * math.sin(phi) ** 2
    m_radius = a * (1.0 - e2) / w**1.5  # meridian radius of curvature
    n_radius = a / math.sqrt(w)  # prime vertical
    d = math.radians(1e-3)
    s = VehicleState()
    s.handle(gpi(lat=LAT + 1e-3, lon=LON + 1e-3, alt_mm=0), 0.0)
    o = s.odom(Origin(LAT, LON, 0.0), now=0.0)
    assert o is not None
    # second-order terms over 100 m are a few centimetres
    assert o.y == pytest.approx(m_radius * d, abs=0.05)  # ~111.18 m
    assert o.x == pytest.approx(n_radius * math.cos(phi) * d, abs=0.05)  # ~75.4 m
    assert o.y == pytest.approx(111.18, abs=0.1)


def test_attitude_preferred_while_fresh_then_hdg() -> None:
    s = VehicleState(attitude_max_age_s=1.0)
    s.handle(gpi(hdg=9000), 0.0)  # hdg says east
    s.handle(attitude(0.0, yawspeed=0.1), 0.0)  # attitude says north, turning clockwise
    assert s.yaw(0.5) == pytest.approx(math.pi / 2)
    assert s.yaw_rate(0.5) == pytest.approx(-0.1)  # clockwise 0.1 = ENU -0.1 rad/s
    o = s.odom(Origin(LAT, LON, 406.0), now=0.5)
    assert o is not None and o.yaw == pytest.approx(math.pi / 2) and o.omega == pytest.approx(-0.1)
    # ATTITUDE older than 1 s: heading from GLOBAL_POSITION_INT, no yaw rate
    assert s.yaw(1.6) == pytest.approx(0.0)
    assert s.yaw_rate(1.6) == 0.0
    # NED yaw -135 deg (south-west) = ENU -135 deg as well
    s.handle(attitude(-3 * math.pi / 4), 2.0)
    assert s.yaw(2.0) == pytest.approx(-3 * math.pi / 4)


def test_unknown_hdg_uses_attitude_and_no_heading_no_odom() -> None:
    s = VehicleState()
    s.handle(gpi(hdg=65535), 0.0)
    assert s.odom(Origin(LAT, LON), now=0.0) is None  # no heading at all
    s.handle(attitude(math.pi), 0.0)  # south
    o = s.odom(Origin(LAT, LON), now=0.0)
    assert o is not None and o.yaw == pytest.approx(-math.pi / 2)


def test_no_position_no_odom() -> None:
    s = VehicleState()
    s.handle(attitude(0.0), 0.0)
    assert s.odom(Origin(LAT, LON), now=0.0) is None


def test_gps_fix_and_hdop() -> None:
    s = VehicleState(gps_max_age_s=2.0)
    s.handle(gps_raw(mav2.GPS_FIX_TYPE_3D_FIX, 130), 0.0)
    assert s.fix_ok(0.5) and s.hdop == pytest.approx(1.3)
    assert not s.fix_ok(2.5)  # stale GPS_RAW_INT: not usable
    s.handle(gps_raw(mav2.GPS_FIX_TYPE_NO_FIX, 65535), 3.0)
    assert not s.fix_ok(3.0) and s.hdop == HDOP_UNKNOWN
    s.handle(gps_raw(mav2.GPS_FIX_TYPE_2D_FIX, 250), 4.0)
    assert not s.fix_ok(4.0) and s.hdop == pytest.approx(2.5)
    s.handle(gps_raw(mav2.GPS_FIX_TYPE_RTK_FIXED, 60), 5.0)
    assert s.fix_ok(5.0)


def test_battery_from_sys_status_and_battery_status() -> None:
    s = VehicleState()
    ss = mav2.MAVLink_sys_status_message(0, 0, 0, 100, 16800, 250, 87, 0, 0, 0, 0, 0, 0)
    assert s.handle(wire(ss), 0.0) == "SYS_STATUS"
    assert (s.battery_v, s.battery_pct) == (pytest.approx(16.8), 87.0)
    cells = [4100, 4100, 4000, 4000] + [65535] * 6
    bs = mav2.MAVLink_battery_status_message(0, 0, 0, 32767, cells, 100, 0, 0, -1)
    assert s.handle(wire(bs), 1.0) == "BATTERY_STATUS"
    assert s.battery_v == pytest.approx(16.2)  # the sum of the cells
    assert s.battery_pct == 87.0  # -1 = unknown: unchanged
    ss = mav2.MAVLink_sys_status_message(0, 0, 0, 100, 65535, -1, -1, 0, 0, 0, 0, 0, 0)
    s.handle(wire(ss), 2.0)
    assert (s.battery_v, s.battery_pct) == (pytest.approx(16.2), 87.0)


def test_unused_messages_return_none() -> None:
    s = VehicleState()
    ack = mav2.MAVLink_command_ack_message(400, 0, 0, 0, 255, 191)
    assert s.handle(wire(ack), 0.0) is None


# ------------------------------------------------------------------------ failsafe


class FakeClock:
    def __init__(self, t: float = 0.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def test_failsafe_thrust_goes_stale_after_timeout() -> None:
    clk = FakeClock(100.0)
    fs = Failsafe(thrust_timeout_s=0.5, link_timeout_s=2.0, clock=clk)
    fs.heartbeat()
    tk = fs.tick()
    assert (tk.left, tk.right, tk.fresh, tk.link) == (0.0, 0.0, False, "ok")
    fs.thrust(0.5, -0.25)
    clk.t += 0.1
    tk = fs.tick()
    assert (tk.left, tk.right, tk.fresh) == (0.5, -0.25, True)
    clk.t = 100.5  # age 0.5: still fresh (the limit is inclusive)
    assert fs.tick().left == 0.5
    clk.t = 100.6  # one 10 Hz tick later: zero
    tk = fs.tick()
    assert (tk.left, tk.right, tk.fresh, tk.became_stale) == (0.0, 0.0, False, True)
    clk.t = 100.7
    assert not fs.tick().became_stale  # the transition is reported once
    fs.thrust(0.2, 0.2)
    assert fs.tick().left == 0.2


def test_failsafe_link_loss_zero_thrust_and_periodic_reconnect() -> None:
    clk = FakeClock(0.0)
    fs = Failsafe(thrust_timeout_s=0.5, link_timeout_s=2.0, clock=clk)
    tk = fs.tick()
    assert tk.link == "waiting" and not tk.reconnect and not tk.link_lost
    clk.t = 1.0
    fs.heartbeat()
    tk = fs.tick()
    assert tk.link == "ok" and tk.link_ok and not tk.link_restored  # first contact
    clk.t = 2.9
    fs.thrust(1.0, 1.0)
    clk.t = 3.0  # heartbeat age 2.0: still ok
    assert fs.tick().left == 1.0
    clk.t = 3.05
    fs.thrust(1.0, 1.0)  # fresh thrust, but the link is gone
    tk = fs.tick()
    assert (tk.link, tk.link_lost, tk.reconnect) == ("lost", True, True)
    assert (tk.left, tk.right, tk.fresh) == (0.0, 0.0, True)
    fs.reopened()
    clk.t = 4.0
    tk = fs.tick()
    assert tk.link == "lost" and not tk.link_lost and not tk.reconnect
    clk.t = 5.05  # link_timeout after the reopen: try again
    assert fs.tick().reconnect
    fs.reopened()
    clk.t = 5.5
    fs.heartbeat()
    tk = fs.tick()
    assert (tk.link, tk.link_restored, tk.reconnect) == ("ok", True, False)
    fs.thrust(0.3, -0.3)
    assert (fs.tick().left, fs.tick().right) == (0.3, -0.3)


def test_failsafe_never_any_heartbeat() -> None:
    clk = FakeClock(10.0)
    fs = Failsafe(link_timeout_s=2.0, clock=clk)
    clk.t = 12.0
    assert fs.tick().link == "waiting"
    clk.t = 12.1
    tk = fs.tick()
    assert (tk.link, tk.link_lost, tk.reconnect) == ("lost", True, True)
    clk.t = 13.0
    assert not fs.tick().reconnect
    clk.t = 14.1
    assert fs.tick().reconnect  # every link_timeout_s while nothing answers


def test_failsafe_rejects_bad_timeouts() -> None:
    with pytest.raises(ValueError):
        Failsafe(thrust_timeout_s=0.0)


# ---------------------------------------------------------------------- acks


def test_ack_tracker_and_in_progress() -> None:
    acks = AckTracker()
    w = acks.expect(400)
    assert not acks.on_ack(176, 0)  # nobody waits for that one
    assert acks.on_ack(400, mav2.MAV_RESULT_IN_PROGRESS)
    assert not w.event.is_set()
    assert acks.on_ack(400, mav2.MAV_RESULT_DENIED)
    assert w.event.is_set() and w.result == mav2.MAV_RESULT_DENIED
    assert not acks.on_ack(400, 0)  # delivered once


def test_await_ack_accepts_refuses_and_times_out() -> None:
    acks = AckTracker()
    sent: list[int] = []

    def accept(conf: int) -> None:
        sent.append(conf)
        threading.Timer(0.02, acks.on_ack, (400, mav2.MAV_RESULT_ACCEPTED)).start()

    assert await_ack(acks, 400, accept, timeout_s=1.0, resend_s=0.5) == (True, None)
    assert sent == [0]

    def refuse(conf: int) -> None:
        threading.Timer(0.02, acks.on_ack, (400, mav2.MAV_RESULT_FAILED)).start()

    assert await_ack(acks, 400, refuse, 1.0, 0.5) == (False, "autopilot answered FAILED")

    sent.clear()
    ok, err = await_ack(acks, 400, sent.append, timeout_s=0.25, resend_s=0.1)
    assert not ok and "no COMMAND_ACK" in err
    assert sent[:3] == [0, 1, 2]  # resent with an increasing confirmation


# ---------------------------------------------------------------------- the link


def test_parse_url() -> None:
    assert parse_url("udpout:127.0.0.1:14550") == ("udpout:127.0.0.1:14550", 57600)
    assert parse_url("udpin:0.0.0.0:14551")[0] == "udpin:0.0.0.0:14551"
    assert parse_url("tcp:127.0.0.1:5760")[0] == "tcp:127.0.0.1:5760"
    assert parse_url("/dev/ttyUSB0,921600") == ("/dev/ttyUSB0", 921600)
    assert parse_url("/dev/ttyACM0") == ("/dev/ttyACM0", 57600)
    for bad in ("", "udpout:14550", "http://x:1", "/dev/ttyUSB0,fast", "udpout:host:port"):
        with pytest.raises(ValueError):
            parse_url(bad)


def test_mavlink_link_sends_mavlink2_as_companion() -> None:
    port = free_port()
    peer = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1)
    peer.mav = mav2.MAVLink(peer, srcSystem=1, srcComponent=1)
    link = MavLink(f"udpout:127.0.0.1:{port}")
    link.open()
    try:
        assert link.heartbeat()
        hb = peer.recv_match(type="HEARTBEAT", blocking=True, timeout=2.0)
        assert hb is not None and hb.get_msgbuf()[0] == 0xFD
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (255, 191)
        assert hb.type == mav2.MAV_TYPE_ONBOARD_CONTROLLER
        assert hb.autopilot == mav2.MAV_AUTOPILOT_INVALID
        link.rc_override(1620, 1500)
        rc = peer.recv_match(type="RC_CHANNELS_OVERRIDE", blocking=True, timeout=2.0)
        assert (rc.target_system, rc.chan1_raw, rc.chan3_raw) == (1, 1620, 1500)
        assert rc.chan2_raw == 65535 and rc.chan4_raw == 65535  # others left alone
        link.set_mode(4)
        sm = peer.recv_match(type="SET_MODE", blocking=True, timeout=2.0)
        assert (sm.custom_mode, sm.base_mode & CUSTOM) == (4, CUSTOM)
        link.command_long(mav2.MAV_CMD_DO_SET_SERVO, 9, 1800, confirmation=2)
        cl = peer.recv_match(type="COMMAND_LONG", blocking=True, timeout=2.0)
        assert (cl.command, cl.param1, cl.param2, cl.confirmation) == (183, 9.0, 1800.0, 2)
        # and back: the peer answers to where the link sent from
        peer.mav.heartbeat_send(mav2.MAV_TYPE_SURFACE_BOAT, 3, CUSTOM, 0, 3)
        got = wait_for(lambda: link.recv(0.1), timeout=2.0)
        assert got is not None and got.get_type() == "HEARTBEAT"
        link.reopen()
        assert link.opens == 2 and link.heartbeat()
    finally:
        link.close()
        peer.close()
    assert not link.heartbeat()  # closed: nothing sent, no error
    assert link.recv(0.01) is None
