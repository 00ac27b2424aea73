"""The sonar devices over stock brping clients (the service's only I/O besides the bus).

URLs (DESIGN "Device interfaces"): ``udp:HOST:PORT`` (a Ping360 / Ping1D on Ethernet, or the
simulator's emulators) or ``serial:DEVICE[:BAUD]`` (``serial:/dev/ttyUSB0:115200``; baud
default 115200). :func:`parse_url` is the one parser; it raises ``ValueError`` naming the
URL and the expected forms.

:class:`Ping360Link` drives a ``brping.Ping360`` ping by ping: ``control_transducer`` with
``transmit = 1`` at a head angle, then waits for the ``PING360_DEVICE_DATA`` of that angle.
It never raises on a bad reply: each ping ends as one :class:`PingReply` status (ok,
timeout, nack, bad) and the link counts what it saw in ``counters`` (``malformed``:
bytes that failed the protocol's checksum/framing, from brping's parser; ``stale``: replies
for another angle, e.g. a late one after a timeout, skipped; ``bad``: a reply whose sample
count does not match the request). Before each command the link drains what nobody
waited for and resets brping's parser if it is left inside a message (garbage with a
bogus length would otherwise swallow the following replies). I/O errors (a vanished
serial port, ICMP port unreachable on UDP) raise :class:`DeviceError`.

:class:`Ping1DLink` reads ``distance_simple`` from a ``brping.Ping1D`` built with
``payload_dict=definitions.payload_dict_ping1d`` (brping 0.2.5's default dictionary decodes
some Ping1D replies with S500 layouts), with the Ping1D's legacy requests as the stock
getters send them (``FIRMWARE_VERSION`` to identify it, ``DISTANCE_SIMPLE``).

Ping settings (:func:`ping_settings`): ``sample_period`` (25 ns ticks) so that ``n_samples``
cover ``range_m`` at ``speed_of_sound``; ``transmit_duration`` as Blue Robotics' Ping Viewer
chooses it (8000 x range / c us, at least 2.5 sample periods, clamped to 5..500 us).
"""

from __future__ import annotations

import abc
import contextlib
import io
import logging
import math
import time
from dataclasses import dataclass
from typing import Literal

import numpy as np
from brping import Ping1D, Ping360, definitions
from brping.pingmessage import PingParser

log = logging.getLogger("asv.sonar")
TICK_S = 25e-9  # Ping360 sample_period unit
DEVICE_TYPE_PING1D, DEVICE_TYPE_PING360 = 1, 2
DEFAULT_BAUD = 115200


class DeviceError(OSError):
    """The device cannot be opened or its link failed (the service retries)."""


@dataclass(frozen=True)
class DeviceUrl:
    """A parsed device URL: ``kind`` "udp" (``host``, ``port``) or "serial" (``device``,
    ``baud``)."""

    kind: Literal["udp", "serial"]
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = DEFAULT_BAUD

    def __str__(self) -> str:
        if self.kind == "udp":
            return f"udp:{self.host}:{self.port}"
        return f"serial:{self.device}:{self.baud}"


def parse_url(url: str, port: int = 0) -> DeviceUrl:
    """Parse ``udp:HOST:PORT`` or ``serial:DEVICE[:BAUD]``; ``port`` > 0 replaces a udp
    URL's port (the simulator stack sets only ports). ValueError on anything else."""
    u = url.strip()
    forms = "expected udp:HOST:PORT or serial:DEVICE[:BAUD] (e.g. serial:/dev/ttyUSB0:115200)"
    scheme, sep, rest = u.partition(":")
    if not sep or scheme not in ("udp", "serial") or not rest:
        raise ValueError(f"device URL {url!r}: {forms}")
    if scheme == "udp":
        host, _, p = rest.rpartition(":")
        if not host or not p.isdigit() or not 0 < int(p) < 65536:
            raise ValueError(f"device URL {url!r}: expected udp:HOST:PORT with PORT 1..65535")
        if port:
            if not 0 < port < 65536:
                raise ValueError(f"port {port} for {url!r}: must be 1..65535")
            p = str(port)
        return DeviceUrl("udp", host=host, port=int(p))
    if port:
        raise ValueError(f"a port ({port}) is given for the serial device URL {url!r}")
    dev, _, baud = rest.rpartition(":")
    if not dev or not baud.isdigit():  # no (numeric) baud: the whole rest is the device
        dev, baud = rest, ""
    if baud and int(baud) <= 0:
        raise ValueError(f"device URL {url!r}: baud must be > 0")
    return DeviceUrl("serial", device=dev, baud=int(baud) if baud else DEFAULT_BAUD)


