"""Real-time factor of the lockstep simulator with the full companion pipeline in the loop.

    python benchmarks/sim.py [--json] [--seconds 10] [--repeats 3]

`sim_rtf`: simulated seconds per wall second of a `nominal-hover` run (1 kHz physics, PX4 inner
loops at 400 Hz, sensors, the companion's 250 Hz tick with EKF and controller), without a log;
`sim_rtf_logged` the same with the MCAP log written. Peer in the same run: RotorPy 3.0's own
10 s hover with its SE3 controller at its default settings (`Environment(..., sim_rate=100)`),
which is the field's reference Python quadrotor simulator. The best of `--repeats` runs of each
is taken (the machine is shared; the best run is the least disturbed); the runs alternate, ours
then RotorPy's, so a load that comes and goes weighs on both alike, and the medians and their
ratio are reported beside the best. Goals: sim_rtf >= 20 and ratio_vs_rotorpy >= 5.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _common import emit  # noqa: E402

from companion.app import run_sim  # noqa: E402
from sim.engine import LockstepSim  # noqa: E402
from sim.scenario import load_scenario  # noqa: E402


def ours(seconds: float) -> float:
    sc = load_scenario("nominal-hover")
    sc = dataclasses.replace(sc, header=dataclasses.replace(sc.header, duration_s=seconds))
    r = LockstepSim(sc, seed=0).run()
    return seconds / r.wall_s


def ours_logged(seconds: float) -> float:
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        run_sim("nominal-hover", 0, [f"mission=[{{kind: hover, duration_s: {seconds}}}]"],
                log_path=Path(d) / "b.mcap")
        return 30.0 / (time.perf_counter() - t0)  # the scenario's 30 s, log closed included


def rotorpy(seconds: float) -> float:
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.environments import Environment
    from rotorpy.trajectories.hover_traj import HoverTraj
    from rotorpy.vehicles.crazyflie_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor

    env = Environment(vehicle=Multirotor(quad_params), controller=SE3Control(quad_params),
                      trajectory=HoverTraj())
    t0 = time.perf_counter()
    env.run(t_final=seconds, plot=False, animate_bool=False, verbose=False)
    return seconds / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    ours_runs, rp_runs = [], []
    for _ in range(a.repeats):
        ours_runs.append(ours(a.seconds))
        rp_runs.append(rotorpy(a.seconds))
    logged = ours_logged(a.seconds)
    med, rp_med = statistics.median(ours_runs), statistics.median(rp_runs)
    res = {
        "sim_rtf": max(ours_runs), "sim_rtf_median": med,
        "sim_rtf_logged": logged,
        "rotorpy_rtf": max(rp_runs), "rotorpy_rtf_median": rp_med,
        "ratio_vs_rotorpy": max(ours_runs) / max(rp_runs),
        "ratio_vs_rotorpy_median": med / rp_med,
        "seconds": a.seconds, "repeats": a.repeats,
    }
    emit(res, a.json)


if __name__ == "__main__":
    main()
