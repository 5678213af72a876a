"""systemd's service notifications: the datagrams, and the watchdog interval it passes.

One datagram per message to ``$NOTIFY_SOCKET`` (an abstract socket when the
name starts with ``@``). The protocol is a few lines; a dependency
(``sdnotify``, ``systemd-python`` with its C build) would not earn its place.
What is sent when is :class:`rigd.service.supervisor.Supervisor`'s.
"""

from __future__ import annotations

import os
import socket


def watchdog_ns_from_env() -> int | None:
    """``WatchdogSec=``, as systemd passes it (``WATCHDOG_USEC``, for our pid)."""
    usec = os.environ.get("WATCHDOG_USEC", "")
    pid = os.environ.get("WATCHDOG_PID", "")
    if not usec.isdigit() or int(usec) == 0 or (pid and pid != str(os.getpid())):
        return None
    return int(usec) * 1000


class SdNotify:
    """Datagrams to the service manager; never raises, never blocks."""

    def __init__(self, address: str) -> None:
        self.address = "\0" + address[1:] if address.startswith("@") else address
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
        self._sock.setblocking(False)

    @classmethod
    def from_env(cls) -> SdNotify | None:
        address = os.environ.get("NOTIFY_SOCKET", "")
        return cls(address) if address else None

    def send(self, message: str) -> bool:
        try:
            self._sock.sendto(message.encode(), self.address)
        except OSError:  # the manager is gone or its queue is full: not the loop's problem
            return False
        return True

    def close(self) -> None:
        self._sock.close()
