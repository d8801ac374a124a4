"""PNG of a simulator run: desired vs actual path (top view and height) and the error over time."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no screen on the robot or in CI
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sim.engine import RunResult  # noqa: E402


def plot_run(r: RunResult, metrics: dict, path: str | Path) -> None:
    a = r.trace.arrays()
    t, p, ref, est = a["t"], a["p_true"], a["p_ref"], a["p_est"]
    fig, ax = plt.subplots(2, 2, figsize=(11, 8))
    name = r.scenario.header.name
    fig.suptitle(f"{name}, seed {r.seed}: track error avg "
                 f"{metrics['track_error_avg_m'] * 100:.2f} cm, max "
                 f"{metrics['track_error_max_m'] * 100:.2f} cm")
    ax[0, 0].plot(ref[:, 0], ref[:, 1], "k--", lw=1, label="desired")
    ax[0, 0].plot(p[:, 0], p[:, 1], lw=1, label="actual (truth)")
    ax[0, 0].set(xlabel="x [m]", ylabel="y [m]", title="top view", aspect="equal")
    ax[0, 0].legend()
    ax[0, 1].plot(t, ref[:, 2], "k--", lw=1, label="desired")
    ax[0, 1].plot(t, p[:, 2], lw=1, label="actual")
    ax[0, 1].set(xlabel="t [s]", ylabel="z [m]", title="height")
    ax[0, 1].legend()
    err = np.linalg.norm(p - ref, axis=1) * 1000
    ax[1, 0].plot(t, err, lw=0.8)
    for t0, t1 in r.occlusions_s:
        ax[1, 0].axvspan(t0, t1, color="tab:red", alpha=0.2)
    ax[1, 0].axvline(r.scenario.header.metrics_from_s, color="gray", ls=":")
    ax[1, 0].set(xlabel="t [s]", ylabel="|p - p_ref| [mm]",
                 title="tracking error (red: mocap occluded)")
    ee = np.linalg.norm(p - est, axis=1) * 1000
    ax[1, 1].plot(t, ee, lw=0.8)
    ax[1, 1].set(xlabel="t [s]", ylabel="|p_est - p| [mm]", title="EKF position error",
                 yscale="log")
    for a_ in ax.flat:
        a_.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
