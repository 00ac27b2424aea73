"""The autopilot link: the pymavlink connection as the companion computer, and its
supervision by :class:`common.device_link.DeviceLink`.

Source: DESIGN "Device interfaces" and the MAVLink microservices the bridge uses
(mavlink.io: HEARTBEAT as the connection's liveness signal, RC_CHANNELS_OVERRIDE,
COMMAND_LONG, SET_MODE), with pymavlink's ``mavutil`` connection strings.

:class:`MavLink` is the only I/O of the bridge: MAVLink 2 forced, system 255 (the GCS id
ArduPilot accepts RC overrides from) / component 191. :func:`autopilot_link` is the link's
state machine: no autopilot HEARTBEAT for ``link_timeout_s`` → lost, a reopen due every
``link_timeout_s`` while it stays lost; :data:`LINK_STATES` names its states as
``vehicle/status`` and the failsafe do ("waiting" before the first heartbeat, "ok",
"lost").

UDP (:func:`udp_ends`, :class:`PeerUdp`): pymavlink's ``udpout`` socket is never bound,
so the kernel gives it a port on every address (0.0.0.0) and it takes datagrams from
anyone. Here a ``udpout`` socket is bound before its first send to ``bind`` (default: the
local address the kernel routes the autopilot's address through, 127.0.0.1 for a
loopback autopilot; port 0 = any), and a UDP link keeps only the datagrams whose source
is the ``peer`` (default for ``udpout``: the URL's HOST:PORT, where the autopilot answers
from; ``udpin`` has none unless configured); any other datagram is dropped whole before
parsing and reported to ``on_foreign(address)``. Names are resolved at each open (IPv4).
With a signing key every packet is signed and checked (:mod:`services.vehicle.signing`;
the signing state, timestamps and replay windows included, survives reopens).
"""

from __future__ import annotations

import errno
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav2

from common.device_link import DeviceLink
from common.device_link import LinkState as DeviceState
from services.vehicle.signing import attach_mavlink2, signing_timestamp
from services.vehicle.telemetry import UINT16_MAX

GCS_SYSID, COMPANION_COMPID = 255, 191  # SYSID_MYGCS; MAV_COMP_ID_ONBOARD_COMPUTER

LinkState = Literal["waiting", "ok", "lost"]
LINK_STATES: dict[DeviceState, LinkState] = {"connecting": "waiting", "up": "ok", "lost": "lost"}
Address = tuple[str, int]
_WOULD_BLOCK = (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED)


def autopilot_link(link_timeout_s: float) -> DeviceLink:
    """The autopilot link's state machine: lost after ``link_timeout_s`` (s) without a
    HEARTBEAT (reported as successes), reopened every ``link_timeout_s`` while lost."""
    return DeviceLink(
        "autopilot link",
        lost_after=1,
        retry_interval_s=link_timeout_s,
        silence_timeout_s=link_timeout_s,
        silence_reason=f"no HEARTBEAT for {link_timeout_s:g} s",
    )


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


def parse_address(text: str, what: str, default_port: int | None = None) -> Address:
    """``HOST:PORT`` (or ``HOST`` when ``default_port`` is given) of a config value; the
    ValueError names ``what``."""
    host, sep, port = text.strip().rpartition(":")
    if not sep:
        host, port = text.strip(), ""
    if not port and default_port is not None:
        port = str(default_port)
    if not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        form = "HOST or HOST:PORT" if default_port is not None else "HOST:PORT"
        raise ValueError(f"{what}: expected {form}, got {text!r}")
    return host, int(port)


@dataclass(frozen=True)
class UdpEnds:
    """Where a UDP link's socket is and whom it hears (names unresolved).

    listen: ``udpin``/``udp`` (the socket is bound to ``address`` and answers whoever it
    accepted packets from) or ``udpout`` (packets go to ``address``). bind: the ``udpout``
    socket's local address (None: derived at open). peer: the only source accepted (None:
    any)."""

    listen: bool
    address: Address
    bind: Address | None
    peer: Address | None


def udp_ends(url: str, bind: str = "", peer: str = "") -> UdpEnds | None:
    """The UDP ends of a bridge URL with the ``bind`` / ``peer`` config values; None for
    TCP and serial (which must leave both empty). ValueError naming the key otherwise."""
    device, _ = parse_url(url)
    scheme, sep, rest = device.partition(":")
    if not sep or scheme not in ("udpout", "udpin", "udp"):
        for key, value in (("bind", bind), ("peer", peer)):
            if value:
                raise ValueError(f"{key}: only for UDP URLs (a TCP or serial link has one peer)")
        return None
    address = parse_address(rest, "url")
    listen = scheme != "udpout"
    if bind and listen:
        raise ValueError(f"bind: only for udpout ({scheme} binds the URL's address)")
    return UdpEnds(
        listen=listen,
        address=address,
        bind=parse_address(bind, "bind", default_port=0) if bind else None,
        peer=parse_address(peer, "peer") if peer else (None if listen else address),
    )


def _fmt(addr: Address) -> str:
    return f"{addr[0]}:{addr[1]}"


def _resolve(host: str) -> str:
    """The IPv4 address of ``host`` (OSError when it does not resolve)."""
    return socket.gethostbyname(host)


