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
from sim.world import on_plane


def tip_errors(r: RunResult) -> dict:
    """The drawing's error at the pen: on each drawing task's ticks (the tip has a reference and
    a controller draws), the distance in the surface plane from the true tip to the desired
    curve (the task's reference polyline, point to segment, searched within 1 s of the tick)."""
    a = r.trace.arrays()
    comp = r.scenario.companion
    # judged in the true plane (the companion may only have a prior of it)
    normals = {s.name: plane_normal(s.inclination_deg, s.azimuth_deg) for s in comp.surfaces}
    normals |= {p.name: plane_normal(p.inclination_deg, p.azimuth_deg)
                for p in r.scenario.profile.planes}
    modes = np.asarray(r.trace.mode)
    tasks = a["task"]
    drawing = np.isfinite(a["tip_ref"][:, 0]) & np.isin(modes, ("aerial", "terrestrial"))
    errs, contact = [], []
    for k in np.unique(tasks[drawing]):
        sel = np.flatnonzero(drawing & (tasks == k))
        n = normals[comp.mission[k].surface]
        errs.extend(curve_errors(a["tip_ref"][sel], a["tip_true"][sel], n))
        contact.extend(a["pen_force_n"][sel] > 0.0)
    if not errs:
        return {}
    e = np.asarray(errs)
    planned = sum(1 for t in comp.mission if t.tip)
    return {"tip_error_avg_m": float(e.mean()), "tip_error_max_m": float(e.max()),
            "strokes_planned": planned,
            "strokes_drawn": int(len(np.unique(tasks[drawing]))),
            "pen_contact_frac": float(np.mean(contact)),
            "drawing_s": len(e) / comp.tick_hz}


def curve_errors(ref: np.ndarray, tip: np.ndarray, n: np.ndarray, w: int = 250) -> list[float]:
    """Per tick, the distance in the plane of normal n from the tip to the reference polyline
    (point to segment, over the `w` ticks either side)."""
    P = np.eye(3) - np.outer(n, n)  # onto the surface plane
    ref, tip = ref @ P, tip @ P
    errs = []
    for j in range(len(ref)):
        lo, hi = max(0, j - w), min(len(ref), j + w)
        seg0, seg1 = ref[lo:hi - 1], ref[lo + 1:hi]
        if len(seg0) == 0:
            errs.append(float(np.linalg.norm(tip[j] - ref[j])))
            continue
        d = seg1 - seg0
        L2 = np.maximum(np.einsum("ij,ij->i", d, d), 1e-18)
        u = np.clip(np.einsum("ij,ij->i", tip[j] - seg0, d) / L2, 0.0, 1.0)
        errs.append(float(np.min(np.linalg.norm(seg0 + u[:, None] * d - tip[j], axis=1))))
    return errs


def inclination(r: RunResult) -> dict:
    """The MHE's inclination against the truth plane's, on the first contact: the error (RMS
    of the running estimate from 0.5 s after contact to leaving, rolling and the pen's and
    wheels' friction included), the estimate as the vehicle starts rolling and its error (what
    a surface of unknown inclination is planned on), and the time from contact until it first
    comes within 2 deg."""
    a = r.trace.arrays()
    modes = np.asarray(r.trace.mode)
    on = np.isin(modes, ("contact", "terrestrial"))
    if not on.any():
        return {}
    i0 = int(np.argmax(on))
    i1 = i0 + int(np.argmin(on[i0:])) if not on[i0:].all() else len(on)
    task = r.scenario.companion.mission[int(a["task"][i0])]
    planes = {p.name: p for p in r.scenario.profile.planes}
    plane = planes.get(task.surface)
    if plane is None:
        return {}
    true = plane.inclination_deg
    t, est = a["t"][i0:i1], np.degrees(a["incl_est"][i0:i1])
    err = np.abs(est - true)
    ok = np.isfinite(err)
    if not ok.any():
        return {"inclination_true_deg": true, "inclination_est_deg": math.nan}
    late = ok & (t >= t[0] + 0.5)
    good = np.flatnonzero(ok & (err <= 2.0))
    settle = float(t[good[0]] - t[0]) if len(good) else math.nan
    # the estimate as the surface was settled on (what an unknown surface's plan takes)
    roll = np.flatnonzero(modes[i0:i1] == "terrestrial")
    at = roll[0] - 1 if len(roll) and roll[0] > 0 and np.isfinite(est[roll[0] - 1]) else (
        np.flatnonzero(ok)[-1])
    rms = float(np.sqrt(np.mean(err[late] ** 2))) if late.any() else math.nan
    return {"inclination_true_deg": true, "inclination_est_deg": float(est[at]),
            "inclination_err_deg": rms, "inclination_rms_deg": rms,
            "inclination_adopted_err_deg": float(err[at]),
            "inclination_settle_s": settle}


