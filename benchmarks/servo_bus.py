"""Servo-bus benchmark: our driver vs the vendor SDKs doing the same cycle on the same emulator.

One cycle = SYNC_WRITE of 4 goals + SYNC_READ of position and velocity of 4 servos, at 1 Mbps
with Return Delay Time 0 and a modelled wire (``servo_driver.emulator`` in its own process, so
its CPU is not counted). Cycles run back to back; CPU is this process's CPU time over wall time.
Usage: ``python benchmarks/servo_bus.py --json [--cycles N]``.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from servo_driver.bus import Bus  # noqa: E402
from servo_driver.protocol.tables import MODELS  # noqa: E402
from servo_driver.transport import LinkTiming, SerialPort  # noqa: E402

IDS = (1, 2, 3, 4)
BAUD = 1_000_000
MODEL = {"sts": "STS3215", "dxl": "XL330-M288"}


def start_emulator(protocol: str) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "servo_driver.emulator", "--model", MODEL[protocol],
         "--baud", str(BAUD), "--return-delay-us", "0", "--ids", ",".join(map(str, IDS))],
        stdout=subprocess.PIPE, text=True,
        cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
    )
    line = proc.stdout.readline().split()
    if not line or line[0] != "READY":
        proc.kill()
        raise RuntimeError("emulator did not start")
    return proc, line[1]


def measure(cycle, n: int) -> dict:
    for _ in range(50):  # warm up
        cycle(0)
    lat, ok = [], 0
    wall0, cpu0 = time.perf_counter(), time.process_time()
    for k in range(n):
        t = time.perf_counter_ns()
        ok += cycle(k)
        lat.append(time.perf_counter_ns() - t)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    lat.sort()
    return {
        "rate_hz": n / wall,
        "cpu_core_frac": cpu / wall,
        "cpu_us_per_cycle": cpu / n * 1e6,
        "p50_ms": statistics.median(lat) / 1e6,
        "p99_ms": lat[int(0.99 * (n - 1))] / 1e6,
        "complete_frac": ok / n,
    }


def ours(path: str, protocol: str, n: int) -> dict:
    table = MODELS[MODEL[protocol]]
    bus = Bus(SerialPort(path, BAUD), table, IDS, timing=LinkTiming(BAUD, adapter_latency_s=1e-3))

    def cycle(k):
        r = bus.cycle({i: 2048 + (k % 64) for i in IDS})
        return len(r.fresh) == len(IDS)

    try:
        return measure(cycle, n)
    finally:
        bus.port.close()


def sdk_feetech(path: str, n: int) -> dict:
    import scservo_sdk as scs

    port = scs.PortHandler(path)
    port.openPort()
    port.setBaudRate(BAUD)
    ph = scs.PacketHandler(0)
    gw, gr = scs.GroupSyncWrite(port, ph, 42, 2), scs.GroupSyncRead(port, ph, 56, 4)
    for i in IDS:
        gw.addParam(i, [0, 8])
        gr.addParam(i)

    def cycle(k):
        goal = 2048 + (k % 64)
        for i in IDS:
            gw.changeParam(i, [goal & 0xFF, goal >> 8])
        gw.txPacket()
        if gr.txRxPacket() != scs.COMM_SUCCESS:
            return False
        for i in IDS:
            gr.getData(i, 56, 2), gr.getData(i, 58, 2)
        return True

    try:
        return measure(cycle, n)
    finally:
        port.closePort()


def sdk_dynamixel(path: str, n: int) -> dict:
    import dynamixel_sdk as dx

    port = dx.PortHandler(path)
    port.openPort()
    port.setBaudRate(BAUD)
    ph = dx.PacketHandler(2.0)
    gw, gr = dx.GroupSyncWrite(port, ph, 116, 4), dx.GroupSyncRead(port, ph, 128, 8)
    for i in IDS:
        gw.addParam(i, [0, 8, 0, 0])
        gr.addParam(i)

    def cycle(k):
        goal = 2048 + (k % 64)
        for i in IDS:
            gw.changeParam(i, list(goal.to_bytes(4, "little")))
        gw.txPacket()
        if gr.txRxPacket() != dx.COMM_SUCCESS:
            return False
        for i in IDS:
            gr.getData(i, 132, 4), gr.getData(i, 128, 4)
        return True

    try:
        return measure(cycle, n)
    finally:
        port.closePort()


def run(n: int) -> dict:
    out: dict = {"cycles": n, "servos": len(IDS), "baud": BAUD}
    for protocol, sdk_name, sdk in (("sts", "feetech", sdk_feetech), ("dxl", "dynamixel",
                                                                      sdk_dynamixel)):
        proc, path = start_emulator(protocol)
        try:
            mine, theirs = ours(path, protocol, n), sdk(path, n)
        finally:
            proc.terminate()
            proc.wait(timeout=10)
        for key, value in mine.items():
            out[f"{protocol}_{key}"] = round(value, 4)
        for key, value in theirs.items():
            out[f"sdk_{sdk_name}_{key}"] = round(value, 4)
        out[f"{protocol}_rate_ratio_vs_sdk"] = round(mine["rate_hz"] / theirs["rate_hz"], 3)
        out[f"{protocol}_cpu_ratio_sdk_over_ours"] = round(
            theirs["cpu_core_frac"] / max(mine["cpu_core_frac"], 1e-9), 2)
    out["load_avg_1min"] = round(os.getloadavg()[0], 2)  # the numbers depend on a quiet host
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--cycles", type=int, default=3000)
    a = ap.parse_args(argv)
    result = run(a.cycles)
    if a.json:
        print(json.dumps(result, sort_keys=True))
    else:
        for k, v in sorted(result.items()):
            print(f"{k:40s} {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