@dataclass(frozen=True)
class PingSettings:
    """One ping's device settings: ``n_samples``, ``sample_period`` (25 ns ticks),
    ``transmit_duration`` (us), ``transmit_frequency`` (kHz), ``gain_setting`` (0 low,
    1 normal, 2 high); ``range_m`` = what the samples actually cover (m)."""

    n_samples: int
    sample_period: int
    transmit_duration: int
    transmit_frequency: int
    gain_setting: int
    range_m: float


def ping_settings(
    range_m: float,
    n_samples: int,
    gain_setting: int,
    transmit_frequency: int = 740,
    speed_of_sound: float = 1500.0,
) -> PingSettings:
    """Device settings covering ``range_m`` metres with ``n_samples`` samples (see the module
    docstring); ValueError when the device cannot do it."""
    if not 1 <= n_samples <= 1200:
        raise ValueError(f"n_samples must be 1..1200, got {n_samples}")
    if gain_setting not in (0, 1, 2):
        raise ValueError(f"gain_setting must be 0, 1 or 2, got {gain_setting}")
    if not 500 <= transmit_frequency <= 1000:
        raise ValueError(f"transmit_frequency must be 500..1000 kHz, got {transmit_frequency}")
    if not (range_m > 0 and speed_of_sound > 0):
        raise ValueError("range_m and speed_of_sound must be > 0")
    sp = int(round(2.0 * range_m / (n_samples * speed_of_sound * TICK_S)))
    if not 80 <= sp <= 40000:
        raise ValueError(
            f"range {range_m} m with {n_samples} samples needs sample_period {sp} "
            "(the device allows 80..40000 ticks of 25 ns)"
        )
    sp_us = sp * TICK_S * 1e6
    tx = max(8000.0 * range_m / speed_of_sound, 2.5 * sp_us)
    tx = int(round(min(max(tx, 5.0), 500.0)))
    actual = n_samples * sp * TICK_S * speed_of_sound / 2.0
    return PingSettings(n_samples, sp, tx, transmit_frequency, gain_setting, actual)


@dataclass(frozen=True)
class PingReply:
    """How one ping ended: ``status`` ok (``data``: uint8 (n,) intensities), timeout, nack
    (``message``: the device's text) or bad (``message``: what was wrong)."""

    status: Literal["ok", "timeout", "nack", "bad"]
    data: np.ndarray | None = None
    message: str = ""


def _connect(dev: Ping360 | Ping1D, url: DeviceUrl) -> None:
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out):  # brping prints "Opening ..." on every attempt
            if url.kind == "udp":
                dev.connect_udp(url.host, url.port)
            else:
                dev.connect_serial(url.device, url.baud)
    except Exception as e:  # brping wraps every failure in a bare Exception
        raise DeviceError(f"cannot open {url}: {e}") from e
    finally:
        if out.getvalue().strip():
            log.debug("brping: %s", out.getvalue().strip())


class _Link(abc.ABC):
    """Shared open/close/request logic of the two devices."""

    device_type = 0
    name = "device"
    identify_name = "DEVICE_INFORMATION"

    def __init__(self, url: DeviceUrl) -> None:
        self.url = url
        self.dev: Ping360 | Ping1D | None = None
        self.counters: dict[str, int] = {"malformed": 0, "stale": 0, "bad": 0}
        self._parser_errors = 0

    @abc.abstractmethod
    def _new(self) -> Ping360 | Ping1D:
        """A fresh, unconnected brping device object."""

    def _identify(self, dev: Ping360 | Ping1D, timeout_s: float):  # noqa: ANN202
        """The device's reply carrying ``device_type`` (None on a timeout)."""
        return dev.request(definitions.COMMON_DEVICE_INFORMATION, timeout_s)

    @property
    def is_open(self) -> bool:
        return self.dev is not None

    def open(self, timeout_s: float) -> None:
        """Connect and check the device identifies itself (``identify_name``) with the right
        ``device_type`` within ``timeout_s`` wall seconds; DeviceError otherwise (the link
        stays closed)."""
        self.close()
        dev = self._new()
        _connect(dev, self.url)
        self.dev = dev
        self._parser_errors = 0
        try:
            msg = self._call(lambda: self._identify(dev, timeout_s))
        except DeviceError:
            self.close()
            raise
        if msg is None:
            self.close()
            raise DeviceError(f"{self.name} at {self.url}: no reply to {self.identify_name}")
        if int(msg.device_type) != self.device_type:
            self.close()
            raise DeviceError(
                f"{self.url}: device_type {int(msg.device_type)} is not a {self.name} "
                f"({self.device_type})"
            )

    def close(self) -> None:
        dev, self.dev = self.dev, None
        if dev is not None and dev.iodev is not None:
            with contextlib.suppress(OSError):  # closing a dead link
                dev.iodev.close()

    def _call(self, fn):  # noqa: ANN001, ANN202 - brping calls that may hit a dead link
        """``fn()``; an I/O error raises DeviceError, anything else brping might raise on
        bad bytes counts as malformed and gives None (never escapes)."""
        try:
            return fn()
        except OSError as e:
            raise DeviceError(f"{self.name} at {self.url}: {e}") from e
        except Exception:  # noqa: BLE001 - bad input must not kill the service
            self.counters["malformed"] += 1
            self._reset_parser()
            return None
        finally:
            self._count_parser_errors()

    def _reset_parser(self) -> None:
        if self.dev is not None:
            self.dev.parser.state = PingParser.WAIT_START
            self.dev._input_buffer.clear()

    def _count_parser_errors(self) -> None:
        if self.dev is not None:
            e = int(self.dev.parser.errors)
            self.counters["malformed"] += max(0, e - self._parser_errors)
            self._parser_errors = e

    def drain(self) -> None:
        """Discard whatever the device sent that nobody waited for (late replies)."""
        dev = self.dev
        if dev is None:
            return

        def run() -> None:
            for _ in range(64):
                if dev.read() is None and not dev._input_buffer:
                    return

        self._call(run)
        if dev.parser.state != PingParser.WAIT_START:
            # Half a message left over: garbage (a UDP datagram holds whole messages) or
            # the start of a late reply; either way it must not swallow the next reply.
            self.counters["malformed"] += 1
            self._reset_parser()


