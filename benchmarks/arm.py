"""Cost of the arm's reaction wrench: `ArmModel.base_wrench` against the raw `pin.rnea` inside it
and, in the same run on the same states, the independent numpy Newton-Euler of the unit tests.

    python benchmarks/arm.py [--json] [--n 20000]

Per-call wall time with perf_counter_ns around each call (GC left on, as in the live loop).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from companion.dynamics.arm import ArmModel  # noqa: E402
from companion.dynamics.arm_params import ArmModelConfig  # noqa: E402


def _reference():
    """The Newton-Euler written in the unit test: one implementation, timed where it is tested."""
    path = ROOT / "tests" / "unit" / "test_arm_dynamics.py"
    spec = importlib.util.spec_from_file_location("_arm_reference", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _pct(samples_ns: list[int]) -> tuple[float, float]:
    a = np.asarray(samples_ns, dtype=float) / 1e3
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


def _time(fn, states, repeat: int) -> list[int]:
    out = []
    clock = time.perf_counter_ns
    for _ in range(repeat):
        for s in states:
            t0 = clock()
            fn(**s)
            out.append(clock() - t0)
    return out


def run(n: int) -> dict:
    ref = _reference()
    cfg = ArmModelConfig()
    arm = ArmModel(cfg)
    par = ref.ne_params(cfg)
    rng = np.random.default_rng(0)
    states = [ref.random_state(rng, cfg) for _ in range(1000)]
    with_tip = [dict(s, f_tip_5=rng.normal(size=3), n_tip_5=rng.normal(size=3) * 0.1)
                for s in states]
    repeat = max(1, n // len(states))

    for s in states[:200]:  # warm up caches and branch predictors
        arm.base_wrench(**s)
    err = 0.0
    for s in with_tip:
        f, m = arm.base_wrench(**s)
        fr, mr, _ = ref.newton_euler(par, **s)
        err = max(err, float(np.max(np.abs(f - fr))), float(np.max(np.abs(m - mr))))

    wrench = _time(arm.base_wrench, states, repeat)
    wrench_tip = _time(arm.base_wrench, with_tip, repeat)
    model, data = arm.model, arm.model.createData()
    q, v, a = pin.neutral(model), np.zeros(model.nv), np.zeros(model.nv)

    def raw(**_):
        pin.rnea(model, data, q, v, a)

    rnea = _time(raw, states, repeat)
    ne = _time(lambda **s: ref.newton_euler(par, **s), states, max(1, repeat // 10))
    # IK: cold from mid-range, and warm for a 1 mm move from the previous answer (tracking)
    targets = [arm.tip_pose_b(s["q"])[1] for s in states[:200]]
    cold, warm, reached = [], [], 0
    for p in targets:
        t0 = time.perf_counter_ns()
        res = arm.ik_tip_b(p)
        cold.append(time.perf_counter_ns() - t0)
        reached += res.reached
        t0 = time.perf_counter_ns()
        arm.ik_tip_b(p + np.array([1e-3, 0.0, 0.0]), res.q)
        warm.append(time.perf_counter_ns() - t0)

    w50, w99 = _pct(wrench)
    t50, t99 = _pct(wrench_tip)
    r50, r99 = _pct(rnea)
    n50, n99 = _pct(ne)
    c50, c99 = _pct(cold)
    k50, k99 = _pct(warm)
    return {
        "wrench_p50_us": round(w50, 3), "wrench_p99_us": round(w99, 3),
        "wrench_tip_p50_us": round(t50, 3), "wrench_tip_p99_us": round(t99, 3),
        "rnea_raw_p50_us": round(r50, 3), "rnea_raw_p99_us": round(r99, 3),
        "ne_p50_us": round(n50, 3), "ne_p99_us": round(n99, 3),
        "ne_over_wrench_p50": round(n50 / w50, 1),
        "max_abs_diff_vs_ne": err,
        "ik_cold_p50_us": round(c50, 1), "ik_cold_p99_us": round(c99, 1),
        "ik_warm_p50_us": round(k50, 1), "ik_warm_p99_us": round(k99, 1),
        "ik_reached": f"{reached}/{len(targets)}",
        "calls": len(wrench), "ne_calls": len(ne),
        "loadavg_1min": round(os.getloadavg()[0], 2),  # the box is shared: read p99s with this
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--n", type=int, default=20000, help="timed calls of base_wrench")
    args = ap.parse_args(argv)
    res = run(args.n)
    if args.json:
        print(json.dumps(res))
    else:
        for k, v in res.items():
            print(f"{k:24s} {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
