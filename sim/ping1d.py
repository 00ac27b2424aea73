"""Ping1D (Blue Robotics echosounder) emulator: the ping protocol over UDP, as a stock
``brping.Ping1D`` client sees the real device at ``host:port``.

Requests are answered both as ``COMMON_GENERAL_REQUEST`` and as brping's Ping1D "legacy"
request (an empty message whose id is the one requested, what ``Ping1D.get_*`` send):
``PROTOCOL_VERSION``, ``DEVICE_INFORMATION`` (device_type 1), ``FIRMWARE_VERSION``,
``DEVICE_ID``, ``VOLTAGE_5``, ``SPEED_OF_SOUND``, ``RANGE``, ``MODE_AUTO``,
``PING_INTERVAL``, ``GAIN_SETTING``, ``TRANSMIT_DURATION``, ``GENERAL_INFO``,
``DISTANCE_SIMPLE``, ``DISTANCE``, ``PROCESSOR_TEMPERATURE``, ``PCB_TEMPERATURE``,
``PING_ENABLE``, ``PROFILE`` (200 points, a synthetic echo at the distance). The setters
(``SET_*``) update the state and are ACKed; ``CONTINUOUS_START`` / ``STOP`` stream
``PROFILE`` / ``DISTANCE`` messages at the ping interval to the last client.

Replies are built with ``definitions.payload_dict_ping1d`` (the device's wire layouts).
Note: brping 0.2.5's ``Ping1D()`` parses with ``payload_dict_all``, where S500 messages
reuse the ids 1203/1206/1207/1211/1213 with other field names, so the stock client's
``get_distance_simple`` / ``get_speed_of_sound`` / ``get_processor_temperature`` /
``get_ping_interval`` / ``get_gain_setting`` / ``get_range`` / ``get_firmware_version``
read stale or missing attributes against a real device as well;
``Ping1D(payload_dict=definitions.payload_dict_ping1d)`` reads them. Its
``set_speed_of_sound`` always sends 0 (it packs with the S500 field name), which this
device NACKs (accepted: 1000..2000 m/s).

The device pings every ``ping_interval`` ms (default 100, device time; divided by
``time_scale``): a request within the same interval gets the same measurement (same
``ping_number``). ``model_fn()`` returns (distance m, confidence 0..100), e.g.
:meth:`sim.sonar_model.SonarModel.ping1d_fn`. Fault: ``dropout``.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from brping import definitions
from brping.pingmessage import PingMessage

from sim.ping360 import PingUdpServer

D = definitions
PING1D_DICT = {**definitions.payload_dict_common, **definitions.payload_dict_ping1d}
GAIN_TABLE = (0.6, 1.8, 5.5, 12.9, 30.2, 66.1, 144.0)


class Ping1DEmulator(PingUdpServer):
    """A Ping1D at ``host:port`` (UDP); see the module docstring."""

    device_id = 1
    device_type = 1  # Ping1D / echosounder
    firmware = (3, 29, 0)
    payload_dict = PING1D_DICT

    def __init__(
        self,
        model_fn: Callable[[], tuple[float, int]],
        host: str = "127.0.0.1",
        port: int = 12346,
        time_scale: float | None = None,
    ) -> None:
        super().__init__(host, port, time_scale)
        self.model_fn = model_fn
        self.state = {
            "device_id": 1,
            "speed_of_sound": 1_500_000,  # mm/s
            "scan_start": 0,
            "scan_length": 5000,  # mm
            "mode_auto": 1,
            "ping_interval": 100,  # ms
            "gain_setting": 0,
            "ping_enabled": 1,
        }
        self.ping_number = 0
        self._meas: tuple[int, int] = (0, 0)  # distance mm, confidence
        self._meas_wall = -1e9
        self._stream: dict[int, tuple[str, int]] = {}  # message id → client
        self._next_stream = 0.0

    # ------------------------------------------------------------------ measurement

    def _interval_wall(self) -> float:
        return max(self.state["ping_interval"], 1) * 1e-3 / self.time_scale

    def measure(self) -> tuple[int, int]:
        """The current ping's (distance mm, confidence %), pinging again if it is stale."""
        now = time.monotonic()
        if now - self._meas_wall >= self._interval_wall():
            dist, conf = self.model_fn()
            self._meas = (int(round(max(float(dist), 0.0) * 1000.0)), int(np.clip(conf, 0, 100)))
            self._meas_wall = now
            self.ping_number += 1
            if self.state["mode_auto"]:
                want = max(1000, int(self._meas[0] * 1.5))
                self.state["scan_start"], self.state["scan_length"] = 0, min(want, 50_000)
        return self._meas

    def _transmit_duration(self) -> int:
        return int(np.clip(self.state["scan_length"] / 50.0, 50, 500))  # us

    def _distance_fields(self) -> dict:
        d, c = self.measure()
        s = self.state
        return dict(
            distance=d,
            confidence=c,
            transmit_duration=self._transmit_duration(),
            ping_number=self.ping_number,
            scan_start=s["scan_start"],
            scan_length=s["scan_length"],
            gain_setting=s["gain_setting"],
        )

    def _profile(self) -> bytes:
        f = self._distance_fields()
        n = 200
        r = f["scan_start"] + (np.arange(n) + 0.5) * f["scan_length"] / n
        width = max(f["scan_length"] / n * 2, 30.0)
        prof = 10 + 5 * np.exp(-r / 300.0) * 40
        if f["confidence"] > 0:
            prof = prof + 2.4 * f["confidence"] * np.exp(-0.5 * ((r - f["distance"]) / width) ** 2)
        data = np.clip(prof, 0, 255).astype(np.uint8).tobytes()
        return self.pack(D.PING1D_PROFILE, **f, profile_data_length=n, profile_data=bytearray(data))

    # ------------------------------------------------------------------ protocol

    def reply(self, req: int) -> bytes | None:
        s = self.state
        common = self.common_reply(req)
        if common is not None:
            return common
        if req == D.PING1D_FIRMWARE_VERSION:
            major, minor, _ = self.firmware
            return self.pack(
                req,
                device_type=1,
                device_model=1,
                firmware_version_major=major,
                firmware_version_minor=minor,
            )
        if req == D.PING1D_DEVICE_ID:
            return self.pack(req, device_id=s["device_id"])
        if req == D.PING1D_VOLTAGE_5:
            return self.pack(req, voltage_5=5010)
        if req == D.PING1D_SPEED_OF_SOUND:
            return self.pack(req, speed_of_sound=s["speed_of_sound"])
        if req == D.PING1D_RANGE:
            self.measure()
            return self.pack(req, scan_start=s["scan_start"], scan_length=s["scan_length"])
        if req == D.PING1D_MODE_AUTO:
            return self.pack(req, mode_auto=s["mode_auto"])
        if req == D.PING1D_PING_INTERVAL:
            return self.pack(req, ping_interval=s["ping_interval"])
        if req == D.PING1D_GAIN_SETTING:
            return self.pack(req, gain_setting=s["gain_setting"])
        if req == D.PING1D_TRANSMIT_DURATION:
            self.measure()
            return self.pack(req, transmit_duration=self._transmit_duration())
        if req == D.PING1D_GENERAL_INFO:
            return self.pack(
                req,
                firmware_version_major=3,
                firmware_version_minor=29,
                voltage_5=5010,
                ping_interval=s["ping_interval"],
                gain_setting=s["gain_setting"],
                mode_auto=s["mode_auto"],
            )
        if req == D.PING1D_DISTANCE_SIMPLE:
            d, c = self.measure()
            return self.pack(req, distance=d, confidence=c)
        if req == D.PING1D_DISTANCE:
            return self.pack(req, **self._distance_fields())
        if req == D.PING1D_PROCESSOR_TEMPERATURE:
            return self.pack(req, processor_temperature=4150)
        if req == D.PING1D_PCB_TEMPERATURE:
            return self.pack(req, pcb_temperature=3620)
        if req == D.PING1D_PING_ENABLE:
            return self.pack(req, ping_enabled=s["ping_enabled"])
        if req == D.PING1D_PROFILE:
            return self._profile()
        return None

    _SETTERS = {
        D.PING1D_SET_DEVICE_ID: (("device_id", "device_id"),),
        D.PING1D_SET_SPEED_OF_SOUND: (("speed_of_sound", "speed_of_sound"),),
        D.PING1D_SET_RANGE: (("scan_start", "scan_start"), ("scan_length", "scan_length")),
        D.PING1D_SET_MODE_AUTO: (("mode_auto", "mode_auto"),),
        D.PING1D_SET_PING_INTERVAL: (("ping_interval", "ping_interval"),),
        D.PING1D_SET_GAIN_SETTING: (("gain_setting", "gain_setting"),),
        D.PING1D_SET_PING_ENABLE: (("ping_enabled", "ping_enabled"),),
    }

    def handle(self, msg: PingMessage, addr: tuple[str, int]) -> list[bytes]:
        mid = msg.message_id
        req = self.requested_id(msg)
        if req is None and msg.payload_length == 0 and mid != D.COMMON_GENERAL_REQUEST:
            req = mid  # legacy request: an empty message with the wanted id
        if req is not None and mid not in self._SETTERS:
            out = self.reply(req)
            return [out if out is not None else self.nack(req, "request not supported")]
        if mid in self._SETTERS:
            if mid == D.PING1D_SET_SPEED_OF_SOUND and not (
                1_000_000 <= int(msg.speed_of_sound) <= 2_000_000
            ):
                return [self.nack(mid, "speed of sound out of range")]
            for field, key in self._SETTERS[mid]:
                self.state[key] = int(getattr(msg, field))
            if mid == D.PING1D_SET_GAIN_SETTING:
                self.state["gain_setting"] = int(np.clip(self.state["gain_setting"], 0, 6))
            if mid == D.PING1D_SET_RANGE:
                self.state["mode_auto"] = 0
            return [self.pack(D.COMMON_ACK, acked_id=mid)]
        if mid == D.PING1D_CONTINUOUS_START:
            self._stream[int(msg.id)] = addr
            self._next_stream = time.monotonic()
            return [self.pack(D.COMMON_ACK, acked_id=mid)]
        if mid == D.PING1D_CONTINUOUS_STOP:
            self._stream.pop(int(msg.id), None)
            return [self.pack(D.COMMON_ACK, acked_id=mid)]
        return [self.nack(mid, "message not supported")]

    def next_wakeup(self) -> float | None:
        return self._next_stream if self._stream else None

    def tick(self, now: float) -> None:
        if not self._stream or now < self._next_stream:
            return
        self._next_stream = now + self._interval_wall()
        if self.dropout or not self.state["ping_enabled"]:
            return
        self._meas_wall = -1e9  # a fresh ping
        for mid, addr in list(self._stream.items()):
            out = self.reply(mid)
            if out is not None:
                self._send(out, addr)
