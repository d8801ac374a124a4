"""Replay: a log's inputs through a fresh pipeline reproduce its outputs bit for bit; a changed
parameter shows up as a difference, with the first one named."""

import pytest

from companion.app import run_sim
from companion.replay import replay

MISSION = ["mission=[{kind: goto, target_w: [0.4, 0.2, 1.1]}, {kind: hover, duration_s: 1}]"]


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    path = tmp_path_factory.mktemp("replay") / "run.mcap"
    run_sim("waypoint-box", 5, MISSION, log_path=path)
    return path


def test_exact_replay_reproduces_every_output(log):
    rep = replay(log)
    assert rep.ticks > 1000 and rep.outputs_compared > 4 * 1000
    assert rep.missing_inputs == 0
    assert rep.mismatches == 0, rep.first
    assert rep.exact


def test_counterfactual_replay_shows_what_moved(log):
    rep = replay(log, ["aerial.kp_pos=[2.0, 2.0, 3.0]"])
    assert not rep.exact and rep.mismatches > 0
    d = rep.first
    assert d.topic == "/out/control" and d.field == "force_w"  # the first thing a gain moves
    assert 0.0 < rep.setpoint_angle_max_deg < 10.0
    assert rep.estimate_pos_diff_max_m == 0.0  # the estimator does not depend on the gains
