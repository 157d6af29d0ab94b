"""sd_notify(3) by hand: one datagram per message to $NOTIFY_SOCKET (no libsystemd)."""

from __future__ import annotations

import logging
import os
import socket

log = logging.getLogger(__name__)


class Notifier:
    """Sends `READY=1`, `STATUS=...`, `WATCHDOG=1`, `STOPPING=1` to systemd.

    `address` defaults to $NOTIFY_SOCKET; a leading '@' is Linux's abstract namespace. With no
    address every call is a no-op, so the daemon runs the same outside systemd.
    """

    def __init__(self, address: str | None = None) -> None:
        self.address = address if address is not None else os.environ.get("NOTIFY_SOCKET")
        self.sent = 0
        self.errors = 0
        self._sock: socket.socket | None = None
        if self.address:
            addr = self.address
            self._target = "\0" + addr[1:] if addr.startswith("@") else addr
            # non-blocking: the loop thread sends these, and a reader that stops reading
            # (a full queue) must cost a dropped message, never a stalled loop
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC
                                       | socket.SOCK_NONBLOCK)

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    def notify(self, text: str) -> bool:
        if self._sock is None:
            return False
        try:
            self._sock.sendto(text.encode(), self._target)
        except OSError as err:
            self.errors += 1
            if self.errors in (1, 100):
                log.warning("sd_notify to %s failed: %s", self.address, err)
            return False
        self.sent += 1
        return True

    def ready(self, status: str = "") -> bool:
        return self.notify("READY=1" + (f"\nSTATUS={status}" if status else ""))

    def status(self, status: str) -> bool:
        return self.notify(f"STATUS={status}")

    def watchdog(self) -> bool:
        return self.notify("WATCHDOG=1")

    def stopping(self, status: str = "") -> bool:
        return self.notify("STOPPING=1" + (f"\nSTATUS={status}" if status else ""))

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


def watchdog_interval_s() -> float | None:
    """Half of systemd's $WATCHDOG_USEC when it is meant for this process, else None."""
    usec = os.environ.get("WATCHDOG_USEC")
    pid = os.environ.get("WATCHDOG_PID")
    if not usec or (pid and pid.isdigit() and int(pid) != os.getpid()):
        return None
    try:
        value = int(usec)
    except ValueError:
        return None
    return value / 2e6 if value > 0 else None
