"""What the vehicle bridge believes (issue 22, security item 2): only the autopilot's UDP
address, only its system/component id, only positions the boat can have reached, and with
a signing key only correctly signed packets.

Pure parts (the jump guard, key files, the UDP ends of a URL) on plain numbers; the node
end to end against the simulator's autopilot on a random loopback port (as
test_vehicle_node.py), with forged packets written by the test: from another socket, or
from the autopilot's own socket with another id, an impossible position or no signature.

Hand-derived numbers: 1e-7 deg of latitude is 1.11 cm; 0.54 deg ≈ 60 km; 0.01 deg ≈
1.11 km; at the default limit (10 m/s × dt + 5 m) a fix 0.1 s after the last may be at most
6 m away.
"""

from __future__ import annotations

import math
import os
import socket
import time
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav2
from support.helpers import free_port, wait_for
from support.mavgcs import AutopilotLoop, Gcs

from common.bus import Bus
from common.config import ConfigError
from common.messages import Health, MissionOrigin, Odom, VehicleCommand
from services.vehicle.jumps import RX_SLACK_S, Fix, JumpGuard
from services.vehicle.link import UdpEnds, udp_ends
from services.vehicle.node import JUMP_HOLD_S, VehicleConfig, VehicleNode
from services.vehicle.signing import (
    SignedMAVLink,
    load_signing_key,
    parse_signing_key,
    signature_failure,
    signing_timestamp,
)
from sim.mavlink_autopilot import Autopilot, AutopilotConfig, NavSample

LAT0, LON0, ALT0 = 47.3769, 8.5417, 406.0
SAMPLE = NavSample(lat=LAT0, lon=LON0, alt_m=ALT0, yaw=0.3, hdop=1.0)
FAST_HB = {**AutopilotConfig().rates_hz, "HEARTBEAT": 10.0}
KEY = bytes(range(1, 33))
FAR = 0.54  # deg of latitude: ~60 km


# ------------------------------------------------------------------------ pure: jumps


def fix(north_m: float, t: float, t_rx: float | None = None) -> Fix:
    """A fix ``north_m`` metres north of (LAT0, LON0) at autopilot time ``t`` (s)."""
    lat = LAT0 + north_m / 111_195.0  # mean-radius metres per degree (the guard's sphere)
    return Fix(lat, LON0, t, t if t_rx is None else t_rx)


def test_jump_guard_accepts_motion_and_rejects_a_jump_until_consistent_again() -> None:
    g = JumpGuard(max_speed_mps=10.0, slack_m=5.0, recover_fixes=3)
    assert g.check(fix(0.0, 0.0)).event == "first"
    v = g.check(fix(5.9, 0.1))  # 5.9 m <= 10 * 0.1 + 5
    assert (v.accepted, v.event) == (True, "ok") and v.distance_m == pytest.approx(5.9, abs=0.01)
    v = g.check(fix(1000.0, 0.2))
    assert (v.accepted, v.event) == (False, "jump")
    assert v.speed_mps == pytest.approx(994.1 / 0.1, rel=1e-3)
    assert g.rejecting and g.reason.startswith("position jump rejected: 994 m in 0.10 s")
    assert "limit 10 m/s × dt + 5 m" in g.reason
    assert g.check(fix(1001.0, 0.3)).event == "held"
    # back where the boat can be: accepted at once, the spell ends
    v = g.check(fix(7.0, 0.4))
    assert (v.accepted, v.event, v.rejected) == (True, "recovered", 2)
    assert v.reason.startswith("position jump rejected: 994 m") and not g.rejecting
    # a jump that stays: the third consistent fix in a row is the new track
    assert g.check(fix(500.0, 0.5)).event == "jump"
    assert g.check(fix(500.5, 0.6)).event == "held"
    v = g.check(fix(501.0, 0.7))
    assert (v.accepted, v.event, v.rejected) == (True, "reanchored", 2)
    assert g.last == fix(501.0, 0.7) and not g.rejecting
    assert g.check(fix(501.5, 0.8)).event == "ok"


