"""EKF compute cost per IMU predict, per mocap update (rewind + fraction + replay) and per tick.

    python benchmarks/ekf.py [--json] [--seconds 20]

A hover stream with the profile's rates (IMU 250 Hz, mocap 240 Hz arriving 6 ± 1 ms late, so each
pose replays 1-2 IMU samples) is fed in arrival order; one tick is everything that arrived in one
4 ms period (one IMU sample and usually one pose). Peers in the same run, on the same stream:
- `noreplay`: the same filter with latency compensation off (what the rewind-replay costs);
- `filterpy_update`: one pose update by filterpy's own `ExtendedKalmanFilter.update`
  (scipy.linalg.inv of S) on the filter's covariance, against the compiled Joseph-form update
  (`ekf_kernels.update_pose`) on the same P and innovation.
`tick_replay2_*` are the ticks whose pose replayed 2 IMU samples (the brief's 120 µs budget case).
Wall-clock timings vary with the load of the shared box; the JSON carries the load average.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

# the project's policy (companion/__init__.py): single-threaded BLAS/OpenMP, set before numpy and
# scipy load, so the stock-update peer is measured as it would run in the service
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
from filterpy.kalman import ExtendedKalmanFilter  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from companion.config.params import EkfConfig  # noqa: E402
from companion.dynamics import frames as quat  # noqa: E402
from companion.estimation.ekf import Ekf, ErrorStateKF  # noqa: E402
from companion.msgs import Header, ImuSample, MocapPose  # noqa: E402

G = 9.80665
IMU_NS = 4_000_000


def stream(seconds: float, seed: int = 0, imu_latency_ns: int = 2_000_000):
    rng = np.random.default_rng(seed)
    q = quat.qexp(*(0.02, -0.01, 0.3))
    f0 = np.array(quat.qrotate(quat.qconj(q), (0.0, 0.0, G)))
    ev = []
    for k in range(1, int(seconds * 250)):
        t = k * IMU_NS
        g = rng.normal(0, 0.02, 3) + 0.005
        f = f0 + rng.normal(0, 0.3, 3) + 0.03
        arrive = t + imu_latency_ns + int(rng.uniform(-1e6, 1e6) if imu_latency_ns else 0)
        ev.append((arrive, 0, ImuSample(
            header=Header(stamp_ns=t, recv_ns=arrive, seq=k, source="px4.imu"),
            gyro_b=tuple(g.tolist()), accel_b=tuple(f.tolist()))))
    for k in range(1, int(seconds * 240)):
        t = round(k * 1e9 / 240)
        arrive = t + 6_000_000 + int(rng.uniform(-1e6, 1e6))
        ev.append((arrive, 1, MocapPose(
            header=Header(stamp_ns=t, recv_ns=arrive, seq=k, source="mocap"), body_id=1,
            p_w=tuple((np.array((0.1, 0.2, 1.0)) + rng.normal(0, 2e-4, 3)).tolist()),
            q_wb=quat.qmul(q, quat.qexp(*rng.normal(0, 0.00175, 3))), valid=True)))
    ev.sort(key=lambda e: (e[0], e[1]))
    return ev


def update_peer(ekf: Ekf, n: int = 2000) -> dict:
    """filterpy's update against ours, one pose on the filter's present covariance."""
    from companion.estimation import ekf_kernels

    cfg = ekf.cfg
    y = (1e-4, -2e-4, 1e-4, 1e-3, -1e-3, 5e-4)
    R = np.array([cfg.mocap_pos_std_m ** 2] * 3 + [cfg.mocap_att_std_rad ** 2] * 3)
    ref = ErrorStateKF(cfg, G)
    z = np.array(y).reshape(6, 1)
    clock = time.perf_counter_ns
    ours, theirs = [], []
    for _ in range(n):
        P = ekf.covariance
        t0 = clock()
        ekf_kernels.update_pose(P, R, y)
        ours.append(clock() - t0)
        ref.P = P
        ref.x[:] = 0.0
        t0 = clock()
        ExtendedKalmanFilter.update(ref, z, ref.hjacobian, ref.hx)
        theirs.append(clock() - t0)
    return {"update_kernel_p50_us": float(np.percentile(ours, 50)) * 1e-3,
            "filterpy_update_p50_us": float(np.percentile(theirs, 50)) * 1e-3}


def measure(ev, cfg: EkfConfig) -> dict:
    ekf = Ekf(cfg, G)
    pred, upd, tick, replayed, tick_replayed = [], [], [], [], []
    clock = time.perf_counter_ns
    i, k = 0, 0
    end = ev[-1][0]
    t_tick = IMU_NS + 3_000_000
    while t_tick <= end:
        t_sum, n_rep = 0, 0
        while i < len(ev) and ev[i][0] <= t_tick:
            msg = ev[i][2]
            if isinstance(msg, ImuSample):
                t0 = clock()
                ekf.on_imu(msg)
                dt = clock() - t0
                pred.append(dt)
            else:
                newest = ekf.time_ns
                t0 = clock()
                ekf.on_mocap(msg)
                dt = clock() - t0
                upd.append(dt)
                late = newest - msg.header.stamp_ns  # IMU samples newer than the pose
                replayed.append(max(0, late // IMU_NS + (late % IMU_NS > 0)))
                n_rep = max(n_rep, replayed[-1])
            t_sum += dt
            i += 1
        tick.append(t_sum)
        tick_replayed.append(n_rep)
        k += 1
        t_tick += IMU_NS
    warm = 250  # drop the first second (initialisation, caches)
    p, u, t = (np.array(x[warm:]) * 1e-3 for x in (pred, upd, tick))
    t2 = t[np.array(tick_replayed[warm:]) == 2]
    rep2 = {"tick_replay2_p50_us": float(np.percentile(t2, 50)) if len(t2) else math.nan,
            "tick_replay2_p99_us": float(np.percentile(t2, 99)) if len(t2) else math.nan,
            "tick_replay2_count": int(len(t2))}
    return rep2 | {"predict_p50_us": float(np.percentile(p, 50)),
            "predict_p99_us": float(np.percentile(p, 99)),
            "update_p50_us": float(np.percentile(u, 50)),
            "update_p99_us": float(np.percentile(u, 99)),
            "tick_p50_us": float(np.percentile(t, 50)),
            "tick_p99_us": float(np.percentile(t, 99)),
            "tick_max_us": float(t.max()),
            "replayed_imu_samples_mean": float(np.mean(replayed[warm:])),
            "accepted": ekf.counters.accepted, "gated": ekf.counters.gated, "ekf": ekf}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per run")
    a = ap.parse_args()
    ev = stream(a.seconds)
    res = measure(ev, EkfConfig())
    # IMU delivered without link delay: every pose arrives after 1-2 newer IMU samples
    res2 = measure(stream(a.seconds, imu_latency_ns=0), EkfConfig())
    res.update({k: res2[k] for k in ("tick_replay2_p50_us", "tick_replay2_p99_us",
                                     "tick_replay2_count")})
    peer = measure(ev, EkfConfig(latency_compensation=False))
    upd = update_peer(res.pop("ekf"))
    out = dict(res) | upd
    out.update({f"noreplay_{k}": v for k, v in peer.items()
                if k.endswith("_us") and "replay2" not in k})
    out["ratio_tick_p50_vs_noreplay"] = res["tick_p50_us"] / peer["tick_p50_us"]
    out["ratio_filterpy_update_vs_kernel_p50"] = (upd["filterpy_update_p50_us"]
                                                  / upd["update_kernel_p50_us"])
    out["budget_tick_p50_us"] = 120.0
    out["load_avg_1min"] = os.getloadavg()[0]
    out["omp_threads_env"] = os.environ.get("OMP_NUM_THREADS", "")
    out["simulated_s"] = a.seconds
    if a.json:
        print(json.dumps(out))
    else:
        for key, v in out.items():
            print(f"{key:40s} {v:.2f}" if isinstance(v, float) and math.isfinite(v)
                  else f"{key:40s} {v}")


if __name__ == "__main__":
    main()
