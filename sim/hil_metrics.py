"""Track and tip errors of a HIL dry run: the companion's logged reference against the simulator's
truth.

Both sides stamp with the same monotonic clock (one machine), so the truth, recorded by
`sim serve --truth`, is interpolated at each logged control tick. Scored as in the lockstep
metrics: ticks in aerial mode from `from_s` after the mission started.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from companion.logging.reader import read_log
from sim.metrics import curve_errors, plane_normal


def hil_track_error(log_path: str | Path, truth_path: str | Path, from_s: float) -> dict:
    t_ref, p_ref = [], []
    for _topic, _t, msg in read_log(Path(log_path), topics={"/out/control"}):
        if msg.mode == "aerial":
            t_ref.append(msg.header.stamp_ns)
            p_ref.append(msg.p_ref_w)
    if not t_ref:
        raise ValueError(f"{log_path}: no aerial control ticks logged")
    t_ref = np.asarray(t_ref, dtype=np.int64)
    p_ref = np.asarray(p_ref)
    truth = np.load(truth_path)
    tt, pt = truth["t_ns"], truth["p_w"]
    scored = (t_ref >= t_ref[0] + round(from_s * 1e9)) & (t_ref <= tt[-1])
    if not scored.any():
        raise ValueError(f"{log_path}: no aerial tick {from_s} s after the mission started")
    t_s = t_ref[scored]
    p_true = np.column_stack([np.interp(t_s, tt, pt[:, i]) for i in range(3)])
    err = np.linalg.norm(p_true - p_ref[scored], axis=1)
    return {"track_error_avg_m": float(err.mean()), "track_error_max_m": float(err.max()),
            "ticks_scored": int(scored.sum()), "sim_skipped_steps": int(truth["skipped_steps"])}


def hil_tip_error(log_path: str | Path, truth_path: str | Path, planes) -> dict:
    """The drawing's error at the pen, as the lockstep metric (`sim.metrics.tip_errors`): on
    the logged ticks with a tip reference in aerial or terrestrial mode, the distance in the
    true plane from the true tip (`sim serve --truth`, interpolated at the tick) to the
    reference polyline. `planes`: the scenario's true planes (`profile.planes`); each run of
    drawing ticks is judged in the one its reference lies on."""
    t, ref = [], []
    for _topic, _t, msg in read_log(Path(log_path), topics={"/out/control"}):
        t.append(msg.header.stamp_ns)
        ok = msg.mode in ("aerial", "terrestrial") and np.isfinite(msg.tip_ref_w[0])
        ref.append(msg.tip_ref_w if ok else (np.nan,) * 3)
    t, ref = np.asarray(t, dtype=np.int64), np.asarray(ref, dtype=float)
    truth = np.load(truth_path)
    tt, tip_w = truth["t_ns"], truth["tip_w"]
    drawing = np.isfinite(ref[:, 0]) & (t <= tt[-1])
    if not drawing.any():
        raise ValueError(f"{log_path}: no drawing tick logged")
    tip = np.column_stack([np.interp(t, tt, tip_w[:, i]) for i in range(3)])
    edges = np.flatnonzero(np.diff(np.concatenate(([0], drawing.astype(int), [0]))))
    errs = []
    for a, b in zip(edges[::2], edges[1::2], strict=True):  # each run of drawing ticks
        mid = ref[a:b].mean(axis=0)
        pl = min(planes, key=lambda p: abs(float(np.dot(
            mid - p.point_w, plane_normal(p.inclination_deg, p.azimuth_deg)))))
        errs.extend(curve_errors(ref[a:b], tip[a:b],
                                 plane_normal(pl.inclination_deg, pl.azimuth_deg)))
    e = np.asarray(errs)
    return {"tip_error_avg_m": float(e.mean()), "tip_error_max_m": float(e.max()),
            "drawing_ticks": len(e), "sim_skipped_steps": int(truth["skipped_steps"])}


def host_starved(truth_path: str | Path, log_path: str | Path | None = None,
                 max_skipped_frac: float = 0.01, max_lag_ns: int | None = None) -> str | None:
    """Why a dry run does not show the software in real time on this host, or None.

    The simulator skipped physics steps (the plant jumps, the IMU stream has holes); with
    `max_lag_ns`, it lagged behind the wall clock by more than that (its IMU and mocap then
    reach the companion late, as from a PX4 that stalled), or, with `log_path` too, the IMU
    reached the service more than that after its sample time (a starved scheduler). The
    service's own lateness is not excused by this: it shows in its overruns and errors."""
    tr = np.load(truth_path)
    steps, skipped = int(tr["steps"]), int(tr["skipped_steps"])
    if skipped > max_skipped_frac * max(1, steps):
        return (f"sim serve skipped {skipped} of {steps} physics steps "
                f"({100 * skipped / max(1, steps):.1f} %)")
    if max_lag_ns is None:
        return None
    lag = int(tr["lag_max_ns"]) if "lag_max_ns" in tr.files else 0
    if lag > max_lag_ns:
        return f"sim serve's plant lagged the wall clock by {lag * 1e-6:.0f} ms"
    if log_path is not None:
        late = max((m.header.recv_ns - m.header.stamp_ns
                    for _t, _s, m in read_log(Path(log_path), topics={"/in/imu"})), default=0)
        if late > max_lag_ns:
            return f"an IMU sample reached the service {late * 1e-6:.0f} ms after it was taken"
    return None


def skip_unless_real_time(truth_path: str | Path, max_skipped_frac: float = 0.01, *,
                          log_path: str | Path | None = None,
                          max_lag_ns: int | None = None) -> None:
    """A dry run means something only if the simulator kept real time: on a starved host it
    skips physics steps (or lags, `host_starved`) and the companion flies a different, broken
    plant. Then the test is skipped, saying so."""
    import pytest

    why = host_starved(truth_path, log_path, max_skipped_frac, max_lag_ns)
    if why is not None:
        pytest.skip(f"host too loaded: {why}, not a real-time run")
