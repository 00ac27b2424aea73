"""Tests of sim.mavlink_autopilot over real MAVLink 2 / UDP on 127.0.0.1 random ports.

The client is a pymavlink ``udpout`` connection as system 255 / component 191,
like the vehicle bridge. Either a background thread runs the autopilot's
``poll``/``update`` against the monotonic clock (``running`` fixture), or the
test drives them with synthetic times (battery, mixing) so results are exact.
Expected values are derived by hand from the conventions: ENU yaw 0 = east =
compass 90 deg; NED velocity x = north; Rover skid steer left = t + s,
right = t - s, divided by |s| + |t| when that exceeds 1.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav2
from support.helpers import free_port, wait_for
from support.mavgcs import AutopilotLoop, Gcs

from sim.mavlink_autopilot import Autopilot, AutopilotConfig, NavSample

LAT, LON = 47.3769, 8.5417
# default rates except a 10 Hz HEARTBEAT, so tests need not wait a second for one
FAST_HB = {**AutopilotConfig().rates_hz, "HEARTBEAT": 10.0}


def sample(**kw) -> NavSample:  # noqa: ANN003
    base = dict(lat=LAT, lon=LON, alt_m=406.0, gps_lat=LAT + 1e-5, gps_lon=LON - 2e-5)
    base.update(kw)
    return NavSample(**base)


Loop = AutopilotLoop


def make(**cfg_kw) -> tuple[Autopilot, Gcs]:  # noqa: ANN003
    port = free_port()
    ap = Autopilot(AutopilotConfig(endpoint=f"udpin:127.0.0.1:{port}", **cfg_kw))
    return ap, Gcs(port)


@pytest.fixture
def running(request) -> Iterator[tuple[Autopilot, Gcs, Loop]]:  # noqa: ANN001
    cfg_kw = {"rates_hz": FAST_HB, **getattr(request, "param", {})}
    ap, gcs = make(**cfg_kw)
    loop = Loop(ap, sample())
    gcs.start_heartbeats()
    try:
        yield ap, gcs, loop
    finally:
        loop.stop()
        gcs.close()
        ap.close()


# ---------------------------------------------------------------- telemetry


@pytest.mark.parametrize(
    "yaw, ve, vn, hdg, vx, vy, yaw_ned",
    [
        (0.0, 1.0, 0.0, 9000, 0, 100, math.pi / 2),  # east
        (math.pi / 2, 0.0, 2.0, 0, 200, 0, 0.0),  # north
        (-3 * math.pi / 4, -1.0, -1.0, 22500, -100, -100, -3 * math.pi / 4),  # south-west
    ],
)
def test_telemetry_units(running, yaw, ve, vn, hdg, vx, vy, yaw_ned) -> None:  # noqa: ANN001
    ap, gcs, loop = running
    loop.nav = sample(yaw=yaw, yaw_rate=0.2, vx_east=ve, vy_north=vn, hdop=1.3, satellites=9)
    hb = gcs.recv("HEARTBEAT", cond=lambda m: m.get_srcSystem() == 1)
    assert hb.get_msgbuf()[0] == 0xFD  # MAVLink 2 framing
    assert hb.type == mav2.MAV_TYPE_SURFACE_BOAT
    assert hb.autopilot == mav2.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.base_mode & mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & mav2.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == mav2.ROVER_MODE_MANUAL

    gcs.drain()
    gp = gcs.recv("GLOBAL_POSITION_INT", cond=lambda m: m.vx == vx and m.vy == vy)
    assert gp.hdg == hdg
    assert (gp.lat, gp.lon) == (round(LAT * 1e7), round(LON * 1e7))
    assert gp.alt == 406000 and gp.relative_alt == 0 and gp.vz == 0

    gr = gcs.recv("GPS_RAW_INT")
    assert gr.fix_type == mav2.GPS_FIX_TYPE_3D_FIX
    assert (gr.lat, gr.lon) == (round((LAT + 1e-5) * 1e7), round((LON - 2e-5) * 1e7))
    assert gr.eph == 130 and gr.satellites_visible == 9
    assert gr.vel == round(math.hypot(ve, vn) * 100)
    assert gr.cog == hdg  # course over ground = heading when moving along the bow

    att = gcs.recv("ATTITUDE")
    assert math.isclose(math.cos(att.yaw), math.cos(yaw_ned), abs_tol=1e-5)
    assert math.isclose(math.sin(att.yaw), math.sin(yaw_ned), abs_tol=1e-5)
    assert att.yawspeed == pytest.approx(-0.2)  # CCW 0.2 rad/s = clockwise -0.2


@pytest.mark.parametrize("running", [{"rates_hz": AutopilotConfig().rates_hz}], indirect=True)
def test_telemetry_rates(running) -> None:  # noqa: ANN001
    ap, gcs, _ = running
    gcs.recv("GLOBAL_POSITION_INT")
    gcs.drain()
    counts: dict[str, int] = {}
    t_end = time.monotonic() + 2.0
    while (left := t_end - time.monotonic()) > 0:
        m = gcs.conn.recv_match(blocking=True, timeout=left)
        if m is not None:
            counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
    assert 16 <= counts.get("GLOBAL_POSITION_INT", 0) <= 24
    assert 16 <= counts.get("ATTITUDE", 0) <= 24
    assert 8 <= counts.get("GPS_RAW_INT", 0) <= 12
    for name in ("HEARTBEAT", "SYS_STATUS", "BATTERY_STATUS"):
        assert 1 <= counts.get(name, 0) <= 3, name


# ---------------------------------------------------- arming, modes, RC override


@pytest.mark.parametrize("running", [{"rc_timeout_s": 0.5}], indirect=True)
def test_arm_mode_and_rc_override(running) -> None:  # noqa: ANN001
    ap, gcs, _ = running
    gcs.recv("HEARTBEAT")
    gcs.rc(1500, 1900)
    gcs.barrier()
    assert ap.thrust() == (0.0, 0.0)  # disarmed: overrides give no thrust

    assert gcs.command(mav2.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav2.MAV_RESULT_ACCEPTED
    assert ap.armed
    hb = gcs.recv("HEARTBEAT", cond=lambda m: m.base_mode & mav2.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb.system_status == mav2.MAV_STATE_ACTIVE
    assert gcs.set_mode(mav2.ROVER_MODE_MANUAL) == mav2.MAV_RESULT_ACCEPTED

    def thrust_after(steer: int, throttle: int) -> tuple[float, float]:
        gcs.rc(steer, throttle)
        gcs.barrier()
        return ap.thrust()

    assert thrust_after(1500, 1900) == pytest.approx((1.0, 1.0))
    assert thrust_after(1700, 1500) == pytest.approx((0.5, -0.5))  # right turn: left faster
    assert thrust_after(1300, 1700) == pytest.approx((0.0, 1.0))
    # saturated: s = t = 1 -> both halved -> (1, 0), not clipped (2 -> 1, 0)
    assert thrust_after(1900, 1900) == pytest.approx((1.0, 0.0))
    assert thrust_after(1500, 1100) == pytest.approx((-1.0, -1.0))

    # a system other than 255 cannot drive the boat
    before, ignored = ap.thrust(), ap.counters["ignored_sysid"]
    gcs.mav.srcSystem = 200
    gcs.rc(1100, 1900)
    gcs.mav.srcSystem = 255
    gcs.barrier()
    assert ap.counters["ignored_sysid"] == ignored + 1
    assert ap.thrust() == before

    # override older than rc_timeout_s -> neutral
    thrust_after(1500, 1900)
    assert wait_for(lambda: ap.thrust() == (0.0, 0.0), timeout=2.0)

    # unknown / unemulated mode refused, mode unchanged
    assert gcs.set_mode(mav2.ROVER_MODE_AUTO) == mav2.MAV_RESULT_FAILED
    assert ap.mode == "MANUAL"
    # DO_SET_MODE to HOLD: no thrust even with fresh overrides
    res = gcs.command(
        mav2.MAV_CMD_DO_SET_MODE, mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mav2.ROVER_MODE_HOLD
    )
    assert res == mav2.MAV_RESULT_ACCEPTED
    assert gcs.recv("HEARTBEAT", cond=lambda m: m.custom_mode == mav2.ROVER_MODE_HOLD)
    assert thrust_after(1500, 1900) == (0.0, 0.0)
    assert gcs.set_mode(mav2.ROVER_MODE_MANUAL) == mav2.MAV_RESULT_ACCEPTED
    assert thrust_after(1500, 1900) == pytest.approx((1.0, 1.0))

    assert gcs.command(mav2.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mav2.MAV_RESULT_ACCEPTED
    assert thrust_after(1500, 1900) == (0.0, 0.0)
    assert gcs.recv("HEARTBEAT", cond=lambda m: not m.base_mode & mav2.MAV_MODE_FLAG_SAFETY_ARMED)

    # commands the emulator does not implement are refused, not silently dropped
    assert gcs.command(mav2.MAV_CMD_NAV_RETURN_TO_LAUNCH) == mav2.MAV_RESULT_UNSUPPORTED


def test_pilot_steer_type_and_deadzone_synthetic_time() -> None:
    """PILOT_STEER_TYPE 0 flips steering when reversing; RCx_DZ widens neutral."""
    results = {}
    for kw in ({"pilot_steer_type": 3}, {"pilot_steer_type": 0}, {"rc_deadzone_pwm": 30}):
        ap, gcs = make(rc_timeout_s=1e9, failsafe_timeout_s=1e9, **kw)
        try:
            gcs.heartbeat()
            gcs.mav.command_long_send(
                1, 1, mav2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
            )
            gcs.rc(1700, 1100)
            assert wait_for(lambda ap=ap: (ap.poll(0.0), ap.counters["rx"])[1] >= 3)
            results[tuple(kw.items())] = ap.thrust(0.0)
            gcs.rc(1520, 1500)
            assert wait_for(lambda ap=ap: (ap.poll(0.0), ap.counters["rx"])[1] >= 4)
            results[tuple(kw.items()) + ("small",)] = ap.thrust(0.0)
        finally:
            gcs.close()
            ap.close()
    # s = 0.5, t = -1 -> /1.5 -> s = 1/3, t = -2/3
    assert results[(("pilot_steer_type", 3),)] == pytest.approx((-1 / 3, -1.0))
    assert results[(("pilot_steer_type", 0),)] == pytest.approx((-1.0, -1 / 3))
    assert results[(("pilot_steer_type", 3), "small")] == pytest.approx((0.05, -0.05))
    assert results[(("rc_deadzone_pwm", 30), "small")] == (0.0, 0.0)
    # with the dead zone, s = (1700 - 1530) / 370 and t = (1100 - 1470) / 370 = -1 (full scale)
    s = 170 / 370
    assert results[(("rc_deadzone_pwm", 30),)] == pytest.approx(((-1 + s) / (1 + s), -1.0))


# ------------------------------------------------------------------ failsafe


def packets_read(ap: Autopilot) -> int:
    """Every packet the autopilot has read, in exactly one counter each."""
    c = ap.counters
    return c["rx"] + c["dropped"] + c["bad"] + c["unsigned"] + c["bad_signature"]


def read_all(ap: Autopilot, gcs: Gcs, now: float, timeout: float = 10.0) -> None:
    """Poll ``ap`` at the synthetic time ``now`` until it has read every packet ``gcs`` sent."""

    def done() -> bool:
        ap.poll(now)
        return packets_read(ap) >= gcs.sent

    assert wait_for(done, timeout), f"autopilot read not all {gcs.sent} packets: {ap.counters}"


def test_gcs_heartbeat_loss_failsafe_hold() -> None:
    """Synthetic time over the real link, so the timing is exact on any machine: HOLD comes
    exactly ``failsafe_timeout_s`` after the last GCS heartbeat (autopilot clock), not before,
    and not while heartbeats keep coming."""
    ap, gcs = make(rates_hz=FAST_HB, failsafe_timeout_s=0.5, rc_timeout_s=5.0)
    dt = 0.125  # heartbeat period; binary fractions keep the threshold comparisons exact
    try:
        gcs.heartbeat()
        gcs.mav.command_long_send(1, 1, mav2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        gcs.mav.set_mode_send(1, mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mav2.ROVER_MODE_MANUAL)
        gcs.rc(1500, 1900)
        read_all(ap, gcs, 0.0)
        assert ap.armed and ap.mode == "MANUAL"
        assert ap.thrust(0.0) == pytest.approx((1.0, 1.0))

        # Heartbeats for 2 s (four timeouts): no failsafe.
        t = 0.0
        for k in range(1, 17):
            t = k * dt
            gcs.heartbeat()
            read_all(ap, gcs, t)
            ap.update(t, sample())
            assert ap.mode == "MANUAL" and not ap.failsafe_active, t
        t_last = t  # the last heartbeat, as the autopilot stamped it

        # Heartbeats stop: not yet at half the timeout, nor just before it ...
        for t in (t_last + 0.25, t_last + 0.5 - 2**-10):
            ap.update(t, sample())
            read_all(ap, gcs, t)
            assert ap.mode == "MANUAL" and not ap.failsafe_active, t - t_last
            assert ap.thrust(t) == pytest.approx((1.0, 1.0))
        # ... HOLD exactly at it.
        t = t_last + 0.5
        ap.update(t, sample())
        assert ap.mode == "HOLD" and ap.failsafe_active
        assert ap.thrust(t) == (0.0, 0.0)
        t += dt  # the next HEARTBEAT is due
        ap.update(t, sample())
        hb = gcs.recv("HEARTBEAT", cond=lambda m: m.custom_mode == mav2.ROVER_MODE_HOLD)
        assert hb.system_status == mav2.MAV_STATE_CRITICAL
        assert ap.armed  # Rover's FS_ACTION Hold does not disarm

        # heartbeats back: failsafe clears but the boat stays in HOLD, overrides or not ...
        t_back = t
        for k in range(1, 5):
            t = t_back + k * dt
            gcs.heartbeat()
            gcs.rc(1500, 1900)
            read_all(ap, gcs, t)
            ap.update(t, sample())
            assert not ap.failsafe_active, t
            assert ap.mode == "HOLD" and ap.thrust(t) == (0.0, 0.0), t
        # ... until the bridge changes mode
        gcs.mav.set_mode_send(1, mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mav2.ROVER_MODE_MANUAL)
        gcs.rc(1500, 1900)
        read_all(ap, gcs, t)
        ack = gcs.recv("COMMAND_ACK", cond=lambda m: m.command == 11)
        assert ack.result == mav2.MAV_RESULT_ACCEPTED
        assert ap.mode == "MANUAL" and ap.thrust(t) == pytest.approx((1.0, 1.0))
    finally:
        gcs.close()
        ap.close()


@pytest.mark.parametrize(
    "running", [{"failsafe_timeout_s": 0.5, "rc_timeout_s": 5.0}], indirect=True
)
def test_gcs_heartbeat_loss_failsafe_on_the_running_loop(running) -> None:  # noqa: ANN001
    """The same failsafe on the monotonic clock of the running loop (its exact timing is
    the synthetic test's): heartbeats stop -> HOLD, CRITICAL; back -> failsafe clears."""
    ap, gcs, _ = running
    gcs.recv("HEARTBEAT")
    assert gcs.command(mav2.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav2.MAV_RESULT_ACCEPTED
    assert gcs.set_mode(mav2.ROVER_MODE_MANUAL) == mav2.MAV_RESULT_ACCEPTED
    gcs.rc(1500, 1900)
    assert wait_for(lambda: ap.thrust() == pytest.approx((1.0, 1.0))), "full thrust never set"

    gcs.beating.clear()
    assert wait_for(lambda: ap.mode == "HOLD", timeout=10.0), "no HOLD after heartbeats stopped"
    assert ap.thrust() == (0.0, 0.0)
    hb = gcs.recv("HEARTBEAT", cond=lambda m: m.custom_mode == mav2.ROVER_MODE_HOLD)
    assert hb.system_status == mav2.MAV_STATE_CRITICAL
    gcs.start_heartbeats()
    assert wait_for(lambda: not ap.failsafe_active, timeout=10.0), "failsafe never cleared"
    gcs.rc(1500, 1900)
    gcs.barrier()  # the override has been handled
    assert ap.mode == "HOLD" and ap.thrust() == (0.0, 0.0)


# ------------------------------------------------------------ servo, battery


def test_do_set_servo_recorded(running) -> None:  # noqa: ANN001
    ap, gcs, _ = running
    gcs.recv("HEARTBEAT")
    assert gcs.command(mav2.MAV_CMD_DO_SET_SERVO, 9, 1800) == mav2.MAV_RESULT_ACCEPTED
    assert gcs.command(mav2.MAV_CMD_DO_SET_SERVO, 10, 1100) == mav2.MAV_RESULT_ACCEPTED
    # a thruster output (SERVO1 = ThrottleLeft) cannot be hijacked; no such channel 40
    assert gcs.command(mav2.MAV_CMD_DO_SET_SERVO, 1, 1900) == mav2.MAV_RESULT_FAILED
    assert gcs.command(mav2.MAV_CMD_DO_SET_SERVO, 40, 1900) == mav2.MAV_RESULT_FAILED
    assert [(c, p) for _, c, p in ap.servo_events] == [(9, 1800), (10, 1100)]
    assert ap.servo_events[0][0] <= ap.servo_events[1][0]


def test_battery_drains_faster_at_full_thrust() -> None:
    """600 synthetic seconds: 400 W full thrust vs 5 W idle on a 100 Wh pack."""
    drops, status = {}, {}
    for label, throttle in (("idle", 1500), ("full", 1900)):
        ap, gcs = make(
            rc_timeout_s=1e9,
            failsafe_timeout_s=1e9,
            capacity_wh=100.0,
            idle_w=5.0,
            full_thrust_w=400.0,
        )
        try:
            gcs.heartbeat()
            gcs.mav.command_long_send(
                1, 1, mav2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
            )
            gcs.rc(1500, throttle)
            assert wait_for(lambda ap=ap: (ap.poll(0.0), ap.counters["rx"])[1] >= 3)
            assert ap.thrust(0.0) == ((1.0, 1.0) if label == "full" else (0.0, 0.0))
            v0 = ap.voltage()
            assert v0 == pytest.approx(16.8)
            for k in range(6001):
                ap.update(k * 0.1, sample())
            drops[label] = v0 - ap.voltage()
            gcs.drain()
            ap.update(601.0, sample())  # BATTERY_STATUS due again (1 Hz)
            status[label] = gcs.recv("BATTERY_STATUS", timeout=2.0)
        finally:
            gcs.close()
            ap.close()
    # full: 400 W * 600 s = 66.7 Wh of 100 -> SoC 1/3 -> 13.2 + 3.6/3 = 14.4 V
    assert drops["full"] == pytest.approx(2.4, rel=0.01)
    # idle: 5 W -> 0.833 Wh -> 0.03 V
    assert drops["idle"] == pytest.approx(0.03, rel=0.02)
    assert drops["full"] > 50 * drops["idle"]
    b = status["full"]
    assert b.voltages[0] == pytest.approx(14400, abs=10)
    assert b.battery_remaining == 33
    assert b.current_battery == pytest.approx(400 / 14.4 * 100, rel=0.02)  # cA
    assert status["idle"].battery_remaining == 99


# -------------------------------------------------------------- link fault


def test_link_down_sends_nothing_and_drops_input(running) -> None:  # noqa: ANN001
    ap, gcs, _ = running
    gcs.recv("GLOBAL_POSITION_INT")
    ap.link_down = True
    # A packet dropped means a poll has seen link_down: the loop sends nothing from then
    # on, and whatever it sent before is already in our socket (one thread, loopback).
    d0 = ap.counters["dropped"]
    assert wait_for(lambda: ap.counters["dropped"] > d0, timeout=10.0), "no packet dropped"
    gcs.drain()
    tx, dropped = ap.counters["tx"], ap.counters["dropped"]
    gcs.mav.command_long_send(1, 1, mav2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    n_sent = gcs.sent

    assert wait_for(lambda: packets_read(ap) >= n_sent, timeout=10.0), "ARM never read"
    assert not ap.armed
    assert ap.counters["dropped"] > dropped  # the command (and maybe our heartbeats)
    # Listen 1.2 s and until 3 more heartbeats were dropped (so the loop ran on for at
    # least 0.2 s of its own clock, with telemetry due): nothing comes.
    d_cmd = ap.counters["dropped"]
    t_min, t_max = time.monotonic() + 1.2, time.monotonic() + 15.0
    got = []
    while time.monotonic() < t_min or ap.counters["dropped"] < d_cmd + 3:
        assert time.monotonic() < t_max, f"the loop stopped reading: {ap.counters}"
        m = gcs.conn.recv_match(blocking=True, timeout=0.1)
        if m is not None:
            got.append(m.get_type())
    assert got == []
    assert ap.counters["tx"] == tx
    assert not ap.armed
    ap.link_down = False
    assert gcs.recv("GLOBAL_POSITION_INT", timeout=5.0)
    assert gcs.command(mav2.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav2.MAV_RESULT_ACCEPTED


# ------------------------------------------------------ GPS fix and arming


@pytest.mark.parametrize("running", [{"arming_requires_fix": True}], indirect=True)
def test_gps_outage_telemetry_and_fix_arming_check(running) -> None:  # noqa: ANN001
    ap, gcs, loop = running
    gcs.recv("GPS_RAW_INT", cond=lambda m: m.fix_type == 3)
    held = sample()
    loop.nav = sample(fix_ok=False, gps_lat=0.0, gps_lon=0.0, satellites=2)
    gr = gcs.recv("GPS_RAW_INT", cond=lambda m: m.fix_type != 3)
    assert gr.fix_type == mav2.GPS_FIX_TYPE_NO_FIX
    assert gr.eph == 65535 and gr.satellites_visible == 2
    assert (gr.lat, gr.lon) == (round(held.gps_lat * 1e7), round(held.gps_lon * 1e7))

    assert gcs.command(mav2.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav2.MAV_RESULT_FAILED
    assert not ap.armed
    assert gcs.command(mav2.MAV_CMD_COMPONENT_ARM_DISARM, 1, 2989) == mav2.MAV_RESULT_ACCEPTED
    assert ap.armed
    gcs.command(mav2.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    loop.nav = sample()
    gcs.recv("GPS_RAW_INT", cond=lambda m: m.fix_type == 3)
    assert gcs.command(mav2.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav2.MAV_RESULT_ACCEPTED


# ------------------------------------------------------------------ signing


def test_signing_as_ardupilot(tmp_path) -> None:  # noqa: ANN001
    """With a key, only correctly signed packets count (RADIO_STATUS / RADIO may come
    unsigned, as from a SiK radio); telemetry and acks are signed. Synthetic time."""
    key, other = bytes(range(1, 33)), bytes(range(2, 34))
    kf = tmp_path / "key"
    kf.write_text(key.hex())
    kf.chmod(0o600)
    ap, gcs = make(signing_key_file=str(kf))
    try:
        assert ap.signing
        arm = (1, 1, mav2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        gcs.heartbeat()
        gcs.mav.command_long_send(*arm)  # unsigned: ignored
        gcs.mav.radio_status_send(200, 190, 100, 0, 0, 0, 0)  # unsigned, admitted
        read_all(ap, gcs, 0.0)
        assert (ap.counters["unsigned"], ap.counters["rx"]) == (2, 1) and not ap.armed
        gcs.conn.setup_signing(other, sign_outgoing=True)  # signed with the wrong key
        gcs.mav.command_long_send(*arm)
        read_all(ap, gcs, 0.0)
        assert ap.counters["bad_signature"] == 1 and not ap.armed
        gcs.conn.setup_signing(key, sign_outgoing=True)  # the right key
        gcs.mav.command_long_send(*arm)
        read_all(ap, gcs, 0.0)
        assert ap.armed and ap.counters["rx"] == 2
        ap.update(0.0, sample())
        ack = gcs.recv("COMMAND_ACK")
        hb = gcs.recv("HEARTBEAT")
        assert ack._signed and hb._signed and ack.result == mav2.MAV_RESULT_ACCEPTED
        assert gcs.mav.signing.goodsig_count >= 2 and gcs.mav.signing.badsig_count == 0
    finally:
        gcs.close()
        ap.close()