def test_jump_guard_run_restarts_and_an_interleaved_true_track_prevents_reanchoring() -> None:
    g = JumpGuard(recover_fixes=3)
    g.check(fix(0.0, 0.0))
    # rejected fixes that disagree with each other never reach the run of 3
    for i, north in enumerate((300.0, -400.0, 900.0, -2000.0)):
        assert g.check(fix(north, 0.1 * (i + 1))).event in ("jump", "held")
    assert g.run == 1 and g.rejecting
    assert g.check(fix(0.5, 0.45)).event == "recovered"
    # a forged consistent track interleaved with the true one: the true fixes end the spell
    t = 0.5
    for k in range(20):
        assert g.check(fix(60_000.0 + k, t)).event == "jump"
        assert g.check(fix(0.1 * k, t + 0.05)).event == "recovered"
        t += 0.1
    assert g.last is not None and g.last.lat < LAT0 + 1e-4


def test_jump_guard_time_base() -> None:
    g = JumpGuard()  # 10 m/s, 5 m
    g.check(fix(0.0, 100.0, t_rx=0.0))
    # a boot time far ahead makes no room: dt is capped at the receive gap + RX_SLACK_S
    v = g.check(fix(100.0, 1100.0, t_rx=0.1))
    assert not v.accepted and v.dt_s == pytest.approx(0.1 + RX_SLACK_S)
    g = JumpGuard()
    g.check(fix(0.0, 100.0, t_rx=0.0))
    # packets that arrive bunched: the autopilot's clock says 0.5 s, so 9 m is fine
    assert g.check(fix(9.0, 100.5, t_rx=0.001)).accepted
    # the autopilot rebooted (its clock went back): the receive gap (20 s) is the time
    v = g.check(fix(150.0, 3.0, t_rx=20.0))
    assert v.accepted and v.dt_s == pytest.approx(19.999)
    # off the globe: rejected, nothing else changes
    last = g.last
    assert g.check(Fix(214.0, 8.0, 4.0, 21.0)).event == "invalid"
    assert g.check(Fix(math.nan, 8.0, 4.0, 21.0)).event == "invalid"
    assert g.last == last and not g.rejecting
    with pytest.raises(ValueError):
        JumpGuard(max_speed_mps=0.0)


# ------------------------------------------------------------------ pure: keys, ends


def key_file(tmp_path: Path, text: str, mode: int = 0o600) -> Path:
    p = tmp_path / "mavlink.key"
    p.write_text(text)
    p.chmod(mode)
    return p


def test_signing_key_formats() -> None:
    import base64

    assert parse_signing_key(KEY.hex()) == KEY
    assert parse_signing_key(KEY.hex().upper() + "\n") == KEY
    assert parse_signing_key(base64.b64encode(KEY).decode() + "\n") == KEY
    for bad in ("", KEY.hex()[:-2], base64.b64encode(KEY[:16]).decode(), "zz" * 32):
        with pytest.raises(ValueError, match="32-byte key"):
            parse_signing_key(bad)
    with pytest.raises(ValueError, match="all zeros"):
        parse_signing_key("00" * 32)
    # the signing timestamp: 10 us units since 2015-01-01 UTC
    assert signing_timestamp(1420070400.0 + 1.5) == 150_000


def test_a_wrongly_signed_packet_never_poisons_the_stream_timestamp() -> None:
    """A forged packet with a far-future timestamp and a wrong signature: pymavlink's own
    check records the timestamp first and then refuses every genuine packet of that stream;
    SignedMAVLink checks the signature first (as ArduPilot does)."""
    good = packet(LAT0, key=KEY)
    enc = mav2.MAVLink(None, srcSystem=1, srcComponent=1)
    enc.signing.secret_key, enc.signing.sign_outgoing = bytes(range(32)), True
    enc.signing.timestamp = signing_timestamp() + 10**12  # ~116 days ahead, same stream
    forged = bytes(mav2.MAVLink_global_position_int_message(0, 0, 0, 0, 0, 0, 0, 0, 0).pack(enc))
    results = {}
    for name, cls in (("pymavlink", mav2.MAVLink), ("ours", SignedMAVLink)):
        dec = cls(None, 255, 191)
        dec.robust_parsing = True
        dec.signing.secret_key = KEY
        dec.signing.timestamp = signing_timestamp() - 100
        first = dec.parse_char(forged)
        assert signature_failure(first) == "bad_signature"
        results[name] = dec.parse_char(good).get_type()
    assert results == {"pymavlink": "BAD_DATA", "ours": "GLOBAL_POSITION_INT"}


