"""The HIL loop on loopback: latency from a mocap packet's arrival to the setpoint on the wire,
the setpoint stream's jitter, and the service's CPU at the 250 Hz tick.

    python benchmarks/live_io.py [--json] [--seconds 20]

`sim serve` runs as its own process (real-time plant behind the PX4 peer, the NatNet server and
the servo pty); the real service (`companion.service.runtime.Service`, the same object
`companion run` builds) runs in this process with its live adapters and flies a hover. Latency
is measured inside the service: socket arrival of the newest pose a tick consumed (its
`recv_ns`) to the return of the `sendto` of that tick's SET_ATTITUDE_TARGET. Peer in the same
run: the pipeline step's own compute time, i.e. how much of the latency is the core and how
much the scheduling (with `--set live.tick.trigger=timer`, the fixed grid: up to one tick
period, 4 ms, of waiting; with the default mocap trigger the pose starts the tick).
Jitter: the setpoint intervals' deviation from their median (the tick period on the timer,
the mocap's period with the mocap trigger). CPU: this process's user+system
time over the flight (the MCAP log process is separate and not included; the servo bus and
the log feeder threads are); `cpu_loop_thread_frac` is the event loop's thread alone.
Goals: mocap_to_setpoint_p99_ms < 3, cpu_core_frac < 0.3.
"""

from __future__ import annotations

import argparse
import asyncio
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
from _common import emit, pct  # noqa: E402

from companion.config.params import CompanionConfig  # noqa: E402
from companion.config.schema import apply_override, load, read_yaml  # noqa: E402
from companion.modes import manager as modes  # noqa: E402
from companion.service.runtime import Service  # noqa: E402
from sim.peers import free_udp_ports  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


async def fly(cfg: CompanionConfig, log: Path, seconds: float) -> dict:
    svc = Service(cfg, log_path=log)
    compute = []
    step = svc.pipeline.step

    def timed(t, inputs):
        c0 = time.perf_counter_ns()
        out = step(t, inputs)
        compute.append(time.perf_counter_ns() - c0)
        return out

    svc.pipeline.step = timed
    run = asyncio.create_task(svc.run())
    while svc.pipeline.modes.mode != modes.AERIAL:
        if run.done():
            raise RuntimeError(f"the service ended before flying: {run.result()}")
        await asyncio.sleep(0.05)
    svc.mocap_to_setpoint_ns.clear()
    svc.setpoint_sent_ns.clear()
    compute.clear()
    r0, w0 = resource.getrusage(resource.RUSAGE_SELF), time.monotonic()
    m0, k0 = time.thread_time(), svc.ticks  # the event loop's thread: service and core
    await asyncio.sleep(seconds)
    r1, w1 = resource.getrusage(resource.RUSAGE_SELF), time.monotonic()
    m1, k1 = time.thread_time(), svc.ticks
    lat = np.array(svc.mocap_to_setpoint_ns) * 1e-6
    sent = np.array(svc.setpoint_sent_ns, dtype=np.int64)
    svc.stop.set()
    await run
    # jitter about the stream's own median interval: the tick_hz period on the timer, the
    # mocap's period when poses trigger the ticks
    interval = np.diff(sent) * 1e-6
    jitter = np.abs(interval - np.median(interval))
    cpu = (r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime) / (w1 - w0)
    return {
        "mocap_to_setpoint_p50_ms": pct(lat, 50), "mocap_to_setpoint_p99_ms": pct(lat, 99),
        "setpoint_jitter_p50_ms": pct(jitter, 50), "setpoint_jitter_p99_ms": pct(jitter, 99),
        "setpoint_rate_hz": (len(sent) - 1) / ((sent[-1] - sent[0]) * 1e-9),
        "cpu_core_frac": cpu, "cpu_loop_thread_frac": (m1 - m0) / (w1 - w0),
        # CPU per tick: less sensitive than the fractions to a host that starves the process
        "cpu_us_per_tick": (r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime)
        / max(1, k1 - k0) * 1e6,
        "tick_compute_p50_ms": pct(np.array(compute) * 1e-6, 50),
        "tick_compute_p99_ms": pct(np.array(compute) * 1e-6, 99),
        "overruns": svc.overruns, "seconds": seconds, "trigger": cfg.live.tick.trigger,
        "ticks_by_pose_frac": svc.ticker.by_pose / max(1, svc.ticker.ticks),
        "core_share_of_latency_p50": pct(np.array(compute) * 1e-6, 50) / pct(lat, 50),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--no-servo", action="store_true",
                    help="without the servo bus thread (to see its share of the GIL)")
    ap.add_argument("--set", dest="overrides", action="append", default=[],
                    metavar="KEY=VALUE", help="a companion parameter, e.g. live.tick.trigger=timer")
    a = ap.parse_args()
    px4, cmd, data = free_udp_ports(3)
    with tempfile.TemporaryDirectory() as d:
        link = f"{d}/servo"
        mission = f"mission=[{{kind: hover, target_w: [0, 0, 1], duration_s: {a.seconds + 30}}}]"
        sim = subprocess.Popen(
            [sys.executable, "-m", "sim", "serve", "--px4-url", f"udpout:127.0.0.1:{px4}",
             "--natnet-command-port", str(cmd), "--natnet-data-port", str(data),
             "--servo-link", link, "--set", mission], cwd=ROOT,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            while not Path(link).exists():
                if sim.poll() is not None:
                    raise RuntimeError("sim serve did not start")
                time.sleep(0.05)
            raw = read_yaml(ROOT / "configs" / "hil.yaml")
            for ov in (mission, f"live.px4.url=udpin:127.0.0.1:{px4}",
                       f"live.mocap.command_port={cmd}", f"live.mocap.data_port={data}",
                       f"live.servo.port={link}", "live.land_wait_s=0.2",
                       f"live.use_servo_bus={str(not a.no_servo).lower()}", *a.overrides):
                apply_override(raw, ov)
            res = asyncio.run(fly(load(CompanionConfig, raw), Path(d) / "b.mcap", a.seconds))
        finally:
            sim.terminate()
            sim.wait(10)
    emit(res, a.json)


if __name__ == "__main__":
    main()
