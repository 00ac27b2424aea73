"""MAVLink 2 message signing as ArduPilot does it, on pymavlink: the key file, the link's
MAVLink 2 encoder/decoder, and what a rejected packet was.

Source: the MAVLink 2 signing specification (mavlink.io/en/guide/message_signing.html) and
ArduPilot's implementation (libraries/GCS_MAVLink/GCS_Signing.cpp, the C library's
``mavlink_signature_check``):

- a packet carries a 13-byte signature block: link id (1 byte), a 48-bit timestamp in 10 µs
  units since 2015-01-01 00:00 UTC, and the first 6 bytes of
  SHA-256(secret key ‖ header ‖ payload ‖ CRC ‖ link id ‖ timestamp);
- the receiver drops a packet whose signature does not match, whose timestamp is not newer
  than the last one of its stream (link id, system id, component id), or which opens a new
  stream more than one minute behind the receiver's own timestamp (replay protection);
- with signing on, unsigned packets are dropped, except the message ids an
  ``allow_unsigned_callback`` admits (ArduPilot: RADIO_STATUS and RADIO, which SiK radios
  inject unsigned, :data:`ARDUPILOT_UNSIGNED_OK`).

pymavlink's ``check_signature`` records a stream's timestamp *before* comparing the
signature, so a forged packet with a far-future timestamp and a wrong signature would
make every genuine packet of that stream "old" (a denial of service); ArduPilot's C code
checks the signature first. :class:`SignedMAVLink` does as ArduPilot does: the timestamp
bookkeeping runs only for a matching signature, under the lock the link's senders hold
(so a received timestamp and an outgoing one never interleave).

The key file (:func:`load_signing_key`) holds the 32-byte secret key as 64 hex digits or
as base64 (44 characters), whitespace ignored, and must be readable by its owner only (no
group or other permission bit). MAVProxy's ``signing setup PASSPHRASE`` key is
SHA-256(passphrase): ``printf %s PASSPHRASE | sha256sum | cut -c1-64 > key`` writes it.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import hmac
import stat
import string
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

from pymavlink.dialects.v20 import ardupilotmega as mav2

from common.config import ConfigError

KEY_BYTES = 32
SIGNING_EPOCH_UNIX = 1420070400  # 2015-01-01 00:00:00 UTC, the signing timestamp's zero
ARDUPILOT_UNSIGNED_OK = frozenset({mav2.MAVLINK_MSG_ID_RADIO_STATUS, mav2.MAVLINK_MSG_ID_RADIO})
SIGNATURE_REASON = "Invalid signature"  # pymavlink's BAD_DATA reason for a signing rejection

SignatureFailure = Literal["unsigned", "bad_signature"]
UnsignedPolicy = Callable[[Any, int], bool]


def parse_signing_key(text: str) -> bytes:
    """The 32-byte key of ``text``: 64 hex digits or base64, whitespace ignored.

    Raises ValueError naming the problem (wrong length or encoding, all zeros: the value
    MAVLink's SETUP_SIGNING uses to switch signing off)."""
    s = "".join(text.split())
    if len(s) == 2 * KEY_BYTES and all(c in string.hexdigits for c in s):
        key = bytes.fromhex(s)
    else:
        try:
            key = base64.b64decode(s, validate=True)
        except (binascii.Error, ValueError):
            key = b""
        if len(key) != KEY_BYTES:
            raise ValueError(
                f"expected a {KEY_BYTES}-byte key as {2 * KEY_BYTES} hex digits or base64 "
                f"({len(base64.b64encode(bytes(KEY_BYTES)))} characters), got {len(s)} characters"
            )
    if not any(key):
        raise ValueError("the key is all zeros (MAVLink's 'signing off'); generate a random one")
    return key


def load_signing_key(path: str | Path, what: str = "signing_key_file") -> bytes:
    """Read and check a key file; :class:`common.config.ConfigError` (naming ``what`` and
    the path) when it is missing, not a regular file, has any group/other permission bit
    (e.g. world-readable) or does not hold a key (:func:`parse_signing_key`)."""
    p = Path(path).expanduser()
    try:
        st = p.stat()
    except OSError as e:
        raise ConfigError(f"{what} {p}: {e.strerror or e}") from e
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError(f"{what} {p}: not a regular file")
    mode = stat.S_IMODE(st.st_mode)
    if mode & 0o077:
        who = (
            "world-readable"
            if mode & 0o004
            else "group-readable"
            if mode & 0o040
            else "writable or executable by group/others"
        )
        raise ConfigError(
            f"{what} {p}: mode {mode:04o} is {who}; a signing key must be readable by its "
            f"owner only (chmod 600 {p})"
        )
    try:
        text = p.read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"{what} {p}: cannot read the key: {e}") from e
    try:
        return parse_signing_key(text)
    except ValueError as e:
        raise ConfigError(f"{what} {p}: {e}") from e


