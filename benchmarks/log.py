"""Cost of logging to MCAP: the caller's `McapLog.write` against a peer that encodes with
`json.dumps(asdict(msg))` and calls the mcap writer inline (what one writes without a log thread).

    python benchmarks/log.py --json

Workload: the companion's own mix per 4 ms tick (4 IMU, attitude, mocap, servo, setpoint, joint
goals, estimate, control debug, tick record; FCU status and a mode event now and then), messages
built before timing starts. Three runs:
- burst: N messages written back to back, then close(); `msgs_per_s` and `cpu_us_per_msg` (process
  CPU of all threads: encoding, chunking, compression, file writes) cover the whole pipeline;
- paced: 250 Hz ticks in real time for a few seconds, the latency of every write() call while the
  writer thread works beside it (the number the control loop cares about);
- the same for the process backend (CPU of the log process included once it has exited);
- the inline peer over the same burst and paced runs, same chunk size and compression, and a
  paced run that logs nothing (how late ticks wake on this machine anyway).
The burst's worst write() call is the GIL: with the writer thread busy all the time the caller
waits for the interpreter's switch interval (5 ms) now and then; paced, the thread is mostly idle.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import random
import sys
import tempfile
import time
import types
import typing
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mcap.writer import CompressionType, Writer  # noqa: E402

from companion import msgs  # noqa: E402
from companion.config.params import LogConfig  # noqa: E402
from companion.logging import schemas  # noqa: E402
from companion.logging.writer import McapLog  # noqa: E402


def _value(hint: typing.Any, rng: random.Random, i: int) -> typing.Any:
    # generic from the type hints, so the benchmark follows the message contract as it changes
    if hint is float:
        return rng.uniform(-3.0, 3.0)
    if hint is bool:
        return rng.random() < 0.9
    if hint is int:
        return i
    if hint is str:
        return "aerial"
    if dataclasses.is_dataclass(hint):
        hints = typing.get_type_hints(hint)
        return hint(**{f.name: _value(hints[f.name], rng, i) for f in dataclasses.fields(hint)})
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (types.UnionType, typing.Union):
        return _value(next(a for a in args if a is not type(None)), rng, i)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_value(args[0], rng, i) for _ in range(5))
        return tuple(_value(a, rng, i) for a in args)
    raise TypeError(hint)


PER_TICK = [msgs.ImuSample] * 4 + [msgs.AttitudeSample, msgs.MocapPose, msgs.ServoState,
                                   msgs.AttitudeSetpoint, msgs.JointGoals, msgs.StateEstimate,
                                   msgs.ControlDebug, msgs.TickRecord]


def ticks(n_ticks: int, seed: int = 0) -> list[list[tuple[typing.Any, int]]]:
    rng = random.Random(seed)
    out = []
    for k in range(n_ticks):
        t = k * 4_000_000
        tick = [(_value(cls, rng, k), t) for cls in PER_TICK]
        if k % 125 == 0:
            tick.append((_value(msgs.FcuStatus, rng, k), t))
        if k % 500 == 0:
            tick.append((_value(msgs.ModeEvent, rng, k), t))
        out.append(tick)
    return out


def pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q / 100 * len(xs)))]


def _children_cpu() -> float:
    t = os.times()
    return t.children_user + t.children_system


def bench_ours(items, cfg: LogConfig, path: str, backend: str = "thread") -> dict:
    lat = []
    pc = time.perf_counter_ns
    cpu0, wall0, ch0 = time.process_time(), time.perf_counter(), _children_cpu()
    log = McapLog(path, {"benchmark": "log"}, cfg, backend=backend)
    for msg, t in items:
        a = pc()
        log.write(msg, t)
        lat.append(pc() - a)
    st = log.close()
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    child_cpu = _children_cpu() - ch0  # the log process (process backend), once it is reaped
    n = len(items)
    assert st.dropped == 0 and not st.failed, st
    return {"n": n, "p50_us": pct(lat, 50) / 1e3, "p99_us": pct(lat, 99) / 1e3,
            "max_us": max(lat) / 1e3, "msgs_per_s": n / wall,
            "cpu_us_per_msg": (cpu + child_cpu) / n * 1e6, "caller_cpu_us_per_msg": cpu / n * 1e6,
            "file_bytes": os.path.getsize(path), "records": sum(st.messages.values())}


class InlineLog:
    """The peer: json.dumps(asdict) + the mcap Writer in the caller's thread (derived viz topics
    included, so both write the same records)."""

    def __init__(self, path: str, cfg: LogConfig) -> None:
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}[cfg.compression]
        self.f = open(path, "wb")  # noqa: SIM115
        self.w = Writer(self.f, chunk_size=cfg.chunk_size_bytes, compression=comp)
        self.w.start()
        self.chans = {}
        for spec in schemas.message_channels() + schemas.viz_channels():
            sid = self.w.register_schema(spec.schema_name, "jsonschema", spec.schema_bytes)
            self.chans[spec.topic] = self.w.register_channel(spec.topic, "json", sid)

    def write(self, msg: typing.Any, t: int) -> None:
        w, chans = self.w, self.chans
        w.add_message(chans[msgs.TOPIC[type(msg)]], t,
                      json.dumps(dataclasses.asdict(msg)).encode(), t)
        viz = schemas.derived(msg)
        if viz is not None:
            w.add_message(chans[viz[0]], t, viz[1], t)

    def close(self) -> None:
        self.w.finish()
        self.f.close()


class NoLog:
    def write(self, msg: typing.Any, t: int) -> None:
        pass

    def close(self) -> None:
        pass


def bench_inline(items, cfg: LogConfig, path: str) -> dict:
    lat = []
    pc = time.perf_counter_ns
    cpu0, wall0 = time.process_time(), time.perf_counter()
    log = InlineLog(path, cfg)
    for msg, t in items:
        a = pc()
        log.write(msg, t)
        lat.append(pc() - a)
    log.close()
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    n = len(items)
    return {"n": n, "p50_us": pct(lat, 50) / 1e3, "p99_us": pct(lat, 99) / 1e3,
            "max_us": max(lat) / 1e3, "msgs_per_s": n / wall, "cpu_us_per_msg": cpu / n * 1e6,
            "file_bytes": os.path.getsize(path)}


def bench_paced(tick_list, make_log, seconds: float) -> dict:
    """Real-time 250 Hz ticks: write() latency and how late each tick woke up."""
    lat, late = [], []
    pc = time.perf_counter_ns
    n_ticks = min(len(tick_list), int(seconds * 250))
    log = make_log()
    start = pc()
    for k in range(n_ticks):
        deadline = start + k * 4_000_000
        while (now := pc()) < deadline:
            time.sleep(max(0.0, (deadline - now) / 1e9 - 0.0002))
        late.append(pc() - deadline)
        for msg, t in tick_list[k]:
            a = pc()
            log.write(msg, t)
            lat.append(pc() - a)
    log.close()
    if isinstance(log, McapLog):
        st = log.stats()
        assert st.dropped == 0 and not st.failed, st
    return {"n": len(lat), "rate_msgs_per_s": len(lat) / (n_ticks * 0.004),
            "p50_us": pct(lat, 50) / 1e3, "p99_us": pct(lat, 99) / 1e3,
            "p999_us": pct(lat, 99.9) / 1e3, "max_us": max(lat) / 1e3,
            "late_p99_us": pct(late, 99) / 1e3, "late_max_us": max(late) / 1e3}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--ticks", type=int, default=2500, help="ticks in the burst (~12 msgs each)")
    ap.add_argument("--paced-s", type=float, default=2.5, help="seconds of each paced run")
    args = ap.parse_args()
    cfg = LogConfig()
    tick_list = ticks(max(args.ticks, int(args.paced_s * 250)))
    items = [x for tick in tick_list[:args.ticks] for x in tick]
    with tempfile.TemporaryDirectory() as d:
        # alternate and take the better of two, so a neighbour's load hits both sides alike
        runs_o, runs_i = [], []
        for _ in range(2):
            runs_o.append(bench_ours(items, cfg, os.path.join(d, "ours.mcap")))
            runs_i.append(bench_inline(items, cfg, os.path.join(d, "inline.mcap")))
        ours = min(runs_o, key=lambda r: r["cpu_us_per_msg"])
        inline = min(runs_i, key=lambda r: r["cpu_us_per_msg"])
        sec = args.paced_s
        paced = bench_paced(tick_list, lambda: McapLog(os.path.join(d, "p.mcap"), {}, cfg), sec)
        paced_i = bench_paced(tick_list, lambda: InlineLog(os.path.join(d, "pi.mcap"), cfg), sec)
        paced_0 = bench_paced(tick_list, NoLog, sec)
        proc = bench_ours(items, cfg, os.path.join(d, "proc.mcap"), backend="process")
        paced_p = bench_paced(
            tick_list, lambda: McapLog(os.path.join(d, "pp.mcap"), {}, cfg, backend="process"),
            sec)
    out = {
        "write_call_p50_us": round(ours["p50_us"], 3),
        "write_call_p99_us": round(ours["p99_us"], 3),
        "write_call_max_us": round(ours["max_us"], 1),
        "msgs_per_s": round(ours["msgs_per_s"]),
        "cpu_us_per_msg": round(ours["cpu_us_per_msg"], 2),
        "file_bytes_per_msg": round(ours["file_bytes"] / ours["n"], 1),
        "paced_rate_msgs_per_s": round(paced["rate_msgs_per_s"]),
        "paced_write_call_p50_us": round(paced["p50_us"], 3),
        "paced_write_call_p99_us": round(paced["p99_us"], 3),
        "paced_write_call_p999_us": round(paced["p999_us"], 1),
        "paced_write_call_max_us": round(paced["max_us"], 1),
        "paced_tick_late_p99_us": round(paced["late_p99_us"], 1),
        "paced_tick_late_max_us": round(paced["late_max_us"], 1),
        "nolog_paced_tick_late_p99_us": round(paced_0["late_p99_us"], 1),
        "nolog_paced_tick_late_max_us": round(paced_0["late_max_us"], 1),
        "inline_paced_write_call_p99_us": round(paced_i["p99_us"], 1),
        "inline_paced_write_call_max_us": round(paced_i["max_us"], 1),
        "inline_paced_tick_late_p99_us": round(paced_i["late_p99_us"], 1),
        "process_msgs_per_s": round(proc["msgs_per_s"]),
        "process_cpu_us_per_msg": round(proc["cpu_us_per_msg"], 2),
        "process_caller_cpu_us_per_msg": round(proc["caller_cpu_us_per_msg"], 2),
        "process_paced_write_call_p99_us": round(paced_p["p99_us"], 3),
        "process_paced_write_call_max_us": round(paced_p["max_us"], 1),
        "process_paced_tick_late_p99_us": round(paced_p["late_p99_us"], 1),
        "process_paced_tick_late_max_us": round(paced_p["late_max_us"], 1),
        "inline_write_call_p50_us": round(inline["p50_us"], 2),
        "inline_write_call_p99_us": round(inline["p99_us"], 2),
        "inline_write_call_max_us": round(inline["max_us"], 1),
        "inline_msgs_per_s": round(inline["msgs_per_s"]),
        "inline_cpu_us_per_msg": round(inline["cpu_us_per_msg"], 2),
        "ratio_write_call_p99_inline_vs_ours": round(inline["p99_us"] / ours["p99_us"], 1),
        "ratio_paced_write_call_max_inline_vs_ours": round(paced_i["max_us"] / paced["max_us"],
                                                           1),
        "ratio_cpu_inline_vs_ours": round(inline["cpu_us_per_msg"] / ours["cpu_us_per_msg"], 2),
        "messages": ours["n"],
        "chunk_size_bytes": cfg.chunk_size_bytes,
        "compression": cfg.compression,
        "cpu_load_1min": round(os.getloadavg()[0], 2),
    }
    if args.json:
        print(json.dumps(out))
    else:
        width = max(map(len, out))
        for k, v in out.items():
            print(f"{k:<{width}}  {v}")


if __name__ == "__main__":
    main()
