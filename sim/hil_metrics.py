"""Track error of a HIL dry run: the companion's logged reference against the simulator's truth.

Both sides stamp with the same monotonic clock (one machine), so the truth, recorded by
`sim serve --truth`, is interpolated at each logged control tick. Scored as in the lockstep
metrics: ticks in aerial mode from `from_s` after the mission started.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from companion.logging.reader import read_log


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


def skip_unless_real_time(truth_path: str | Path, max_skipped_frac: float = 0.01) -> None:
    """A dry run means something only if the simulator kept real time: on a starved host it
    skips physics steps (the plant jumps, the IMU stream has holes) and the companion flies a
    different, broken plant. Then the test is skipped, saying so; the service's own lateness
    is not excused by this (it shows in its overruns and track errors, not in the sim's skips).
    """
    import pytest

    tr = np.load(truth_path)
    steps, skipped = int(tr["steps"]), int(tr["skipped_steps"])
    if skipped > max_skipped_frac * max(1, steps):
        pytest.skip(f"host too loaded: sim serve skipped {skipped} of {steps} physics steps "
                    f"({100 * skipped / max(1, steps):.1f} %), not a real-time run")
