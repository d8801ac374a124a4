"""Quaternion helpers of companion.dynamics.frames: closed forms, scipy checks, antipodes."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from companion.dynamics import frames as quat

unit = st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(
    lambda v: sum(c * c for c in v) > 1e-2).map(quat.qnormalize)
rotvec = st.lists(st.floats(-1.8, 1.8), min_size=3, max_size=3)  # |r| < pi


def scipy_q(q):
    w, x, y, z = q
    return Rotation.from_quat([x, y, z, w])


def test_closed_forms():
    s = math.sqrt(0.5)
    assert quat.qexp(*(0.0, 0.0, math.pi / 2)) == pytest.approx((s, 0.0, 0.0, s), abs=1e-15)
    assert quat.qrotate(quat.qexp(*(0.0, 0.0, math.pi / 2)), (1.0, 0.0, 0.0)) == pytest.approx(
        (0.0, 1.0, 0.0), abs=1e-15)
    # roll +90 deg (about x forward) takes body y (left) to world z (up)
    assert quat.qrotate(quat.qfrom_euler_zyx(0.0, 0.0, math.pi / 2), (0.0, 1.0, 0.0)) == \
        pytest.approx((0.0, 0.0, 1.0), abs=1e-15)
    assert quat.qlog(quat.Q_IDENTITY) == (0.0, 0.0, 0.0)
    assert quat.qlog((0.0, 1.0, 0.0, 0.0)) == pytest.approx((math.pi, 0.0, 0.0))
    # i * j = k
    assert quat.qmul((0, 1, 0, 0), (0, 0, 1, 0)) == (0, 0, 0, 1)
    assert quat.rotmat(quat.Q_IDENTITY) == ((1, 0, 0), (0, 1, 0), (0, 0, 1))


def test_small_angle_series_is_continuous():
    for th in (1e-12, 1e-9, 0.99e-8, 1.01e-8, 1e-6):
        r = (th, -2 * th, 0.5 * th)
        q = quat.qexp(*r)
        assert quat.qnorm(q) == pytest.approx(1.0, abs=1e-15)
        assert quat.qlog(q) == pytest.approx(r, rel=1e-9, abs=1e-30)


@settings(max_examples=200, deadline=None)
@given(unit, unit, st.lists(st.floats(-10, 10), min_size=3, max_size=3))
def test_matches_scipy(a, b, v):
    ref = scipy_q(a) * scipy_q(b)
    ab = quat.qmul(a, b)
    assert quat.qangle(ab, quat.qcanonical((ref.as_quat()[3], *ref.as_quat()[:3]))) < 1e-7
    assert np.allclose(np.array(quat.rotmat(a)), scipy_q(a).as_matrix(), atol=1e-12)
    assert np.allclose(quat.qrotate(a, v), scipy_q(a).apply(v), atol=1e-10)


@settings(max_examples=200, deadline=None)
@given(rotvec)
def test_exp_log_roundtrip(r):
    assert quat.qlog(quat.qexp(*r)) == pytest.approx(r, abs=1e-12)
    assert np.allclose(quat.qexp(*r), np.roll(Rotation.from_rotvec(r).as_quat(), 1), atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(unit)
def test_antipodal(q):
    neg = tuple(-c for c in q)
    if abs(q[0]) > 1e-6:  # at w = 0 both +pi and -pi about the axis are the shortest
        assert quat.qlog(neg) == pytest.approx(quat.qlog(q), abs=1e-9)
    assert quat.qangle(quat.qexp(*quat.qlog(neg)), q) < 1e-7
    assert math.sqrt(sum(c * c for c in quat.qlog(q))) <= math.pi + 1e-12
    assert quat.qangle(q, neg) == pytest.approx(0.0, abs=1e-6)
    assert np.allclose(quat.rotmat(neg), quat.rotmat(q), rtol=0, atol=1e-15)
    assert quat.qcanonical(neg) == pytest.approx(quat.qcanonical(q), abs=0)
    assert quat.qcanonical(q)[0] >= 0.0
    # error between q and a measurement handed over with the opposite sign is zero
    err = quat.qlog(quat.qmul(quat.qconj(q), neg))
    assert max(abs(c) for c in err) < 1e-6


@settings(max_examples=200, deadline=None)
@given(unit)
def test_rotmat_roundtrip(q):
    m = np.array(quat.rotmat(q))
    back = quat.qfrom_rotmat(m)
    assert back[0] >= 0.0
    assert quat.qangle(back, q) < 1e-7


@settings(max_examples=100, deadline=None)
@given(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1))
def test_euler_zyx(yaw, pitch, roll):
    ref = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat()
    assert quat.qangle(quat.qfrom_euler_zyx(yaw, pitch, roll),
                              (ref[3], ref[0], ref[1], ref[2])) < 1e-7