def test_key_file_must_be_readable_by_its_owner_only(tmp_path: Path) -> None:
    p = key_file(tmp_path, KEY.hex())
    assert load_signing_key(p) == KEY
    for mode, what in ((0o644, "world-readable"), (0o640, "group-readable"), (0o620, "group")):
        p.chmod(mode)
        with pytest.raises(ConfigError, match=what) as e:
            load_signing_key(p)
        assert f"chmod 600 {p}" in str(e.value) and "signing_key_file" in str(e.value)
    p.chmod(0o600)
    p.write_text("not a key")
    with pytest.raises(ConfigError, match="32-byte key"):
        load_signing_key(p)
    with pytest.raises(ConfigError, match="No such file"):
        load_signing_key(tmp_path / "absent.key")


def test_a_world_readable_key_file_is_refused_by_the_bridge_and_the_emulator(
    tmp_path: Path, memory_bus: Bus
) -> None:
    from services.vehicle.node import main

    p = key_file(tmp_path, KEY.hex(), 0o644)
    with pytest.raises(ConfigError, match="world-readable"):
        VehicleNode(memory_bus, VehicleConfig(signing_key_file=str(p)))
    port = free_port()
    with pytest.raises(ConfigError, match="AutopilotConfig.signing_key_file .* world-readable"):
        Autopilot(AutopilotConfig(endpoint=f"udpin:127.0.0.1:{port}", signing_key_file=str(p)))
    toml = tmp_path / "vehicle.toml"
    toml.write_text(f'signing_key_file = "{p}"\n')
    assert main(["--config", str(toml)]) == 2  # refused at load, before the bus opens


def test_udp_ends_of_the_url() -> None:
    out = udp_ends("udpout:127.0.0.1:14550")
    assert out == UdpEnds(False, ("127.0.0.1", 14550), None, ("127.0.0.1", 14550))
    out = udp_ends("udpout:sim:14550", bind="10.0.0.2", peer="10.0.0.9:14555")
    assert out == UdpEnds(False, ("sim", 14550), ("10.0.0.2", 0), ("10.0.0.9", 14555))
    assert udp_ends("udpout:h:1", bind="127.0.0.1:9000").bind == ("127.0.0.1", 9000)
    assert udp_ends("udpin:127.0.0.1:14550").peer is None  # udpin: anyone unless configured
    assert udp_ends("udpin:127.0.0.1:14550", peer="127.0.0.1:5").peer == ("127.0.0.1", 5)
    assert udp_ends("tcp:127.0.0.1:5760") is None and udp_ends("/dev/ttyACM0,115200") is None
    for url, kw, msg in (
        ("udpin:127.0.0.1:14550", {"bind": "127.0.0.1"}, "bind: only for udpout"),
        ("tcp:127.0.0.1:5760", {"peer": "127.0.0.1:1"}, "peer: only for UDP"),
        ("/dev/ttyACM0", {"bind": "127.0.0.1"}, "bind: only for UDP"),
        ("udpout:127.0.0.1:1", {"peer": "127.0.0.1"}, "peer: expected HOST:PORT"),
        ("udpout:127.0.0.1:1", {"bind": "127.0.0.1:x"}, "bind: expected HOST or HOST:PORT"),
    ):
        with pytest.raises(ValueError, match=msg):
            udp_ends(url, **kw)


def test_bad_config_values_refused_at_load(memory_bus: Bus) -> None:
    with pytest.raises(ConfigError, match="bind: only for udpout"):
        VehicleNode(memory_bus, VehicleConfig(url="udpin:127.0.0.1:14550", bind="127.0.0.1"))
    with pytest.raises(ConfigError, match="target_component must be an integer in 1..255"):
        VehicleNode(memory_bus, VehicleConfig(target_component=0))
    with pytest.raises(ConfigError, match="max_jump_mps"):
        VehicleNode(memory_bus, VehicleConfig(max_jump_mps=0.0))
    with pytest.raises(ConfigError, match="jump_recover_fixes must be an integer >= 1"):
        VehicleNode(memory_bus, VehicleConfig(jump_recover_fixes=0))


# ----------------------------------------------------------------- the node, end to end


