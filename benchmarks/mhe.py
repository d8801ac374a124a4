"""Contact-force MHE (paper IV-C): solve time of the default QP form (qrqp) at N = 20 and 50 and,
in the same run on the same data, of ipopt on the paper's nonlinear form; inclination error of each.

    python benchmarks/mhe.py [--json] [--seconds 4]

Data: companion.estimation.mhe.synthetic, the realism profile's noises as the companion sees them
(mocap 0.2 mm at 240 Hz, EKF attitude error, 2 % thrust bias through the learnt thrust scale,
mass, rolling-friction spread, lateral wheel friction, the 0.1 N Ornstein-Uhlenbeck disturbance)
on a 60 deg surface, F_n >= 8 N. Every mocap sample is a node and every node is solved
(240 Hz), warm-started, with the garbage collector kept out of the solve as the worker does.
ipopt solves every 4th node of the same stream (its window is the same; it is slower than the
samples). Times are wall clock per solve including the Python glue, on a shared 2-core box: the
JSON carries the load average, and cpu_* the thread CPU time of the same solves (incl. the
estimator's post-processing). incl_err_deg: RMS error of the inclination from 0.5 s after contact.
Goals: p99 < 1 ms at N = 20, < 3 ms at N = 50, >= 10x faster than ipopt.

The default form answers a solve from the unconstrained window (smoother.py) when that satisfies
the constraints, from the cone nodes' QP (reduced.py) when only the cone binds, and runs qrqp
otherwise (a box might bind, or the shortcut cannot show its answer optimal): qp_frac_* is the
share of solves that needed qrqp, cone_frac_* the cone nodes' QP's. While rolling pressed on
the surface neither runs; loss_* repeat the QP form on the same roll ending in a contact loss
halfway (the cone then holds the force at its apex; loss_cone_* and loss_qp_* are the times of
those solves alone).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
from _common import emit, pct  # noqa: E402

from companion.estimation.mhe import ContactMhe, MheConfig  # noqa: E402
from companion.estimation.mhe.synthetic import make_stream, run  # noqa: E402


class _CpuTimed:
    """ContactMhe with the thread's CPU time of each solve recorded beside its wall clock: on a
    box shared with other jobs the wall clock includes waiting for the core."""

    def __init__(self, mhe):
        self.mhe, self.cpu_ms, self.path = mhe, [], []

    def push(self, *a):
        return self.mhe.push(*a)

    def solve(self):
        m = self.mhe
        n0 = (m.fast_solves, m.cone_solves, m.qp_solves)
        c0 = time.thread_time_ns()
        s = m.solve()
        self.cpu_ms.append((time.thread_time_ns() - c0) * 1e-6)
        n1 = (m.fast_solves, m.cone_solves, m.qp_solves)
        self.path.append(next((p for p, a, b in zip(("window", "cone", "qp"), n0, n1,
                                                    strict=True) if b > a), ""))
        return s


def measure(st, cfg: MheConfig, every: int = 1) -> dict:
    mhe = _CpuTimed(ContactMhe(cfg, st.mass_nominal, private_form=True))
    sols, idx = run(mhe, st, every=every)
    t = (st.t_ns[idx] - st.t_contact_ns) * 1e-9
    first = next(i for i, s in enumerate(sols) if s.status != "warmup") + 5  # cold ones
    solved = sols[first:]
    ms = [s.solve_ms for s in solved]
    cpu = mhe.cpu_ms[first:]
    inc = np.array([s.inclination_rad for s in sols])
    err = np.degrees(inc[t >= 0.5] - st.gamma_rad)
    path = mhe.path[first:]

    def by(p):
        v = [m for m, q in zip(ms, path, strict=True) if q == p]
        return (pct(v, 50), pct(v, 99)) if v else (None, None)
    return {"p50": pct(ms, 50), "p99": pct(ms, 99), "max": float(np.max(ms)),
            "qp_frac": float(np.mean([q == "qp" for q in path])),
            "cone_frac": float(np.mean([q == "cone" for q in path])),
            "qp_p50": by("qp")[0], "qp_p99": by("qp")[1],
            "cone_p50": by("cone")[0], "cone_p99": by("cone")[1],
            "cpu_p50": pct(cpu, 50), "cpu_p99": pct(cpu, 99),
            "incl_rms": float(np.sqrt(np.mean(err ** 2))),
            "incl_max": float(np.max(np.abs(err))),
            "iters_p50": float(np.median([s.iterations for s in solved])),
            "failed": sum(not s.ok for s in solved), "solves": len(solved)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--seconds", type=float, default=4.0, help="rolling time on the surface")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    st = make_stream(60.0, seed=a.seed, t_approach=1.0, t_roll=a.seconds)
    q20 = measure(st, MheConfig(horizon=20))
    q50 = measure(st, MheConfig(horizon=50))
    ip20 = measure(st, MheConfig(horizon=20, solver="nlp"), every=4)
    # the same roll ending in a contact loss: the cone binds and the QP has to run
    sl = make_stream(60.0, seed=a.seed, t_approach=1.0, t_roll=a.seconds, t_loss=a.seconds / 2)
    l20 = measure(sl, MheConfig(horizon=20))
    l50 = measure(sl, MheConfig(horizon=50))
    out = {
        "p50_ms_n20": q20["p50"], "p99_ms_n20": q20["p99"], "max_ms_n20": q20["max"],
        "p50_ms_n50": q50["p50"], "p99_ms_n50": q50["p99"], "max_ms_n50": q50["max"],
        "ipopt_p50_ms_n20": ip20["p50"], "ipopt_p99_ms_n20": ip20["p99"],
        "cpu_p50_ms_n20": q20["cpu_p50"], "cpu_p99_ms_n20": q20["cpu_p99"],
        "cpu_p50_ms_n50": q50["cpu_p50"], "cpu_p99_ms_n50": q50["cpu_p99"],
        "ipopt_cpu_p50_ms_n20": ip20["cpu_p50"], "ipopt_cpu_p99_ms_n20": ip20["cpu_p99"],
        "speedup_vs_ipopt_n20": ip20["p50"] / q20["p50"],
        "speedup_p99_vs_ipopt_n20": ip20["p99"] / q20["p99"],
        "incl_err_deg": q20["incl_rms"], "incl_max_err_deg": q20["incl_max"],
        "incl_err_deg_n50": q50["incl_rms"],
        "ipopt_incl_err_deg": ip20["incl_rms"], "ipopt_incl_max_err_deg": ip20["incl_max"],
        "iters_p50_n20": q20["iters_p50"], "ipopt_iters_p50_n20": ip20["iters_p50"],
        "failed_n20": q20["failed"], "failed_n50": q50["failed"],
        "ipopt_failed_n20": ip20["failed"],
        "solves_n20": q20["solves"], "solves_n50": q50["solves"],
        "ipopt_solves_n20": ip20["solves"],
        "goal_p99_ms_n20": 1.0, "goal_p99_ms_n50": 3.0, "goal_speedup": 10.0,
        "qp_frac_n20": q20["qp_frac"], "qp_frac_n50": q50["qp_frac"],
        "loss_p50_ms_n20": l20["p50"], "loss_p99_ms_n20": l20["p99"],
        "loss_p50_ms_n50": l50["p50"], "loss_p99_ms_n50": l50["p99"],
        "loss_cpu_p99_ms_n20": l20["cpu_p99"], "loss_cpu_p99_ms_n50": l50["cpu_p99"],
        "loss_qp_frac_n20": l20["qp_frac"], "loss_qp_frac_n50": l50["qp_frac"],
        "loss_cone_frac_n20": l20["cone_frac"], "loss_cone_frac_n50": l50["cone_frac"],
        "loss_cone_p50_ms_n20": l20["cone_p50"], "loss_cone_p99_ms_n20": l20["cone_p99"],
        "loss_cone_p50_ms_n50": l50["cone_p50"], "loss_cone_p99_ms_n50": l50["cone_p99"],
        "loss_qp_p50_ms_n20": l20["qp_p50"], "loss_qp_p99_ms_n20": l20["qp_p99"],
        "loss_qp_p50_ms_n50": l50["qp_p50"], "loss_qp_p99_ms_n50": l50["qp_p99"],
        "loss_failed_n20": l20["failed"], "loss_failed_n50": l50["failed"],
        "gamma_true_deg": 60.0, "seed": a.seed,
    }
    emit(out, a.json)


if __name__ == "__main__":
    main()
