"""PX4 link benchmark: CPU per message of our adapter vs plain pymavlink, and the setpoint rate.

- decode: one datagram holding HIGHRES_IMU (or ATTITUDE_QUATERNION), as the simulator's PX4
  peer sends it, into an `ImuSample` (`AttitudeSample`) by `Px4Link.feed` (framing, CRC,
  unpack, frame conversion, clock mapping, message built), against pymavlink's
  `parse_buffer` alone (framing, CRC, unpack); each call timed on its own.
- encode: `Px4Link.send_setpoint` (checks, FRD->NED quaternion, SET_ATTITUDE_TARGET pack,
  sendto) against pymavlink encode + pack + sendto of the same message, both to the peer.
- setpoint rate: `send_setpoint` back to back for `--rate-s` seconds with the real-time peer
  (`sim.peers.realtime`, its own thread in this process, so it shares the GIL) reading them;
  what was sent and what the peer handled, per second.
Usage: ``python benchmarks/px4_link.py --json [--n 20000] [--rate-s 1.0]``.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import os
import socket
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks._common import emit, pct  # noqa: E402
from companion.adapters.px4.link import Px4Link, mavlink2  # noqa: E402
from companion.msgs import AttitudeSetpoint, Header  # noqa: E402
from sim.peers.realtime import run_px4_peer  # noqa: E402

HDR = Header(stamp_ns=0, recv_ns=0, seq=0, source="bench")


def _frames() -> dict[str, bytes]:
    m = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    imu = mavlink2.MAVLink_highres_imu_message(
        12_345_678, 0.1, -0.2, -9.81, 0.01, -0.02, 0.03, 0.21, 0.0, -0.42, 1013.25, 0.0, 0.0,
        25.0, 0x1E3F, 0)
    att = mavlink2.MAVLink_attitude_quaternion_message(
        12_345, 0.96, 0.01, 0.02, 0.27, 0.01, -0.02, 0.03, [0.0] * 4)
    return {"imu": bytes(imu.pack(m)), "att": bytes(att.pack(m))}


def _time_each(fn, n: int) -> list[float]:
    clock = time.perf_counter_ns
    for _ in range(min(2000, n)):  # warm up
        fn()
    out = []
    for _ in range(n):
        t = clock()
        fn()
        out.append((clock() - t) * 1e-3)
    return out


def bench_decode(n: int) -> dict:
    res = {}
    frames = _frames()
    link = Px4Link("udpout:127.0.0.1:9")  # never sends here: feed() only
    link.sync.offset_ns = 0  # as after TIMESYNC converged
    sink: list = []
    for name, data in frames.items():
        def ours(data=data):
            link.feed(data, 10**15, put=sink.append)
            if len(sink) > 1000:
                sink.clear()

        mav = mavlink2.MAVLink(None)
        mav.robust_parsing = True

        def plain(data=data, mav=mav):
            mav.parse_buffer(data)

        a, b = _time_each(ours, n), _time_each(plain, n)
        res[f"decode_{name}_ours_us_p50"] = pct(a, 50)
        res[f"decode_{name}_ours_us_p99"] = pct(a, 99)
        res[f"decode_{name}_pymavlink_us_p50"] = pct(b, 50)
        res[f"decode_{name}_pymavlink_us_p99"] = pct(b, 99)
    assert link.counters()["imu"] > 0 and link.counters()["attitude"] > 0
    link.close()
    return res


async def _encode_and_rate(n: int, rate_s: float) -> dict:
    res = {}
    link = Px4Link("udpin:127.0.0.1:0")
    sim = run_px4_peer(f"udpout:127.0.0.1:{link.local_address[1]}")
    task = asyncio.create_task(link.run(lambda m: None))
    try:
        await link.wait_connected(5.0)
        sp = AttitudeSetpoint(header=HDR, q_wb=(0.96, 0.01, 0.02, 0.27), thrust=0.5,
                              thrust_n=20.0)
        a = _time_each(lambda: link.send_setpoint(sp), n)
        # plain pymavlink, the same message to the same peer
        mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        dest = link._tx.remote

        def plain():
            msg = mavlink2.MAVLink_set_attitude_target_message(
                0, 1, 1, 7, (0.96, 0.01, 0.02, 0.27), 0.0, 0.0, 0.0, 0.5)
            sock.sendto(msg.pack(mav), dest)
            mav.seq = (mav.seq + 1) & 0xFF

        b = _time_each(plain, n)
        sock.close()
        res["encode_setpoint_ours_us_p50"] = pct(a, 50)
        res["encode_setpoint_ours_us_p99"] = pct(a, 99)
        res["encode_setpoint_pymavlink_us_p50"] = pct(b, 50)
        res["encode_setpoint_pymavlink_us_p99"] = pct(b, 99)
        await asyncio.sleep(0.5)  # let the peer drain the burst above

        # back to back for rate_s: what we can send, and what the peer keeps up with
        got0 = sim.peer.counts.get("SET_ATTITUDE_TARGET", 0)
        sent0 = link.counters()["setpoints_sent"]
        t0 = time.perf_counter()
        cpu0 = time.process_time()
        while time.perf_counter() - t0 < rate_s:
            for _ in range(100):
                link.send_setpoint(sp)
            await asyncio.sleep(0)  # the reader still runs
        wall = time.perf_counter() - t0
        cpu = time.process_time() - cpu0
        sent = link.counters()["setpoints_sent"] - sent0
        await asyncio.sleep(0.3)
        got = sim.peer.counts.get("SET_ATTITUDE_TARGET", 0) - got0
        res["setpoint_send_rate_hz"] = sent / wall
        res["setpoint_peer_handled_hz"] = got / wall
        res["setpoint_peer_handled_frac"] = got / sent if sent else 0.0
        res["setpoint_burst_process_cpu_frac"] = cpu / wall  # both threads of this process
        res["tx_dropped"] = link.counters()["tx_dropped"]
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        sim.stop()
        link.close()
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--n", type=int, default=20000, help="timed calls per measurement")
    ap.add_argument("--rate-s", type=float, default=1.0, help="s of back-to-back setpoints")
    a = ap.parse_args()
    res = {"n": a.n}
    res.update(bench_decode(a.n))
    res.update(asyncio.run(_encode_and_rate(a.n, a.rate_s)))
    emit(res, a.json)


if __name__ == "__main__":
    main()
