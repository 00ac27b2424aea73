"""systemd's service notification protocol (``sd_notify(3)``) with the stdlib only.

A unit with ``Type=notify`` (``asv systemd install``, ``common.systemd``) gets
``NOTIFY_SOCKET`` in its environment: the path of an ``AF_UNIX``/``SOCK_DGRAM`` socket, or
``@name`` for one in the abstract namespace. The service runtime (``common.service``)
sends ``READY=1`` once a service has started, ``WATCHDOG=1`` (with ``STATUS=`` its health)
with every heartbeat, so ``WatchdogSec=`` kills and restarts a service whose heartbeat
stopped, and ``STOPPING=1`` when it stops.

Without ``NOTIFY_SOCKET`` every call does nothing. A missing, refused or full socket is
logged once and otherwise ignored: notification never raises and never blocks (the socket
is non-blocking).
"""

from __future__ import annotations

import logging
import os
import socket
import threading

ENV_SOCKET = "NOTIFY_SOCKET"

log = logging.getLogger("asv.sdnotify")


def socket_address(value: str) -> str | bytes | None:
    """The ``sendto`` address of a ``NOTIFY_SOCKET`` value: a filesystem path as given,
    ``@name`` as the abstract ``\\0name``; None for anything else (empty, relative, or a
    ``vsock:`` address, which this implementation does not speak)."""
    if value.startswith("@") and len(value) > 1:
        return b"\0" + value[1:].encode()
    if value.startswith("/"):
        return value
    return None


class Notifier:
    """Sends ``sd_notify`` datagrams to ``address`` (default ``$NOTIFY_SOCKET`` read now).

    Thread-safe; :meth:`notify` returns whether the datagram was sent."""

    def __init__(self, address: str | None = None) -> None:
        self.address = os.environ.get(ENV_SOCKET, "") if address is None else address
        self._target = socket_address(self.address) if self.address else None
        self._sock: socket.socket | None = None
        self._lock = threading.Lock()
        self._warned = False
        if self.address and self._target is None:
            self._warn(f"unsupported {ENV_SOCKET}={self.address!r}; not notifying systemd")

    @property
    def enabled(self) -> bool:
        """True when there is a socket to notify."""
        return self._target is not None

    def _warn(self, text: str) -> None:
        if not self._warned:
            self._warned = True
            log.warning("%s", text)

    def notify(self, *fields: str) -> bool:
        """Send ``fields`` (``"READY=1"``, ``"STATUS=..."``) as one datagram, one per line;
        False (logged once) when it could not be sent, or when notification is off."""
        if self._target is None:
            return False
        data = "\n".join(f.replace("\n", " ") for f in fields).encode()
        with self._lock:
            try:
                if self._sock is None:
                    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                    s.setblocking(False)
                    self._sock = s
                self._sock.sendto(data, self._target)
                return True
            except OSError as e:
                self._warn(f"cannot notify systemd on {self.address}: {e} (not retried loudly)")
                return False

    def ready(self, status: str = "") -> bool:
        """``READY=1`` (and ``STATUS=``): the service has started."""
        return self.notify("READY=1", *([f"STATUS={status}"] if status else []))

    def watchdog(self, status: str = "") -> bool:
        """``WATCHDOG=1`` (and ``STATUS=``): the heartbeat ran."""
        return self.notify("WATCHDOG=1", *([f"STATUS={status}"] if status else []))

    def stopping(self) -> bool:
        """``STOPPING=1``: the service is stopping."""
        return self.notify("STOPPING=1")

    def close(self) -> None:
        with self._lock:
            if self._sock is not None:
                self._sock.close()
                self._sock = None