def signing_timestamp(unix_s: float | None = None) -> int:
    """The signing timestamp (10 µs units since 2015-01-01 UTC) of ``unix_s`` (default now)."""
    t = time.time() if unix_s is None else unix_s
    return int(max(0.0, t - SIGNING_EPOCH_UNIX) * 100_000)


class SignedMAVLink(mav2.MAVLink):
    """pymavlink's MAVLink 2 codec with ArduPilot's order of signature checks (module doc).

    ``lock``: held while a received timestamp is recorded; the link's senders hold it too
    (pymavlink advances the outgoing timestamp on every signed send)."""

    def __init__(
        self,
        file: Any,
        srcSystem: int,
        srcComponent: int,
        lock: threading.Lock | None = None,
    ) -> None:
        super().__init__(file, srcSystem=srcSystem, srcComponent=srcComponent)
        self.signing_lock = lock or threading.Lock()

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        key = self.signing.secret_key
        assert key is not None
        digest = hashlib.sha256(bytes(key) + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
            return False  # a wrong signature never touches the stream timestamps
        with self.signing_lock:
            return super().check_signature(msgbuf, srcSystem, srcComponent)


def attach_mavlink2(
    conn: Any,
    system: int,
    component: int,
    key: bytes | None = None,
    unsigned_ok: UnsignedPolicy | None = None,
    lock: threading.Lock | None = None,
) -> SignedMAVLink:
    """Give the pymavlink connection ``conn`` a MAVLink 2 codec as (``system``, ``component``)
    whatever pymavlink's global dialect is: robust parsing (bad bytes → BAD_DATA), no protocol
    auto-switching. With ``key``: every outgoing packet signed (link id 0, timestamp from the
    wall clock), incoming ones checked; unsigned ones are dropped unless
    ``unsigned_ok(mav, msg_id)`` (default: none)."""
    mav = SignedMAVLink(conn, system, component, lock)
    mav.robust_parsing = True
    conn.mav = mav
    conn.WIRE_PROTOCOL_VERSION = "2.0"
    conn.first_byte = False
    if key is not None:
        conn.setup_signing(
            key,
            sign_outgoing=True,
            allow_unsigned_callback=unsigned_ok or _never,
            initial_timestamp=signing_timestamp(),
            link_id=0,
        )
    return mav


def signature_failure(msg: Any) -> SignatureFailure | None:
    """What a BAD_DATA from a signing link was: "unsigned" (no signature block, or MAVLink 1),
    "bad_signature" (a signature that did not check: wrong key, replayed or stale timestamp),
    None for any other bad data."""
    if msg.get_type() != "BAD_DATA" or getattr(msg, "reason", "") != SIGNATURE_REASON:
        return None
    data = bytes(msg.data)
    v2 = len(data) > 2 and data[0] == mav2.PROTOCOL_MARKER_V2
    signed = v2 and bool(data[2] & mav2.MAVLINK_IFLAG_SIGNED)
    return "bad_signature" if signed else "unsigned"


def _never(mav: Any, msg_id: int) -> bool:  # noqa: ARG001 - pymavlink's callback signature
    """The bridge's unsigned policy: nothing is accepted unsigned."""
    return False
