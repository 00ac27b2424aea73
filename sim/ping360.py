"""Ping360 emulator: the Blue Robotics ping protocol over UDP, as a stock ``brping.Ping360``
client sees a real Ping360 (or its Ethernet bridge) at ``host:port``.

Messages are built and parsed with brping's own ``PingMessage`` / ``PingParser`` and
``definitions``; every datagram is parsed on its own (a UDP datagram carries whole messages).

Answered:

- ``COMMON_GENERAL_REQUEST`` (and brping's "legacy" request: an empty message whose id is
  the one requested) for ``PROTOCOL_VERSION`` (1.0.0), ``DEVICE_INFORMATION`` (device_type 2
  = Ping360, firmware 3.3.0) and ``PING360_DEVICE_DATA`` (the current settings, no samples:
  what ``Ping360.initialize()`` / ``readDeviceInformation()`` read); others get a NACK.
- ``PING360_TRANSDUCER``: the settings are stored; with ``transmit = 1`` the head moves to
  ``angle``, pings and replies ``PING360_DEVICE_DATA`` with ``number_of_samples`` samples
  from ``model_fn(angle, n_samples, sample_period, transmit_duration, gain_setting)``;
  with ``transmit = 0`` it replies the settings without samples once the head has moved.
  Out-of-range settings (angle >= 400, samples outside 1..1200, sample_period outside
  80..40000, transmit_duration outside 1..1000) get a NACK, as the device does. ``mode`` is
  not checked (brping's ``transmitAngle`` sends 0).
- ``PING360_AUTO_TRANSMIT`` / ``PING360_MOTOR_OFF`` / ``PING360_RESET``: not emulated
  (NACK for auto-transmit; motor-off and reset are accepted silently). The onboard service
  drives the head ping by ping.

Timing (device seconds, divided by ``time_scale`` for the wall clock): a transmitting
reply is sent ``motor_s_per_grad x |angle step| (shortest way) + transmit_duration +
n_samples x sample_period x 25 ns (the round trip to the last sample) + processing_s``
after the request, or after the previous ping finishes (one ping at a time). With the
defaults a 1-gradian step at 20 m range (1200 samples, sample_period 889) takes
1.5 + 0.1 + 26.7 + 8 ~ 36 ms. The model is evaluated when the command arrives (the pose
at transmit time).

Faults: ``dropout`` (while True nothing is answered, pending replies are dropped) and
``noise_spikes`` (while True a fraction ``spike_fraction`` of samples is saturated).
Counters: ``requests`` (valid messages received), ``pings``, ``replies``, ``bad_packets``
(datagrams with no valid message or a checksum/format error), ``nacks``, ``dropped``.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import select
import socket
import struct
import threading
import time
from collections.abc import Callable

import numpy as np
from brping import definitions
from brping.pingmessage import PingMessage, PingParser, asciiMsgs, variable_msgs

log = logging.getLogger(__name__)

Reply = tuple[bytes, tuple[str, int]]


def default_time_scale() -> float:
    """``common.clock``'s scale (``ASV_TIME_SCALE``; a scale without an epoch raises
    ``common.clock.ClockError`` as in every other process)."""
    from common import clock

    return float(clock.scale())


class _Message(PingMessage):
    """brping's PingMessage, able to build text messages (NACK, ASCII_TEXT): brping's
    constructor initialises their text field to 0 and then fails taking its length."""

    def update_payload_length(self) -> None:
        names = getattr(self, "payload_field_names", ())
        if self.message_id in asciiMsgs and names and isinstance(getattr(self, names[-1]), int):
            setattr(self, names[-1], bytearray())
        super().update_payload_length()


def pack(
    msg_id: int, payload_dict: dict | None = None, dst: int = 0, src: int = 0, **fields
) -> bytes:
    """A brping message ``msg_id`` with ``fields`` set, packed to bytes."""
    m = _Message(msg_id, payload_dict=payload_dict)
    for k, v in fields.items():
        setattr(m, k, v)
    m.src_device_id = src
    m.dst_device_id = dst
    var = m.payload_field_names[-1] if m.payload_field_names else None
    if (msg_id in variable_msgs or msg_id in asciiMsgs) and var and len(getattr(m, var)) == 0:
        # brping cannot pack an empty variable field (its format then lacks the field);
        # pack one placeholder byte and drop it: header length and checksum fixed up
        # with PingMessage's own checksum rule.
        setattr(m, var, bytearray(b"\0"))
        raw = m.pack_msg_data()[: -PingMessage.checksumLength - 1]
        m.msg_data = raw
        m.payload_length -= 1
        raw[2:4] = struct.pack("<H", m.payload_length)
        return bytes(raw + struct.pack("<H", m.calculate_checksum()))
    return bytes(m.pack_msg_data())


class PingUdpServer:
    """A ping-protocol device on a UDP socket, served by a background thread.

    Subclasses implement :meth:`handle` (one parsed message → replies now, or schedule
    delayed ones with :meth:`send_at`) and optionally :meth:`tick` (called every loop).
    The loop blocks in ``select`` (at most ``idle_s``) so it is cheap when idle and
    :meth:`stop` returns within about ``idle_s``.
    """

    idle_s = 0.05
    device_id = 1
    device_type = 0
    firmware: tuple[int, int, int] = (0, 0, 0)
    payload_dict: dict = definitions.payload_dict_all

    def __init__(
        self, host: str = "127.0.0.1", port: int = 0, time_scale: float | None = None
    ) -> None:
        self.host = host
        self.port = port
        self.time_scale = float(time_scale) if time_scale else default_time_scale()
        self.dropout = False
        self.requests = 0
        self.replies = 0
        self.bad_packets = 0
        self.nacks = 0
        self.dropped = 0
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._pending: list[tuple[float, int, bytes, tuple[str, int]]] = []
        self._seq = itertools.count()
        self._lock = threading.Lock()

    # ------------------------------------------------------------------ lifecycle

    @property
    def address(self) -> tuple[str, int]:
        return self.host, self.port

    def start(self) -> PingUdpServer:
        if self._thread is not None:
            return self
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind((self.host, self.port))
        s.setblocking(False)
        self._sock = s
        self.port = s.getsockname()[1]
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=type(self).__name__, daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        self._pending.clear()

    def __enter__(self):  # noqa: ANN204
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ helpers

    def device_s(self, wall_s: float) -> float:
        return wall_s * self.time_scale

    def send_at(self, due_wall: float, data: bytes, addr: tuple[str, int]) -> None:
        """Send ``data`` to ``addr`` at ``time.monotonic() == due_wall``."""
        with self._lock:
            heapq.heappush(self._pending, (due_wall, next(self._seq), data, addr))

    def pack(self, msg_id: int, **fields) -> bytes:
        return pack(msg_id, self.payload_dict, dst=0, src=self.device_id, **fields)

    def common_reply(self, req: int) -> bytes | None:
        """The reply to a common request (protocol version, device information), or None.

        ``device_type`` and ``firmware`` (major, minor, patch) are class attributes."""
        if req == definitions.COMMON_PROTOCOL_VERSION:
            return self.pack(req, version_major=1, version_minor=0, version_patch=0, reserved=0)
        if req == definitions.COMMON_DEVICE_INFORMATION:
            major, minor, patch = self.firmware
            return self.pack(
                req,
                device_type=self.device_type,
                device_revision=1,
                firmware_version_major=major,
                firmware_version_minor=minor,
                firmware_version_patch=patch,
                reserved=0,
            )
        return None

    def nack(self, msg_id: int, text: str) -> bytes:
        self.nacks += 1
        return self.pack(
            definitions.COMMON_NACK, nacked_id=msg_id, nack_message=text.encode("ascii")
        )

    def handle(self, msg: PingMessage, addr: tuple[str, int]) -> list[bytes]:  # pragma: no cover
        raise NotImplementedError

    def tick(self, now: float) -> None:
        """Called every loop iteration (``now`` = ``time.monotonic()``)."""

    def next_wakeup(self) -> float | None:
        """A monotonic time the loop should wake at (besides pending replies), or None."""
        return None

    # ------------------------------------------------------------------ the loop

    def _run(self) -> None:
        sock = self._sock
        assert sock is not None
        while not self._stop.is_set():
            now = time.monotonic()
            wake = [now + self.idle_s]
            with self._lock:
                if self._pending:
                    wake.append(self._pending[0][0])
            nw = self.next_wakeup()
            if nw is not None:
                wake.append(nw)
            timeout = max(0.0, min(wake) - now)
            try:
                ready, _, _ = select.select([sock], [], [], timeout)
            except (OSError, ValueError):
                break
            if ready:
                for _ in range(64):  # drain what is there
                    try:
                        data, addr = sock.recvfrom(65535)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:
                        break
                    self._datagram(data, addr)
            now = time.monotonic()
            self.tick(now)
            self._flush(now)

    def _flush(self, now: float) -> None:
        while True:
            with self._lock:
                if not self._pending or self._pending[0][0] > now:
                    return
                _, _, data, addr = heapq.heappop(self._pending)
            if self.dropout:
                self.dropped += 1
                continue
            self._send(data, addr)

    def _send(self, data: bytes, addr: tuple[str, int]) -> None:
        try:
            assert self._sock is not None
            self._sock.sendto(data, addr)
            self.replies += 1
        except OSError as e:
            log.debug("send to %s failed: %s", addr, e)

    def _datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        parser = PingParser(payload_dict=self.payload_dict)
        msgs: list[PingMessage] = []
        bad = False
        try:
            for b in data:
                st = parser.parse_byte(b)
                if st == PingParser.NEW_MESSAGE:
                    msgs.append(parser.rx_msg)
                elif st == PingParser.ERROR:
                    bad = True
        except Exception:  # noqa: BLE001 - malformed bytes must not kill the device
            bad = True
        if parser.state not in (PingParser.WAIT_START, PingParser.ERROR):
            bad = True  # a truncated message
        msgs = [m for m in msgs if hasattr(m, "payload_field_names")]
        if bad or not msgs:
            self.bad_packets += 1
        for m in msgs:
            self.requests += 1
            if self.dropout:
                self.dropped += 1
                continue
            try:
                out = self.handle(m, addr)
            except Exception:  # noqa: BLE001
                log.exception("handling message %s", getattr(m, "message_id", "?"))
                self.bad_packets += 1
                continue
            for d in out:
                self._send(d, addr)

    def requested_id(self, msg: PingMessage) -> int | None:
        """The id asked for by a general request, or by brping's legacy empty request."""
        if msg.message_id == definitions.COMMON_GENERAL_REQUEST:
            return int(msg.requested_id)
        return None