class Ping360Link(_Link):
    """A Ping360 driven ping by ping (see the module docstring)."""

    device_type = DEVICE_TYPE_PING360
    name = "Ping360"

    def _new(self) -> Ping360:
        return Ping360()

    def ping(self, angle: int, s: PingSettings, timeout_s: float) -> PingReply:
        """Transmit at head ``angle`` (gradians) with settings ``s``; wait up to
        ``timeout_s`` wall seconds for that angle's samples."""
        dev = self.dev
        if dev is None:
            raise DeviceError(f"{self.name} at {self.url} is not open")
        self.drain()
        args = (1, s.gain_setting, angle, s.transmit_duration, s.sample_period)
        args += (s.transmit_frequency, s.n_samples, 1, 0)
        self._call(lambda: dev.control_transducer(*args))
        wanted = [definitions.PING360_DEVICE_DATA, definitions.COMMON_NACK]
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return PingReply("timeout")
            msg = self._call(lambda left=left: dev.wait_message(wanted, left))
            if msg is None:
                return PingReply("timeout")
            if msg.message_id == definitions.COMMON_NACK:
                if int(msg.nacked_id) != definitions.PING360_TRANSDUCER:
                    continue
                text = bytes(msg.nack_message).decode("ascii", "replace").rstrip("\0")
                return PingReply("nack", message=text)
            if int(msg.angle) != angle:
                self.counters["stale"] += 1
                continue
            data = np.frombuffer(bytes(msg.data), np.uint8)
            if int(msg.number_of_samples) != s.n_samples or data.shape[0] != s.n_samples:
                self.counters["bad"] += 1
                return PingReply(
                    "bad",
                    message=f"{data.shape[0]} samples (number_of_samples "
                    f"{int(msg.number_of_samples)}), asked {s.n_samples}",
                )
            return PingReply("ok", data=data.copy())


class Ping1DLink(_Link):
    """A Ping1D echosounder: :meth:`distance` reads (distance m, confidence %)."""

    device_type = DEVICE_TYPE_PING1D
    name = "Ping1D"

    identify_name = "FIRMWARE_VERSION"

    def _new(self) -> Ping1D:
        return Ping1D(payload_dict=definitions.payload_dict_ping1d)

    def _identify(self, dev: Ping360 | Ping1D, timeout_s: float):  # noqa: ANN202
        assert isinstance(dev, Ping1D)
        return dev.legacyRequest(definitions.PING1D_FIRMWARE_VERSION, timeout_s)

    def distance(self, timeout_s: float) -> tuple[float, int] | None:
        """(distance m from the transducer, confidence 0..100), None on a timeout."""
        dev = self.dev
        if dev is None:
            raise DeviceError(f"{self.name} at {self.url} is not open")
        self.drain()
        msg = self._call(lambda: dev.legacyRequest(definitions.PING1D_DISTANCE_SIMPLE, timeout_s))
        if msg is None:
            return None
        d, c = float(msg.distance) / 1000.0, int(msg.confidence)
        if not math.isfinite(d) or d < 0:
            self.counters["bad"] += 1
            return None
        return d, int(np.clip(c, 0, 100))
