"""Float quaternion helpers against closed forms and scipy."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from companion.dynamics.frames import (
    attitude_from_thrust_axis,
    qangle,
    qexp,
    qfrom_rotmat,
    qlog,
    qmul,
    qrotate,
    rotmat,
    yaw_of,
)

angles = st.floats(-3.0, 3.0)


def _scipy(q):
    w, x, y, z = q
    return Rotation.from_quat([x, y, z, w])


@given(angles, angles, angles, angles, angles, angles)
def test_rotation_algebra_matches_scipy(a, b, c, d, e, f):
    q1, q2 = qexp(a, b, c), qexp(d, e, f)
    v = (0.3, -1.2, 2.0)
    np.testing.assert_allclose(qrotate(q1, v), _scipy(q1).apply(v), atol=1e-12)
    np.testing.assert_allclose(rotmat(qmul(q1, q2)), (_scipy(q1) * _scipy(q2)).as_matrix(),
                               atol=1e-12)
    assert qangle(qfrom_rotmat(rotmat(q1)), q1) < 1e-6
    np.testing.assert_allclose(qlog(q1), _scipy(q1).as_rotvec(), atol=1e-9)


def test_antipodal_quaternions_are_the_same_attitude():
    q = qexp(0.1, -0.2, 0.3)
    neg = tuple(-x for x in q)
    assert qangle(q, neg) == pytest.approx(0.0, abs=1e-7)
    np.testing.assert_allclose(qlog(neg), qlog(q), atol=1e-12)


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5, math.pi])
def test_attitude_from_thrust_axis_level_is_pure_yaw(yaw):
    q = attitude_from_thrust_axis((0.0, 0.0, 5.0), yaw)
    assert qangle(q, (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))) < 1e-9


@given(st.floats(-0.8, 0.8), st.floats(-0.8, 0.8), st.floats(-3.1, 3.1))
def test_attitude_from_thrust_axis_points_z_and_keeps_heading(fx, fy, yaw):
    z = (fx, fy, 1.0)
    q = attitude_from_thrust_axis(z, yaw)
    zb = qrotate(q, (0.0, 0.0, 1.0))
    n = math.sqrt(fx * fx + fy * fy + 1.0)
    np.testing.assert_allclose(zb, (fx / n, fy / n, 1.0 / n), atol=1e-12)
    # body x lies in the vertical plane of the heading
    xb = qrotate(q, (1.0, 0.0, 0.0))
    assert abs(-math.sin(yaw) * xb[0] + math.cos(yaw) * xb[1]) < 1e-9
    assert abs(yaw_of(q) - yaw) < 1e-9 or abs(abs(yaw_of(q) - yaw) - 2 * math.pi) < 1e-9