class Ping360Emulator(PingUdpServer):
    """A Ping360 at ``host:port`` (UDP); see the module docstring.

    ``model_fn(angle, n_samples, sample_period, transmit_duration, gain_setting)`` returns
    the ping's intensities (uint8-able array of ``n_samples``), e.g.
    :meth:`sim.sonar_model.SonarModel.ping360_fn`.
    """

    device_id = 2
    device_type = 2  # Ping360
    firmware = (3, 3, 0)
    payload_dict = definitions.payload_dict_all

    def __init__(
        self,
        model_fn: Callable[[int, int, int, int, int], np.ndarray],
        host: str = "127.0.0.1",
        port: int = 12345,
        time_scale: float | None = None,
        motor_s_per_grad: float = 0.0015,
        processing_s: float = 0.008,
        spike_fraction: float = 0.02,
        seed: int = 0,
    ) -> None:
        super().__init__(host, port, time_scale)
        self.model_fn = model_fn
        self.motor_s_per_grad = motor_s_per_grad
        self.processing_s = processing_s
        self.noise_spikes = False
        self.spike_fraction = spike_fraction
        self.pings = 0
        self.model_cpu_s = 0.0  # total CPU (thread time) spent in model_fn
        self._rng = np.random.default_rng(seed)
        self.settings = {
            "mode": 1,
            "gain_setting": 0,
            "angle": 0,
            "transmit_duration": 32,
            "sample_period": 80,
            "transmit_frequency": 740,
            "number_of_samples": 1200,
        }
        self._head = 0  # where the head is (gradians)
        self._busy_until = 0.0  # monotonic wall time the current ping ends

    def ping_duration(
        self, step_grad: int, n_samples: int, sample_period: int, transmit_duration_us: int
    ) -> float:
        """Device seconds from command to reply for a ping (see the module docstring)."""
        return (
            self.motor_s_per_grad * step_grad
            + transmit_duration_us * 1e-6
            + n_samples * sample_period * 25e-9
            + self.processing_s
        )

    def _device_data(self, data: bytes = b"") -> bytes:
        s = self.settings
        return self.pack(
            definitions.PING360_DEVICE_DATA,
            mode=1,
            gain_setting=s["gain_setting"],
            angle=s["angle"],
            transmit_duration=s["transmit_duration"],
            sample_period=s["sample_period"],
            transmit_frequency=s["transmit_frequency"],
            number_of_samples=s["number_of_samples"],
            data_length=len(data),
            data=bytearray(data),
        )

    def handle(self, msg: PingMessage, addr: tuple[str, int]) -> list[bytes]:
        mid = msg.message_id
        req = self.requested_id(msg)
        if (
            req is None
            and msg.payload_length == 0
            and mid
            in (
                definitions.COMMON_PROTOCOL_VERSION,
                definitions.COMMON_DEVICE_INFORMATION,
                definitions.PING360_DEVICE_DATA,
            )
        ):
            req = mid  # brping's legacy request form
        if req is not None:
            common = self.common_reply(req)
            if common is not None:
                return [common]
            if req == definitions.PING360_DEVICE_DATA:
                return [self._device_data()]
            return [self.nack(req, "request not supported")]
        if mid == definitions.PING360_TRANSDUCER:
            return self._transducer(msg, addr)
        if mid in (definitions.PING360_MOTOR_OFF, definitions.PING360_RESET):
            return []
        return [self.nack(mid, "message not supported")]

    def _transducer(self, msg: PingMessage, addr: tuple[str, int]) -> list[bytes]:
        angle, n = int(msg.angle), int(msg.number_of_samples)
        sp, tx = int(msg.sample_period), int(msg.transmit_duration)
        if not (0 <= angle < 400 and 1 <= n <= 1200 and 80 <= sp <= 40000 and 1 <= tx <= 1000):
            return [self.nack(msg.message_id, "parameter out of range")]
        s = self.settings
        s.update(
            gain_setting=int(msg.gain_setting),
            angle=angle,
            transmit_duration=tx,
            sample_period=sp,
            transmit_frequency=int(msg.transmit_frequency),
            number_of_samples=n,
        )
        step = abs(angle - self._head) % 400
        step = min(step, 400 - step)
        self._head = angle
        now = time.monotonic()
        start = max(now, self._busy_until)
        if not msg.transmit:
            due = start + self.motor_s_per_grad * step / self.time_scale
            self._busy_until = due
            self.send_at(due, self._device_data(), addr)
            return []
        t0 = time.thread_time()
        prof = np.asarray(self.model_fn(angle, n, sp, tx, s["gain_setting"]))
        prof = np.clip(prof, 0, 255).astype(np.uint8)
        if prof.shape != (n,):
            raise ValueError(f"model_fn returned shape {prof.shape}, expected ({n},)")
        if self.noise_spikes:
            prof = prof.copy()
            prof[self._rng.random(n) < self.spike_fraction] = 255
        self.model_cpu_s += time.thread_time() - t0
        self.pings += 1
        due = start + self.ping_duration(step, n, sp, tx) / self.time_scale
        self._busy_until = due
        self.send_at(due, self._device_data(prof.tobytes()), addr)
        return []
