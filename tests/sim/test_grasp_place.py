"""Closed loop, the paper's grasp-carry-place (V-A): lift the 30 g object from the floor, carry
it, roll up the 0.5 m box's 90 deg side with it, detach, place it on the top (lockstep, realism
profile). One seed in the default run; `slow`: the issue's 10 seeds, each against the bounds
(track error avg < 2 cm, max < 5 cm; the paper's real robot: 2.25 / 6.52 cm)."""

from __future__ import annotations

import pytest

from sim.batch import run_seeds
from sim.engine import LockstepSim
from sim.metrics import compute
from sim.scenario import load_scenario

SEQUENCE = ["ready", "aerial", "approach", "contact", "terrestrial", "detach", "aerial"]


def test_grasp_roll_up_the_box_and_place_one_seed():
    r = LockstepSim(load_scenario("grasp-carry-place"), 3).run()
    m = compute(r)
    assert [e.mode for e in r.events] == SEQUENCE
    assert not m["profile_modified"]
    # held from before the wheels touched the side until after they left it
    obj = r.objects[0]
    t_of = {e.mode: e.header.stamp_ns * 1e-9 for e in r.events}
    assert obj.grasped_at_s < t_of["approach"] and obj.released_at_s > t_of["detach"]
    # rolled the side up: the body origin 0.2 m higher on the wheels, under the edge
    z_roll = [p[2] for p, mode in zip(r.trace.p_true, r.trace.mode, strict=True)
              if mode == "terrestrial"]
    assert max(z_roll) - min(z_roll) > 0.18 and max(z_roll) < 0.5
    assert m["object_on_box"] and m["objects"]["object-30g"]["support"] == "box-top"
    assert obj.landed_at_s > obj.released_at_s  # dropped the last centimetre
    # the box is two planes, not a solid: check nothing went into it. The wheels (the body
    # origin r_wh = 0.17 m inside their rims) below the top stay in front of the side ...
    low = [p for p in r.trace.p_true if p[2] < 0.5 + 0.17]
    assert max(p[0] for p in low) < 3.0 - 0.17 + 0.005
    # ... and the held object (its base rest_height_m under the grasp point) over the top
    # stays above it
    held = [tip for t, tip in zip(r.trace.t, r.trace.tip_true, strict=True)
            if obj.grasped_at_s <= t < obj.released_at_s and 3.0 - 0.02 <= tip[0] <= 3.5]
    assert held and min(tip[2] for tip in held) - obj.spec.rest_height_m > 0.5
    assert m["mission_track_error_avg_m"] < 0.02 and m["mission_track_error_max_m"] < 0.05
    assert m["arm_moving_s"] > 1.0 and m["arm_moving_track_error_avg_m"] < 0.02


@pytest.mark.slow
def test_grasp_carry_place_ten_seeds():
    for m in run_seeds("grasp-carry-place", list(range(10))):
        assert m["object_on_box"], m["seed"]
        assert not m["failsafe_hold"], m["seed"]
        assert m["mission_track_error_avg_m"] < 0.02, m["seed"]
        assert m["mission_track_error_max_m"] < 0.05, m["seed"]
