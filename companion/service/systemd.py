"""systemd's notify protocol (sd_notify), on a plain datagram socket: no library needed.

`READY=1` once the service is up, `WATCHDOG=1` from the tick task (so a stalled control loop,
not just a dead process, gets the unit restarted by WatchdogSec), `STOPPING=1` on shutdown,
`STATUS=...` for `systemctl status`. Outside systemd (no NOTIFY_SOCKET) every call is a no-op.
"""

from __future__ import annotations

import os
import socket


class Notifier:
    def __init__(self, env: dict[str, str] | None = None):
        env = os.environ if env is None else env
        addr = env.get("NOTIFY_SOCKET")
        self.sock: socket.socket | None = None
        self.addr: str | None = None
        if addr:
            if addr.startswith("@"):  # abstract namespace
                addr = "\0" + addr[1:]
            self.addr = addr
            self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
            # a full receive queue must cost a notification, never a blocked tick
            self.sock.setblocking(False)
        usec = env.get("WATCHDOG_USEC")
        # feed at half the period systemd allows, as sd_watchdog_enabled(3) advises
        self.watchdog_period_s = int(usec) / 2e6 if usec and usec.isdigit() else None
        self.sent = 0
        self.errors = 0

    @property
    def enabled(self) -> bool:
        return self.sock is not None

    def notify(self, *fields: str) -> None:
        if self.sock is None:
            return
        try:
            self.sock.sendto("\n".join(fields).encode(), self.addr)
            self.sent += 1
        except OSError:  # systemd gone or busy: never a reason to stop flying
            self.errors += 1

    def ready(self, status: str = "") -> None:
        self.notify("READY=1", *([f"STATUS={status}"] if status else []))

    def watchdog(self) -> None:
        self.notify("WATCHDOG=1")

    def stopping(self, status: str = "") -> None:
        self.notify("STOPPING=1", *([f"STATUS={status}"] if status else []))

    def status(self, text: str) -> None:
        self.notify(f"STATUS={text}")
