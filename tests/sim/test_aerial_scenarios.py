"""Closed-loop scenarios in the lockstep simulator, on the realism profile, with metric bounds.

The default run flies one seed of each; the `slow` mark flies the issue's 10 seeds and checks
the worst one. Bounds are the acceptance figures of the foundation issue.
"""

import pytest

from companion.app import run_sim
from sim.batch import run_seeds

HOVER_BOUNDS = {
    "track_error_rms_m": 0.003,
    "ekf_pos_rmse_m": 0.001,
    "ekf_vel_rmse_mps": 0.01,
    "ekf_att_rmse_deg": 0.3,
    "occlusion_drift_m": 0.02,
}
BOX_BOUNDS = {"track_error_avg_m": 0.02, "track_error_max_m": 0.05}


def _check(m, bounds):
    for key, bound in bounds.items():
        assert m[key] < bound, f"{m['scenario']} seed {m['seed']}: {key} {m[key]} >= {bound}"


def test_nominal_hover_one_seed():
    m = run_sim("nominal-hover", seed=3).metrics
    _check(m, HOVER_BOUNDS)
    assert m["occlusions"] == 1  # the profile's occlusion happened inside the scored window
    assert m["mode_switches"] == 2 and not m["fcu_offboard_failsafe"]  # ready, aerial


def test_waypoint_box_one_seed():
    m = run_sim("waypoint-box", seed=5).metrics
    _check(m, BOX_BOUNDS)


@pytest.mark.slow
@pytest.mark.parametrize("scenario, bounds", [("nominal-hover", HOVER_BOUNDS),
                                              ("waypoint-box", BOX_BOUNDS)])
def test_ten_seeds_worst_case(scenario, bounds):
    runs = run_seeds(scenario, list(range(10)))
    for m in runs:
        _check(m, bounds)
