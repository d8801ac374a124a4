"""Trajectories respect their limits and are continuous."""

import math

import numpy as np
import pytest

from companion.config.params import ReferenceConfig, Task
from companion.reference.trajectory import Trajectory

LIM = ReferenceConfig(max_speed_mps=0.6, max_accel_mps2=0.2)


def _samples(traj, dt=0.01):
    ts = np.arange(0.0, traj.t_end + 1.0, dt)
    s = [traj.sample(t) for t in ts]
    return ts, np.array([x.p_w for x in s]), np.array([x.v_w for x in s]), \
        np.array([x.a_w for x in s])


@pytest.mark.parametrize("tasks", [
    (Task(kind="goto", target_w=(2.0, 0.0, 1.0)), Task(kind="goto", target_w=(2.0, 2.0, 1.5))),
    (Task(kind="goto", target_w=(0.3, 0.0, 1.0)),),  # too short to reach cruise: a triangle
    (Task(kind="circle", center_w=(0.0, 0.0, 1.0), radius_m=0.15, axis_w=(1.0, 0.0, 0.0),
          speed_mps=0.1),),
])
def test_limits_and_continuity(tasks):
    traj = Trajectory(tasks, LIM, (0.0, 0.0, 1.0))
    ts, p, v, a = _samples(traj)
    assert np.linalg.norm(v, axis=1).max() <= 0.6 + 1e-9
    assert np.linalg.norm(a, axis=1).max() <= 0.2 + 1e-9
    assert np.abs(np.diff(p, axis=0)).max() <= 0.6 * 0.01 + 1e-9  # no jumps
    # velocity is the derivative of position, acceleration that of velocity
    np.testing.assert_allclose(np.gradient(p, ts, axis=0)[5:-5], v[5:-5], atol=3e-3)
    np.testing.assert_allclose(traj.sample(traj.t_end + 5).v_w, (0, 0, 0))


def test_goto_ends_exactly_at_target():
    traj = Trajectory((Task(kind="goto", target_w=(1.0, -2.0, 3.0)),), LIM, (0.0, 0.0, 1.0))
    np.testing.assert_allclose(traj.sample(traj.t_end).p_w, (1.0, -2.0, 3.0), atol=1e-12)
    d = math.dist((0, 0, 1), (1, -2, 3))
    assert traj.t_end == pytest.approx(d / 0.6 + 0.6 / 0.2)  # trapezoid duration


def test_circle_radius_and_plane():
    c = (0.5, 0.0, 1.2)
    traj = Trajectory((Task(kind="circle", center_w=c, radius_m=0.15, axis_w=(1.0, 0.0, 0.0),
                            speed_mps=0.1),), LIM, (0.5, 0.15, 1.2))
    _, p, _, _ = _samples(traj)
    tail = p[-int(traj.t_end * 50):]
    np.testing.assert_allclose(np.linalg.norm(tail - c, axis=1), 0.15, atol=1e-9)
    np.testing.assert_allclose(tail[:, 0], 0.5, atol=1e-12)  # in the plane x = 0.5
