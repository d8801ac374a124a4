"""Wire-protocol peers of the simulator for the HIL dry run (PX4 over MAVLink, ...)."""

from __future__ import annotations

import socket


def free_udp_ports(n: int) -> list[int]:
    """n distinct UDP ports free on loopback now (all bound at once, so never the same twice),
    for a dry run's endpoints."""
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()
