"""Arm trajectories and the torque feed-forward, against closed forms."""

import math

import numpy as np
import pytest

from companion.config.params import CompanionConfig
from companion.control.arm import ArmController
from companion.control.torque_ff import Px4LoopModel, TorqueFeedForward
from companion.dynamics.arm import ArmModel

CFG = CompanionConfig()


@pytest.fixture(scope="module")
def ctl():
    return ArmController(CFG.arm_control, ArmModel(CFG.arm))


@pytest.mark.parametrize("goal", [(0.0, 0.0, 0.0, 0.0), (3.0, 2.0, -1.5, 1.8), (1.6, 0.1, 0, 0)])
def test_moves_respect_limits_start_where_they_are_and_end_on_goal(ctl, goal):
    q0 = (1.5708, 0.0, 0.0, 0.0)
    ctl.go(1.0, goal, q0)
    ts = np.arange(0.99, 1.0 + ctl.move.T + 0.1, 1e-4)
    refs = [ctl.ref(t) for t in ts]
    q = np.array([r.q for r in refs])
    qd = np.array([r.qd for r in refs])
    qdd = np.array([r.qdd for r in refs])
    np.testing.assert_allclose(q[0], q0)
    np.testing.assert_allclose(q[-1], ctl.clip(goal), atol=1e-12)
    assert (np.abs(qd) <= np.array(CFG.arm.qd_max_radps) + 1e-9).all()
    assert (np.abs(qdd) <= np.array(CFG.arm.qdd_max_radps2) + 1e-9).all()
    # one joint is at its speed or acceleration limit: the move is as fast as allowed
    vpk = np.abs(qd).max(axis=0) / np.array(CFG.arm.qd_max_radps)
    apk = np.abs(qdd).max(axis=0) / np.array(CFG.arm.qdd_max_radps2)
    assert max(vpk.max(), apk.max()) == pytest.approx(1.0, abs=1e-3)
    # the derivatives are those of the positions
    np.testing.assert_allclose(np.gradient(q, ts, axis=0)[50:-50], qd[50:-50], atol=1e-3)


def test_goal_beyond_the_limits_is_clipped(ctl):
    ctl.go(0.0, (0.0, 9.0, -9.0, 0.0), (0.0, 0.0, 0.0, 0.0))
    end = ctl.ref(100.0).q
    assert end[1] == CFG.arm.q_max_rad[1] and end[2] == CFG.arm.q_min_rad[2]


def test_tip_goals_through_the_ik(ctl):
    q_now = (1.5708, 0.0, 0.0, 0.0)
    assert ctl.go_tip_b(0.0, (0.02, 0.0, -0.25), q_now)
    q_end = ctl.ref(1e3).q
    tip = ctl.model.tip_pose_b(q_end)[1]
    np.testing.assert_allclose(tip, (0.02, 0.0, -0.25), atol=1e-5)
    before = ctl.move
    assert not ctl.go_tip_b(0.0, (0.0, 0.0, -0.6), q_now)  # beyond the arm's reach
    assert ctl.move is before  # nothing moved


def test_torque_feed_forward_closed_form():
    px4 = Px4LoopModel()
    ff = TorqueFeedForward(px4, rotor_max_thrust_n=11.0)
    G = 2 * (0.330 / 2 / math.sqrt(2)) * 11.0
    assert ff.gain_nm == pytest.approx(G)
    n = (0.0, 0.2, 0.0)  # the arm pitches the vehicle nose down... +y torque
    d0 = ff.update(0.004, n)
    # first response: all of it through PX4's proportional path
    assert d0[1] == pytest.approx(-0.2 / G / (0.15 * 6.5), rel=1e-12)
    assert d0[0] == 0.0 and d0[2] == 0.0
    # then PX4's integrator takes over: exp(-t / T), T = P_r / I_r = 0.75 s
    for _ in range(round(0.75 / 0.004)):
        d = ff.update(0.004, n)
    assert d[1] / d0[1] == pytest.approx(math.exp(-1.0), rel=0.01)
    for _ in range(5000):
        d = ff.update(0.004, n)
    assert abs(d[1]) < 1e-6  # a steady torque costs no steady tilt
    assert ff.integ[1] == pytest.approx(-0.2 / G, rel=1e-6)


def test_torque_feed_forward_is_bounded():
    ff = TorqueFeedForward(Px4LoopModel(max_offset_deg=5.0), rotor_max_thrust_n=11.0)
    d = ff.update(0.004, (30.0, -30.0, 0.0))
    assert abs(d[0]) == pytest.approx(math.radians(5.0)) == abs(d[1])
