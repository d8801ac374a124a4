"""Start-up checks that warn with the fix: adapter latency timer, Dynamixel Return Delay Time."""

import os
from dataclasses import dataclass

from .bus import Bus

SYSFS_USB_SERIAL = "/sys/bus/usb-serial/devices"


@dataclass(frozen=True)
class Finding:
    what: str
    fix: str

    def __str__(self) -> str:
        return f"{self.what}\n  fix: {self.fix}"


def latency_timer_ms(port_path: str, sysfs: str = SYSFS_USB_SERIAL) -> int | None:
    """FTDI latency timer of the tty behind ``port_path`` (symlinks such as /dev/serial/by-id
    are followed); None when the device has none (CDC-ACM, CH340, a pty)."""
    tty = os.path.basename(os.path.realpath(port_path))
    try:
        with open(os.path.join(sysfs, tty, "latency_timer")) as f:
            return int(f.read().strip())
    except (OSError, ValueError):
        return None


def check_latency(port_path: str, sysfs: str = SYSFS_USB_SERIAL) -> list[Finding]:
    ms = latency_timer_ms(port_path, sysfs)
    if ms is None or ms <= 1:
        return []
    tty = os.path.basename(os.path.realpath(port_path))
    return [Finding(
        f"{port_path}: FTDI latency timer is {ms} ms, every bus transaction waits for it "
        f"(~{1000 // ms} Hz ceiling)",
        f"echo 1 | sudo tee {sysfs}/{tty}/latency_timer, and install "
        "systemd/99-chat-pm-servo.rules so it stays 1 ms after replug",
    )]


def check_return_delay(bus: Bus) -> list[Finding]:
    """Dynamixel factory Return Delay Time is 250 (500 us per servo per cycle)."""
    if bus.table.protocol != "dxl":
        return []
    reg = bus.table["return_delay_time"]
    out = []
    for dev_id in bus.ids:
        st = bus.read(dev_id, reg.addr, reg.size)
        if st is not None and st.params and st.params[0] != 0:
            us = st.params[0] * reg.scale * 1e6
            out.append(Finding(
                f"servo {dev_id}: Return Delay Time {st.params[0]} ({us:.0f} us per reply)",
                f"servo-driver --port {bus.port.path} --model {bus.table.model} "
                f"write {dev_id} return_delay_time 0   (torque off first)",
            ))
    return out


def startup_findings(bus: Bus) -> list[Finding]:
    return check_latency(bus.port.path) + check_return_delay(bus)
