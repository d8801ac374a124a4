"""Exact replay of a 60 s lockstep log: how many times real time, and where the time goes.

    python benchmarks/replay.py --json

Records a 60 s flight (waypoint-box, extended to 60 s with a final hover) in the lockstep
simulator through the engine's log hook, as `companion sim` does, then replays it exactly
(`companion.replay.replay`) `--repeats` times. Reported:
- `replay_rtf`: logged seconds per wall second of the exact replay (best run; every run in
  `replay_rtf_runs`), `exact_mismatches` (outputs that differ), `missing_inputs`;
  `replay_cpu_rtf` per CPU second of the replay process (a shared machine's other load slows
  the wall clock, not this);
- per tick, median and p99 of the whole replay tick and of its parts: `decode` (reading,
  decompressing, decoding inputs and the tick record, cutting out the logged outputs), `step`
  (`Pipeline.step`), `compare` (encoding the replayed outputs, comparing bytes), and each
  part's share of the replay;
- the peers, in the same run: `pipeline_only_rtf`, the same ticks stepped from inputs decoded
  beforehand (no reading, no comparing: the bound the pipeline sets), and the cost of reading
  and decoding every message with the mcap library's own reader (`NonSeekingReader`) against
  ours (`decode_all_s` vs `peer_mcap_reader_decode_all_s`).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import yaml  # noqa: E402
from _common import emit, pct  # noqa: E402

from companion.logging import codec  # noqa: E402
from companion.logging.reader import read_log, read_raw  # noqa: E402
from companion.replay import config_from_log, replay  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def record(path: Path, seconds: float, seed: int) -> dict:
    """A `seconds` long lockstep log of waypoint-box (hovering at the end once the box is
    flown), written by McapLog through the engine's log hook."""
    from companion.app import run_sim

    raw = yaml.safe_load((ROOT / "sim" / "scenarios" / "waypoint-box.yaml").read_text())
    planned = sum(t.get("duration_s", 0.0) for t in raw["companion"]["mission"])
    raw["name"] = f"waypoint-box-{seconds:g}s"
    raw["duration_s"] = seconds
    raw["companion"]["mission"].append({"kind": "hover", "target_w": [0, 0, 1],
                                        "duration_s": max(seconds - planned, 0.0)})
    sc = path.with_suffix(".yaml")
    sc.write_text(yaml.safe_dump(raw))
    t0 = time.perf_counter()
    out = run_sim(str(sc), seed, [], log_path=path)
    st = out.log_stats
    assert st is not None and not st.failed and st.dropped == 0, st
    return {"record_wall_s": time.perf_counter() - t0, "log_bytes": path.stat().st_size,
            "log_messages": sum(st.messages.values())}


def pipeline_only(path: Path) -> dict:
    """Step a fresh pipeline through the log's ticks with every input decoded beforehand."""
    from companion.core.pipeline import Pipeline

    pending, ticks = {}, []
    for topic, _, msg in read_log(path):
        if topic.startswith("/in/"):
            pending[(msg.header.source, msg.header.seq)] = msg
        elif topic == "/tick":
            ticks.append((msg.header.stamp_ns, [pending.pop(tuple(k)) for k in msg.consumed]))
    pipe = Pipeline(config_from_log(path))
    clock = time.perf_counter_ns
    steps = []
    cpu0 = time.process_time()
    for t, inputs in ticks:
        a = clock()
        pipe.step(t, inputs)
        steps.append(clock() - a)
    cpu = time.process_time() - cpu0
    span = (ticks[-1][0] - ticks[0][0]) * 1e-9
    return {"pipeline_only_rtf": span / (sum(steps) * 1e-9),
            "pipeline_only_cpu_rtf": span / cpu,
            "pipeline_only_step_p50_us": pct(steps, 50) / 1e3,
            "pipeline_only_step_p99_us": pct(steps, 99) / 1e3}


def decode_peers(path: Path) -> dict:
    """Read and decode every message: ours (read_raw + the codec) against the mcap library's
    NonSeekingReader + the codec (the same decoding, only the reading differs)."""
    from mcap.reader import NonSeekingReader

    from companion.logging import schemas

    t0 = time.perf_counter()
    n = 0
    for _, _, dec, data in read_raw(path):
        dec(data)
        n += 1
    ours = time.perf_counter() - t0
    t0 = time.perf_counter()
    m = 0
    decoders = {}
    with open(path, "rb") as f:
        for schema, _ch, msg in NonSeekingReader(f).iter_messages(log_time_order=False):
            cls = schemas.type_for_schema(schema.name)
            if cls is None:
                continue
            dec = decoders.get(cls) or decoders.setdefault(cls, codec.decoder(cls))
            dec(msg.data)
            m += 1
    peer = time.perf_counter() - t0
    assert m == n, (m, n)
    return {"decode_all_s": ours, "peer_mcap_reader_decode_all_s": peer,
            "decode_all_us_per_msg": ours / n * 1e6,
            "peer_mcap_reader_decode_us_per_msg": peer / n * 1e6,
            "ratio_decode_peer_vs_ours": peer / ours}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--seconds", type=float, default=60.0, help="length of the recorded log")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=3, help="exact replays (best one reported)")
    ap.add_argument("--log", type=Path, help="replay this log instead of recording one")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        if args.log:
            path, rec = args.log, {"log_bytes": args.log.stat().st_size}
        else:
            path = Path(d) / "replay-bench.mcap"
            rec = record(path, args.seconds, args.seed)
        runs = [replay(path) for _ in range(max(1, args.repeats))]
        best = max(runs, key=lambda r: r.replay_rtf)
        peers = {**pipeline_only(path), **decode_peers(path)}
    tm = best.timing()
    total = tm["tick_total_s"] or 1.0
    out = {
        "replay_rtf": round(best.replay_rtf, 2),
        "replay_rtf_runs": [round(r.replay_rtf, 2) for r in runs],
        "replay_rtf_median": round(statistics.median(r.replay_rtf for r in runs), 2),
        # CPU seconds of the replay process: on this shared 2-core machine the wall clock also
        # counts the time other processes held the core
        "replay_cpu_rtf": round(best.cpu_rtf, 2),
        "replay_cpu_rtf_best": round(max(r.cpu_rtf for r in runs), 2),
        "exact_mismatches": best.mismatches,
        "all_runs_exact": all(r.exact for r in runs),
        "missing_inputs": best.missing_inputs,
        "outputs_compared": best.outputs_compared,
        "ticks": best.ticks,
        "log_span_s": round(best.log_span_s, 3),
        "replay_wall_s": round(best.wall_s, 3),
        "setup_s": round(best.setup_s, 3),
        **{k: round(v, 2) for k, v in tm.items() if not k.endswith("_total_s")},
        "decode_share": round(tm["decode_total_s"] / total, 3),
        "step_share": round(tm["step_total_s"] / total, 3),
        "compare_share": round(tm["compare_total_s"] / total, 3),
        **{k: round(v, 3) for k, v in peers.items()},
        **{k: round(v, 2) if isinstance(v, float) else v for k, v in rec.items()},
        "first_difference": best.first.describe() if best.first else None,
    }
    emit(out, args.json)


if __name__ == "__main__":
    main()
