"""Scenario metrics, computed from the truth the companion never sees.

Tracking error: distance of the true body origin from the reference position, over the ticks
from `metrics_from_s` on, while a controller is flying the mission. EKF errors: estimate against
truth at the same ticks. Occlusion drift: the largest position error while mocap was occluded
(and the 50 ms after it, while the first poses come back through the latency).
"""

from __future__ import annotations

import math

import numpy as np

from companion.dynamics.frames import qangle
from sim.engine import RunResult


def compute(r: RunResult) -> dict:
    a = r.trace.arrays()
    t = a["t"]
    modes = np.asarray(r.trace.mode)
    scored = (t >= r.scenario.header.metrics_from_s) & (modes == "aerial")
    err = np.linalg.norm(a["p_true"] - a["p_ref"], axis=1)[scored]
    have = scored & np.isfinite(a["p_est"][:, 0])
    pe = np.linalg.norm(a["p_true"] - a["p_est"], axis=1)
    ve = np.linalg.norm(a["v_true"] - a["v_est"], axis=1)
    qe = np.array([qangle(tuple(x), tuple(y)) for x, y in zip(a["q_true"][have],
                                                                a["q_est"][have], strict=True)])
    occl = np.zeros_like(t, dtype=bool)
    for t0, t1 in r.occlusions_s:
        occl |= (t >= t0) & (t <= t1 + 0.05)
    drift = float(np.nanmax(pe[occl])) if occl.any() else math.nan
    comp = np.asarray(r.tick_compute_ns) * 1e-3
    dur = r.scenario.header.duration_s

    def rms(x):
        return float(np.sqrt(np.mean(np.square(x)))) if len(x) else math.nan

    return {
        "scenario": r.scenario.header.name,
        "seed": r.seed,
        "duration_s": dur,
        "track_error_avg_m": float(err.mean()) if len(err) else math.nan,
        "track_error_max_m": float(err.max()) if len(err) else math.nan,
        "track_error_rms_m": rms(err),
        "ekf_pos_rmse_m": rms(pe[have]),
        "ekf_vel_rmse_mps": rms(ve[have]),
        "ekf_att_rmse_deg": math.degrees(rms(qe)),
        "occlusion_drift_m": drift,
        "occlusions": len(r.occlusions_s),
        "mode_switches": len(r.events),
        "thrust_scale_final": float(a["thrust_scale"][-1]),
        "fcu_offboard_failsafe": r.fcu_failsafe,
        "tick_p50_us": float(np.percentile(comp, 50)),
        "tick_p99_us": float(np.percentile(comp, 99)),
        "sim_rtf": dur / r.wall_s,
        "profile_modified": r.scenario.profile_modified,
        "counters": r.counters,
        "objects": {o.spec.name: {"grasped": o.grasped_at_s is not None,
                                  "held_at_end": o.held,
                                  "p_w_final": [round(x, 4) for x in o.p_w]}
                    for o in r.objects},
    }