def packet(
    lat: float,
    lon: float = LON0,
    sysid: int = 1,
    compid: int = 1,
    boot_ms: int = 0,
    key: bytes | None = None,
) -> bytes:
    """A GLOBAL_POSITION_INT as (sysid, compid) would send it; signed with ``key``."""
    enc = mav2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        enc.signing.secret_key, enc.signing.sign_outgoing = key, True
        enc.signing.timestamp = signing_timestamp()
    msg = mav2.MAVLink_global_position_int_message(
        boot_ms, round(lat * 1e7), round(lon * 1e7), round(ALT0 * 1000), 0, 0, 0, 0, 9000
    )
    return bytes(msg.pack(enc))


@dataclass
class Rig:
    bus: Bus
    node: VehicleNode
    loop: AutopilotLoop
    odoms: list[Odom]
    health: list[Health]

    @property
    def ap(self) -> Autopilot:
        return self.loop.ap

    def from_autopilot(self, buf: bytes) -> None:
        """Write ``buf`` from the autopilot's own socket (its address and port)."""
        addr = self.node.link.local_address
        assert addr is not None
        self.ap.conn.port.sendto(buf, addr)

    def far(self) -> list[Odom]:
        """The odoms more than 100 m from the autopilot's position."""
        return [o for o in self.odoms if abs(o.lat - LAT0) > 1e-3]


def make_rig(bus: Bus, key: Path | None = None, **vehicle_kw) -> Rig:  # noqa: ANN003
    port = free_port()
    ap_cfg = AutopilotConfig(
        endpoint=f"udpin:127.0.0.1:{port}",
        rates_hz=FAST_HB,
        signing_key_file=str(key) if key else "",
    )
    loop = AutopilotLoop(Autopilot(ap_cfg), SAMPLE, close=True)
    cfg = VehicleConfig(
        url=f"udpout:127.0.0.1:{port}",
        link_timeout_s=0.5,
        health_hz=5.0,
        signing_key_file=str(key) if key else "",
        **vehicle_kw,
    )
    node = VehicleNode(bus, cfg)
    odoms: list[Odom] = []
    health: list[Health] = []
    bus.subscribe(Odom.TOPIC, odoms.append)
    bus.subscribe("health/vehicle", health.append)
    node.start()
    bus.publish(MissionOrigin.TOPIC, MissionOrigin(lat0=LAT0, lon0=LON0, alt0=ALT0))
    return Rig(bus, node, loop, odoms, health)


@pytest.fixture
def rig(memory_bus: Bus, request) -> Iterator[Rig]:  # noqa: ANN001
    r = make_rig(memory_bus, **getattr(request, "param", {}))
    try:
        assert wait_for(lambda: len(r.odoms) >= 3, timeout=5.0), "no nav/odom from the autopilot"
        yield r
    finally:
        r.node.stop()
        r.loop.stop()


def test_forged_positions_from_another_socket_never_move_odom(rig: Rig) -> None:
    """The reproduction of issue 22: 30 forged GLOBAL_POSITION_INT (the autopilot's ids, 60
    km north) from another process's socket used to move nav/odom 60 km."""
    local = rig.node.link.local_address
    assert local is not None and local[0] == "127.0.0.1"  # bound to loopback, not 0.0.0.0
    c = rig.node.counters
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as forger:
        forger.bind(("127.0.0.1", 0))
        for k in range(30):
            forger.sendto(packet(LAT0 + FAR, boot_ms=10_000_000 + 100 * k), local)
    assert wait_for(lambda: c["mavlink_foreign_addr"] >= 30 or rig.far(), timeout=5.0)
    n = len(rig.odoms)
    assert wait_for(lambda: len(rig.odoms) >= n + 3, timeout=3.0)  # odom flows on, unmoved
    assert rig.far() == [], f"nav/odom moved by forged packets: {rig.far()[0]}"
    assert all(abs(o.y) < 1.0 for o in rig.odoms)
    assert c["mavlink_foreign_addr"] == 30 and c["odom_jump"] == 0
    assert rig.node.status == "ok"  # a rejected datagram is counted, not a degradation
    assert wait_for(lambda: rig.health[-1].counters["mavlink_foreign_addr"] == 30, 2.0)