def route_source(host: str, port: int) -> str:
    """The local IPv4 address the kernel sends to ``host``:``port`` from (no packet sent)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.connect((host, port))
        return str(s.getsockname()[0])


class PeerUdp(mavutil.mavudp):
    """pymavlink's UDP link, bound where :class:`UdpEnds` says, deaf to all but the peer.

    ``bind`` / ``peer``: resolved addresses (``peer`` None: any source). A datagram from
    another source is dropped whole (never parsed, never answered: ``udpin`` only adds
    accepted sources to the addresses it sends to) and passed to ``on_foreign``."""

    def __init__(
        self,
        ends: UdpEnds,
        bind: Address | None,
        peer: Address | None,
        on_foreign: Callable[[Address], None],
        source_system: int,
        source_component: int,
    ) -> None:
        host, port = ends.address
        super().__init__(
            f"{host}:{port}",
            input=ends.listen,
            source_system=source_system,
            source_component=source_component,
        )
        try:
            if bind is not None:
                self.port.bind(bind)
        except OSError:
            self.port.close()
            raise
        self.peer = peer
        self.on_foreign = on_foreign

    def recv(self, n: int | None = None) -> bytes:  # noqa: ARG002 - mavfile's signature
        try:
            data, addr = self.port.recvfrom(mavutil.UDP_MAX_PACKET_LEN)
        except OSError as e:
            if e.errno in _WOULD_BLOCK:
                return b""
            raise
        src = (str(addr[0]), int(addr[1]))
        if self.peer is not None and src != self.peer:
            self.on_foreign(src)
            return b""
        if self.udp_server:
            self.clients.add(addr)
            self.clients_last_alive[addr] = time.time()
        return data


class MavLink:
    """One MAVLink 2 connection as the companion (sysid 255, compid 191).

    ``bind`` / ``peer``: the UDP ends (module doc, :func:`udp_ends`; ValueError when they
    do not fit the URL); ``signing_key``: 32 bytes → every packet signed, unsigned and
    wrongly signed ones rejected (as BAD_DATA, :func:`services.vehicle.signing.
    signature_failure`); ``on_foreign(address)``: a UDP datagram from a source other than
    the peer was dropped (called on the reader thread).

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
        bind: str = "",
        peer: str = "",
        signing_key: bytes | None = None,
        on_foreign: Callable[[Address], None] | None = None,
    ) -> None:
        self.url = url
        self.device, self.baud = parse_url(url, baud)
        self.udp = udp_ends(url, bind, peer)
        self.source_system, self.source_component = source_system, source_component
        self.target_system, self.target_component = target_system, target_component
        self.signing_key = signing_key
        self.on_foreign = on_foreign or (lambda addr: None)
        self._lock = threading.Lock()
        self._signing: Any = None  # pymavlink MAVLinkSigning, kept across reopens
        self.conn: Any = None
        self.opens = 0

    @property
    def signing(self) -> bool:
        """True when packets are signed and checked."""
        return self.signing_key is not None

    # -- lifecycle -------------------------------------------------------------
    def open(self) -> None:
        """Open the connection (raises OSError/ValueError when it cannot: a name that does
        not resolve, an address not on this host, no route to the autopilot)."""
        conn = self._connect()
        try:
            mav = attach_mavlink2(
                conn, self.source_system, self.source_component, self.signing_key, lock=self._lock
            )
        except Exception:
            conn.close()
            raise
        if self.signing:
            if self._signing is None:
                self._signing = mav.signing
            else:  # replay windows and our timestamp survive the reopen; never behind the clock
                self._signing.timestamp = max(self._signing.timestamp, signing_timestamp())
                mav.signing = self._signing
        with self._lock:
            self.conn = conn
        self.opens += 1

    def _connect(self) -> Any:
        ends = self.udp
        if ends is None:
            return mavutil.mavlink_connection(
                self.device,
                baud=self.baud,
                source_system=self.source_system,
                source_component=self.source_component,
                retries=0,  # tcp: one attempt; the node retries on its own schedule
                autoreconnect=False,
            )
        host, port = ends.address
        peer = None if ends.peer is None else (_resolve(ends.peer[0]), ends.peer[1])
        bind = None
        if not ends.listen:
            bind = ends.bind or (route_source(_resolve(host), port), 0)
            bind = (_resolve(bind[0]), bind[1])
        return PeerUdp(ends, bind, peer, self.on_foreign, self.source_system, self.source_component)

    @property
    def local_address(self) -> Address | None:
        """The UDP socket's own address while open (None for TCP/serial or closed)."""
        conn = self.conn
        if not isinstance(conn, PeerUdp):
            return None
        host, port = conn.port.getsockname()[:2]
        return str(host), int(port)

    def describe(self) -> str:
        """One line for the log: the socket, whom it hears, signing."""
        conn = self.conn
        sign = "signed" if self.signing else "unsigned"
        if not isinstance(conn, PeerUdp) or self.udp is None:
            return f"{self.device} ({sign})"
        heard = "any address" if conn.peer is None else f"{_fmt(conn.peer)} only"
        direction = "listening" if self.udp.listen else f"to {_fmt(self.udp.address)}"
        local = _fmt(self.local_address or ("?", 0))
        return f"udp {local} {direction}, packets from {heard} ({sign})"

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
