"""Wire-protocol peers of the simulator for the HIL dry run (PX4 over MAVLink, ...)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path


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


def start_serve(tmp_path: Path, scenario: str, seed: int, mission: str | None,
                duration_s: float, *extra: str, name: str = "") -> tuple[subprocess.Popen,
                                                                       list[str], Path]:
    """`sim serve` in a subprocess for a HIL dry run, waited for until its peers are up (its
    servo pty exists). `mission`: a `mission=[...]` override for both sides, or None for the
    scenario's own; the companion takes the scenario's companion section (surfaces, ...) over
    configs/hil.yaml, as the lockstep run does over configs/companion.yaml. `name` tells the
    files of several serves in one directory apart. Returns (the process, the `companion run`
    command pointed at its endpoints, the path its truth is saved to)."""
    px4, cmd, data = free_udp_ports(3)
    suffix = f"-{name}" if name else ""
    link, truth = str(tmp_path / f"servo{suffix}"), tmp_path / f"truth{suffix}.npz"
    sets = ["--set", mission] if mission is not None else []
    sim = subprocess.Popen(
        [sys.executable, "-m", "sim", "serve", "--scenario", scenario, "--seed", str(seed),
         *sets, "--px4-url", f"udpout:127.0.0.1:{px4}",
         "--natnet-command-port", str(cmd), "--natnet-data-port", str(data),
         "--servo-link", link, "--duration", str(duration_s), "--truth", str(truth), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 30
    while not os.path.exists(link):
        assert sim.poll() is None, sim.stdout.read()
        assert time.monotonic() < deadline, "sim serve did not come up"
        time.sleep(0.1)
    run = [sys.executable, "-m", "companion.cli", "run", "--config", "configs/hil.yaml",
           "--scenario", scenario, *sets, "--set", f"live.px4.url=udpin:127.0.0.1:{px4}",
           "--set", f"live.mocap.command_port={cmd}", "--set", f"live.mocap.data_port={data}",
           "--set", f"live.servo.port={link}", "--set", "live.land_wait_s=0.5"]
    return sim, run, truth