def test_forged_positions_with_another_id_never_move_odom(rig: Rig) -> None:
    """From the autopilot's own address (a spoofed source, or another node behind it), but
    another system or component id: dropped before anything reads them."""
    c = rig.node.counters
    for k in range(30):
        ids = ((2, 1), (1, 2), (255, 190))[k % 3]
        rig.from_autopilot(packet(LAT0 + FAR, sysid=ids[0], compid=ids[1], boot_ms=100 * k))
    assert wait_for(lambda: c["mavlink_foreign_id"] >= 30 or rig.far(), timeout=5.0)
    n = len(rig.odoms)
    assert wait_for(lambda: len(rig.odoms) >= n + 3, timeout=3.0)
    assert rig.far() == [] and c["mavlink_foreign_id"] == 30 and c["odom_jump"] == 0


@pytest.mark.parametrize("rig", [{"jump_recover_fixes": 40}], indirect=True)
def test_a_jump_is_rejected_degraded_held_then_recovered_and_reanchored(rig: Rig) -> None:
    c = rig.node.counters
    # the autopilot reports a position 1.1 km away: held, degraded with the reason
    rig.loop.nav = replace(SAMPLE, lat=LAT0 + 0.01)
    assert wait_for(lambda: c["odom_jump"] == 1, timeout=3.0)
    assert wait_for(lambda: rig.node.status == "degraded", timeout=1.0)
    msg = rig.node.message
    assert msg.startswith("position jump rejected: 1112 m in 0.1") and "nav/odom held" in msg
    assert wait_for(lambda: any(h.status == "degraded" for h in rig.health), timeout=2.0)
    n, held = len(rig.odoms), c["odom_held"]
    assert wait_for(lambda: c["odom_held"] >= held + 3, timeout=2.0)
    assert len(rig.odoms) == n and rig.far() == []  # no nav/odom from those fixes
    # back where the boat was: believed at once, the health follows JUMP_HOLD_S later
    t_back = time.monotonic()  # the recovery, and so the hold, starts after this
    rig.loop.nav = SAMPLE
    assert wait_for(lambda: c["odom_recovered"] == 1, timeout=3.0)
    assert wait_for(lambda: len(rig.odoms) > n, timeout=1.0)
    assert wait_for(lambda: "recovered, nav/odom resumed" in rig.node.message, timeout=1.0)
    assert wait_for(lambda: rig.node.status == "ok", timeout=JUMP_HOLD_S + 2.0)
    assert time.monotonic() - t_back >= JUMP_HOLD_S and rig.node.message == ""
    # a jump that stays (40 consistent fixes at 10 Hz): the new track is believed
    rig.loop.nav = replace(SAMPLE, lat=LAT0 + 0.01)
    assert wait_for(lambda: c["odom_reanchored"] == 1, timeout=5.0)
    assert c["odom_jump"] == 2 and c["odom_held"] >= held + 3 + 38
    assert wait_for(lambda: rig.far(), timeout=1.0)
    assert rig.far()[-1].y == pytest.approx(1112.0, abs=2.0)
    assert wait_for(lambda: "reanchored, nav/odom resumed" in rig.node.message, timeout=1.0)


def test_a_one_fix_outlier_is_seen_in_health_and_never_in_odom(rig: Rig) -> None:
    """One impossible fix from the autopilot itself (address, ids right): rejected, the
    next genuine fix recovers, and the health shows it for JUMP_HOLD_S."""
    c = rig.node.counters
    rig.from_autopilot(packet(LAT0 + FAR, boot_ms=int((time.monotonic() - 1.0) * 1000)))
    assert wait_for(lambda: c["odom_recovered"] == 1, timeout=3.0)
    assert c["odom_jump"] == 1 and rig.far() == []
    assert wait_for(
        lambda: any("position jump rejected: 600" in h.message for h in rig.health), 3.0
    )


@pytest.fixture
def key(tmp_path: Path) -> Path:
    return key_file(tmp_path, KEY.hex())