# the modes in which a controller flies the mission's reference (not waiting, not a failsafe)
MISSION_MODES = ("aerial", "approach", "contact", "terrestrial", "detach")
ARM_MOVING_RADPS = 0.05  # a joint faster than this: the arm is moving


def mission_errors(r: RunResult) -> dict:
    """The paper's track error of a whole mission (V-A): the true body origin against its
    reference on every tick from `metrics_from_s` on in which a controller flies the mission,
    in the air and on surfaces alike (the approach, the settle on contact and the detach
    included), and the same over the ticks in which the arm moves. Only for scenarios that
    attach to a surface or grasp an object (elsewhere track_error_* says it all)."""
    sc = r.scenario
    if not (r.objects or any(t.kind == "attach" for t in sc.companion.mission)):
        return {}
    a = r.trace.arrays()
    modes = np.asarray(r.trace.mode)
    sel = (a["t"] >= sc.header.metrics_from_s) & np.isin(modes, MISSION_MODES)
    err = np.linalg.norm(a["p_true"] - a["p_ref"], axis=1)
    out = {}
    if sel.any():
        out |= {"mission_track_error_avg_m": float(err[sel].mean()),
                "mission_track_error_max_m": float(err[sel].max()),
                # the body's top speed (the reference's limit is reference.max_speed_mps)
                "mission_speed_max_mps": float(np.linalg.norm(a["v_true"][sel], axis=1).max())}
    moving = sel & (a["arm_speed"] > ARM_MOVING_RADPS)
    if moving.any():
        out |= {"arm_moving_track_error_avg_m": float(err[moving].mean()),
                "arm_moving_s": float(moving.sum() / sc.companion.tick_hz)}
    return out


def objects(r: RunResult) -> dict:
    """Where each object ended, and for those the scenario wants placed (`place_on`), whether
    it rests inside that plane's face: `object_on_box`."""
    planes = {p.name: p for p in r.scenario.profile.planes}
    out = {"objects": {o.spec.name: {"grasped": o.grasped_at_s is not None,
                                     "held_at_end": o.held,
                                     "state": o.state, "support": o.support,
                                     "p_w_final": [round(x, 4) for x in o.p_w]}
                       for o in r.objects}}
    placed = [o for o in r.objects if o.spec.place_on]
    if placed:
        out["object_on_box"] = all(o.spec.place_on in planes
                                   and on_plane(o, planes[o.spec.place_on]) for o in placed)
    return out


def plane_normal(incl_deg: float, az_deg: float) -> np.ndarray:
    g, z = math.radians(incl_deg), math.radians(az_deg)
    return np.array([math.sin(g) * math.cos(z), math.sin(g) * math.sin(z), math.cos(g)])


def compute(r: RunResult) -> dict:
    a = r.trace.arrays()
    t = a["t"]
    modes = np.asarray(r.trace.mode)
    scored = (t >= r.scenario.header.metrics_from_s) & (modes == "aerial")
    err = np.linalg.norm(a["p_true"] - a["p_ref"], axis=1)[scored]
    rolling = (t >= r.scenario.header.metrics_from_s) & (modes == "terrestrial")
    err_r = np.linalg.norm(a["p_true"] - a["p_ref"], axis=1)[rolling]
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

    return tip_errors(r) | inclination(r) | mission_errors(r) | objects(r) | {
        "scenario": r.scenario.header.name,
        "seed": r.seed,
        "duration_s": dur,
        "track_error_avg_m": float(err.mean()) if len(err) else math.nan,
        "track_error_max_m": float(err.max()) if len(err) else math.nan,
        "track_error_rms_m": rms(err),
        # the vehicle's own tracking while rolling on a surface (terrestrial mode)
        "surface_track_error_avg_m": float(err_r.mean()) if len(err_r) else math.nan,
        "surface_track_error_max_m": float(err_r.max()) if len(err_r) else math.nan,
        "failsafe_hold": bool(np.any(modes == "failsafe_hold")),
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
    }
