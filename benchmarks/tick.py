"""Compute time of one `Pipeline.step` (the control tick), on inputs recorded from the simulator.

    python benchmarks/tick.py [--json] [--seconds 20]

A `waypoint-box` run is recorded (the inputs each tick consumed), then a fresh pipeline is
stepped through exactly those inputs and each step timed: the tick as the live service runs it,
without the simulator's own cost. Peers in the same run, on the same inputs: the EKF alone (its
share of the tick) and the pipeline with mocap latency compensation off (what rewind-and-replay
costs). `gc_off` repeats the main measurement with the garbage collector disabled, as the
service's tick loop runs (architecture: real-time hygiene). Goal: tick_p99_us < 1000.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _common import emit, pct  # noqa: E402

from companion.config.schema import replace  # noqa: E402
from companion.core.pipeline import Pipeline  # noqa: E402
from companion.msgs import Header, ImuSample, MocapPose  # noqa: E402
from sim.engine import LockstepSim  # noqa: E402
from sim.scenario import load_scenario  # noqa: E402


def record(seconds: float):
    sc = load_scenario("waypoint-box")
    sc = dataclasses.replace(sc, header=dataclasses.replace(sc.header, duration_s=seconds))
    sim = LockstepSim(sc, seed=0)
    ticks = []
    orig = sim.pipeline.step

    def tap(t_ns, inputs):
        ticks.append((t_ns, list(inputs)))
        return orig(t_ns, inputs)

    sim.pipeline.step = tap
    sim.run()
    return sc.companion, ticks


def time_pipeline(cfg, ticks) -> list[float]:
    p = Pipeline(cfg)
    out = []
    clock = time.perf_counter_ns
    for t, inputs in ticks:
        t0 = clock()
        p.step(t, inputs)
        out.append((clock() - t0) * 1e-3)
    return out


def time_ekf(cfg, ticks) -> list[float]:
    p = Pipeline(cfg)
    ekf = p.ekf
    out = []
    clock = time.perf_counter_ns
    for t, inputs in ticks:
        t0 = clock()
        for m in inputs:
            if isinstance(m, ImuSample):
                ekf.on_imu(m)
            elif isinstance(m, MocapPose):
                ekf.on_mocap(m)
        ekf.estimate(t, Header(stamp_ns=t, recv_ns=t, seq=0, source="core"))
        out.append((clock() - t0) * 1e-3)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--seconds", type=float, default=20.0)
    a = ap.parse_args()
    cfg, ticks = record(a.seconds)
    skip = 250  # the first second: initialisation, not the steady tick
    main_us = time_pipeline(cfg, ticks)[skip:]
    ekf_us = time_ekf(cfg, ticks)[skip:]
    norep = time_pipeline(replace(cfg, {"ekf.latency_compensation": False}), ticks)[skip:]
    gc.disable()
    try:
        gcoff = time_pipeline(cfg, ticks)[skip:]
    finally:
        gc.enable()
    res = {
        "ticks": len(main_us),
        "tick_p50_us": pct(main_us, 50), "tick_p99_us": pct(main_us, 99),
        "tick_max_us": max(main_us),
        "tick_gc_off_p50_us": pct(gcoff, 50), "tick_gc_off_p99_us": pct(gcoff, 99),
        "ekf_only_p50_us": pct(ekf_us, 50), "ekf_only_p99_us": pct(ekf_us, 99),
        "noreplay_p50_us": pct(norep, 50), "noreplay_p99_us": pct(norep, 99),
        "ekf_share_of_tick_p50": pct(ekf_us, 50) / pct(main_us, 50),
        "replay_cost_ratio_p50": pct(main_us, 50) / pct(norep, 50),
        "tick_budget_us": 1e6 / cfg.tick_hz,
    }
    emit(res, a.json)


if __name__ == "__main__":
    main()
