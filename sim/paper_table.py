"""The paper's experiments in the simulator, our numbers beside the paper's (section V).

Tip errors are of the pen against its desired curve, in the surface plane (sim/metrics.py);
per scenario the mean and the worst over the seeds. The paper's figures are of the real robot.
"""

from __future__ import annotations

import math

from sim.batch import run_seeds
from sim.scenario import list_scenarios

# the paper's real-robot figures (sim-profile.md, "Reference scenarios"), metres
PAPER = {
    "circle-aerial-90": {"tip_error_avg_m": 0.0086, "tip_error_max_m": 0.0124},
    "circle-terrestrial-90": {"tip_error_avg_m": 0.0039, "tip_error_max_m": 0.0052},
    "letters-icral": {"tip_error_avg_m": 0.00831},
    "grasp-carry-place": {"mission_track_error_avg_m": 0.0225,
                          "mission_track_error_max_m": 0.0652,
                          "arm_moving_track_error_avg_m": 0.0284},
    "circle-incline-60": {"tip_error_max_m": 0.022, "inclination_est_deg": 57.72},
    "circle-incline-30": {"tip_error_max_m": 0.013, "inclination_est_deg": 31.37},
}
KEYS = ("tip_error_avg_m", "tip_error_max_m", "track_error_avg_m", "track_error_max_m",
        "mission_track_error_avg_m", "mission_track_error_max_m",
        "arm_moving_track_error_avg_m")
INCL_KEYS = ("inclination_est_deg", "inclination_err_deg", "inclination_settle_s")


def paper_table(seeds: int, scenarios: list[str] | None = None) -> dict:
    known = set(list_scenarios())
    names = [s for s in (scenarios or PAPER) if s in known]
    table = {}
    for name in names:
        runs = run_seeds(name, list(range(seeds)))
        row: dict = {"paper": PAPER.get(name, {}), "seeds": seeds,
                     "mode_switches": max(r["mode_switches"] for r in runs)}
        for key in KEYS:
            vals = [r[key] for r in runs if key in r and math.isfinite(r[key])]
            if vals and (key.startswith("tip") or key in PAPER.get(name, {})):
                row[key] = {"mean": sum(vals) / len(vals), "worst": max(vals)}
        for key in INCL_KEYS:
            vals = [r[key] for r in runs if key in r and math.isfinite(r[key])]
            if vals and name.startswith("circle-incline"):
                row[key] = {"mean": sum(vals) / len(vals), "worst": max(vals)}
        placed = [r["object_on_box"] for r in runs if "object_on_box" in r]
        if placed:  # on how many seeds the object ended resting on the box's top
            row["object_on_box"] = {"seeds": sum(placed), "all": all(placed)}
        row["failsafes"] = sum(1 for r in runs if r.get("failsafe_hold"))
        table[name] = row
    return table


def format_table(table: dict) -> str:
    lines = [f"{'scenario':24s} {'metric':28s} {'mean':>9s} {'worst':>9s} {'paper':>9s}"]
    for name, row in table.items():
        for key in KEYS:
            if key not in row:
                continue
            paper = row["paper"].get(key)
            p = f"{paper * 100:8.2f}" if paper is not None else "       --"
            lines.append(f"{name:24s} {key[:-2]:28s} {row[key]['mean'] * 100:8.2f} "
                         f"{row[key]['worst'] * 100:8.2f} {p}  cm")
        for key in INCL_KEYS:
            if key in row:
                paper = row["paper"].get(key)
                p = f"{paper:8.2f}" if paper is not None else "       --"
                lines.append(f"{name:24s} {key:28s} {row[key]['mean']:8.2f} "
                             f"{row[key]['worst']:8.2f} {p}")
        if "object_on_box" in row:
            lines.append(f"{name:24s} {'object_on_box':28s} {row['object_on_box']['seeds']:>9d}"
                         f" of {row['seeds']} seeds")
    lines.append(f"({next(iter(table.values()))['seeds'] if table else 0} seeds; paper: the "
                 "real robot; errors in cm, inclinations in deg, settle in s)")
    return "\n".join(lines)