def test_signed_link_end_to_end_and_unsigned_packets_ignored(memory_bus: Bus, key: Path) -> None:
    r = make_rig(memory_bus, key)
    try:
        c, ap = r.node.counters, r.ap
        assert wait_for(lambda: len(r.odoms) >= 3, timeout=5.0), dict(c)
        assert r.node.link.signing and ap.signing
        # commands both ways: the autopilot checks our signatures, we check its ack's
        assert memory_bus.query(VehicleCommand.TOPIC, VehicleCommand(op="arm")).ok
        assert ap.armed
        assert ap.counters["unsigned"] == ap.counters["bad_signature"] == 0
        # from the autopilot's socket with its ids: unsigned, or signed with another key
        for k in range(10):
            r.from_autopilot(packet(LAT0 + FAR, boot_ms=100 * k))
            r.from_autopilot(packet(LAT0 + FAR, boot_ms=100 * k, key=bytes(range(32))))
        assert wait_for(lambda: c["mavlink_unsigned"] >= 10 and c["mavlink_bad_signature"] >= 10)
        n = len(r.odoms)
        assert wait_for(lambda: len(r.odoms) >= n + 3, timeout=3.0)
        assert r.far() == [] and c["odom_jump"] == 0 and c["mavlink_bad"] == 0
        assert (c["mavlink_unsigned"], c["mavlink_bad_signature"]) == (10, 10)
        # signed by the right key but from another system id: the id check still applies
        r.from_autopilot(packet(LAT0 + FAR, sysid=7, key=KEY))
        assert wait_for(lambda: c["mavlink_foreign_id"] == 1, timeout=2.0)
        # an unsigned ground station is ignored by the signing autopilot
        port = int(ap.cfg.endpoint.rpartition(":")[2])
        gcs = Gcs(port)
        try:
            gcs.mav.command_long_send(
                1, 1, mav2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0
            )
            assert wait_for(lambda: ap.counters["unsigned"] >= 1, timeout=2.0)
            assert ap.armed  # the disarm was not obeyed
        finally:
            gcs.close()
    finally:
        r.node.stop()
        r.loop.stop()


def test_signing_on_one_side_only_gets_no_link(memory_bus: Bus, key: Path) -> None:
    """The bridge signs, the autopilot does not: every telemetry packet is unsigned, so no
    heartbeat is believed and no odom published."""
    port = free_port()
    loop = AutopilotLoop(
        Autopilot(AutopilotConfig(endpoint=f"udpin:127.0.0.1:{port}", rates_hz=FAST_HB)),
        SAMPLE,
        close=True,
    )
    cfg = VehicleConfig(url=f"udpout:127.0.0.1:{port}", signing_key_file=str(key))
    node = VehicleNode(memory_bus, cfg)
    node.start()
    try:
        memory_bus.publish(MissionOrigin.TOPIC, MissionOrigin(lat0=LAT0, lon0=LON0, alt0=ALT0))
        assert wait_for(lambda: node.counters["mavlink_unsigned"] >= 20, timeout=5.0)
        assert node.counters["mavlink_rx"] == 0 and node.counters["nav/odom.published"] == 0
        assert node.failsafe.link_state() != "ok"
    finally:
        node.stop()
        loop.stop()


def test_key_file_modes_are_checked_where_the_key_is(tmp_path: Path) -> None:
    """The mode check is on the file the path names (a symlink's target)."""
    p = key_file(tmp_path, KEY.hex(), 0o644)
    link = tmp_path / "link.key"
    os.symlink(p, link)
    with pytest.raises(ConfigError, match="world-readable"):
        load_signing_key(link)
    p.chmod(0o600)
    assert load_signing_key(link) == KEY


def test_a_replayed_or_stale_command_is_refused_and_never_sent(rig: Rig) -> None:
    from common import clock

    bus, node, ap = rig.bus, rig.node, rig.ap
    assert wait_for(lambda: node.failsafe.link_state() == "ok", timeout=5.0)
    age = node.config.max_command_age_s  # type: ignore[attr-defined]
    for stamp, why in ((0.0, "not a clock time"), (clock.now() - age - 5.0, "ago")):
        r = bus.query(VehicleCommand.TOPIC, VehicleCommand(op="arm", stamp=stamp), timeout=5.0)
        assert not r.ok and why in r.error, r.error
    assert not ap.armed and node.counters["command_stale"] == 2
    assert bus.query(VehicleCommand.TOPIC, VehicleCommand(op="arm"), timeout=5.0).ok
    assert ap.armed
