"""The arm in flight: its wrench compensated, and a grasp from the floor.

Default run: one seed; `slow`: the issue's 10 seeds (worst case against the bounds; the mean
error with compensation at most half the mean without).
"""

import pytest

from companion.app import run_sim
from sim.batch import run_seeds

OFF = ["aerial.compensate_arm=false"]


def test_arm_sweep_compensation_halves_the_error_one_seed():
    on = run_sim("arm-sweep-hover", seed=2).metrics
    off = run_sim("arm-sweep-hover", seed=2, overrides=OFF).metrics
    assert on["track_error_avg_m"] <= 0.5 * off["track_error_avg_m"]
    assert on["track_error_max_m"] <= 0.5 * off["track_error_max_m"]
    assert on["track_error_max_m"] < 0.03


def test_grasp_and_carry_one_seed():
    m = run_sim("grasp-carry-aerial", seed=4).metrics
    obj = m["objects"]["box-30g"]
    assert obj["grasped"] and obj["held_at_end"]
    assert obj["p_w_final"][0] > 2.3  # it came along
    assert m["track_error_avg_m"] < 0.02 and m["track_error_max_m"] < 0.05


@pytest.mark.slow
def test_arm_sweep_ten_seeds():
    on = run_seeds("arm-sweep-hover", list(range(10)))
    off = run_seeds("arm-sweep-hover", list(range(10)), OFF)
    for key in ("track_error_avg_m", "track_error_max_m"):
        mean_on = sum(r[key] for r in on) / 10
        mean_off = sum(r[key] for r in off) / 10
        assert mean_on <= 0.5 * mean_off, key
        assert max(r[key] for r in on) <= 0.5 * min(r[key] for r in off), key


@pytest.mark.slow
def test_grasp_and_carry_ten_seeds():
    for m in run_seeds("grasp-carry-aerial", list(range(10))):
        assert m["objects"]["box-30g"]["grasped"], m["seed"]
        assert m["track_error_avg_m"] < 0.02 and m["track_error_max_m"] < 0.05, m["seed"]
