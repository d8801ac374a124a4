"""sd_notify over a real unix datagram socket, as systemd listens for it."""

import socket

from companion.service.systemd import Notifier


def test_ready_watchdog_stopping_reach_the_socket(tmp_path):
    path = str(tmp_path / "notify")
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    srv.bind(path)
    srv.settimeout(2.0)
    n = Notifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "2000000"})
    assert n.enabled and n.watchdog_period_s == 1.0  # half of WatchdogSec
    n.ready("flying")
    n.watchdog()
    n.stopping("landing")
    got = [srv.recv(256).decode() for _ in range(3)]
    assert got == ["READY=1\nSTATUS=flying", "WATCHDOG=1", "STOPPING=1\nSTATUS=landing"]


def test_outside_systemd_it_does_nothing():
    n = Notifier({})
    assert not n.enabled and n.watchdog_period_s is None
    n.ready()
    n.watchdog()
    assert n.sent == 0 and n.errors == 0
