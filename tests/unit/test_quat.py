"""Quaternion helpers: closed forms, scipy cross-checks, antipodal handling."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from companion.estimation import quat

unit = st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(
    lambda v: sum(c * c for c in v) > 1e-2).map(quat.normalize)
rotvec = st.lists(st.floats(-1.8, 1.8), min_size=3, max_size=3)  # |r| < pi


def scipy_q(q):
    w, x, y, z = q
    return Rotation.from_quat([x, y, z, w])


def test_closed_forms():
    s = math.sqrt(0.5)
    assert quat.exp((0.0, 0.0, math.pi / 2)) == pytest.approx((s, 0.0, 0.0, s), abs=1e-15)
    assert quat.rotate(quat.exp((0.0, 0.0, math.pi / 2)), (1.0, 0.0, 0.0)) == pytest.approx(
        (0.0, 1.0, 0.0), abs=1e-15)
    # roll +90 deg (about x forward) takes body y (left) to world z (up)
    assert quat.rotate(quat.from_euler_zyx(0.0, 0.0, math.pi / 2), (0.0, 1.0, 0.0)) == \
        pytest.approx((0.0, 0.0, 1.0), abs=1e-15)
    assert quat.log(quat.IDENTITY) == (0.0, 0.0, 0.0)
    assert quat.log((0.0, 1.0, 0.0, 0.0)) == pytest.approx((math.pi, 0.0, 0.0))
    # i * j = k
    assert quat.mul((0, 1, 0, 0), (0, 0, 1, 0)) == (0, 0, 0, 1)
    assert quat.to_rotmat(quat.IDENTITY) == (1, 0, 0, 0, 1, 0, 0, 0, 1)


def test_small_angle_series_is_continuous():
    for th in (1e-12, 1e-9, 0.99e-8, 1.01e-8, 1e-6):
        r = (th, -2 * th, 0.5 * th)
        q = quat.exp(r)
        assert quat.norm(q) == pytest.approx(1.0, abs=1e-15)
        assert quat.log(q) == pytest.approx(r, rel=1e-9, abs=1e-30)


@settings(max_examples=200, deadline=None)
@given(unit, unit, st.lists(st.floats(-10, 10), min_size=3, max_size=3))
def test_matches_scipy(a, b, v):
    ref = scipy_q(a) * scipy_q(b)
    ab = quat.mul(a, b)
    assert quat.angle_between(ab, quat.canonical((ref.as_quat()[3], *ref.as_quat()[:3]))) < 1e-7
    assert np.allclose(np.reshape(quat.to_rotmat(a), (3, 3)), scipy_q(a).as_matrix(), atol=1e-12)
    assert np.allclose(quat.rotate(a, v), scipy_q(a).apply(v), atol=1e-10)


@settings(max_examples=200, deadline=None)
@given(rotvec)
def test_exp_log_roundtrip(r):
    assert quat.log(quat.exp(r)) == pytest.approx(r, abs=1e-12)
    assert np.allclose(quat.exp(r), np.roll(Rotation.from_rotvec(r).as_quat(), 1), atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(unit)
def test_antipodal(q):
    neg = tuple(-c for c in q)
    if abs(q[0]) > 1e-6:  # at w = 0 both +pi and -pi about the axis are the shortest
        assert quat.log(neg) == pytest.approx(quat.log(q), abs=1e-9)
    assert quat.angle_between(quat.exp(quat.log(neg)), q) < 1e-7
    assert math.sqrt(sum(c * c for c in quat.log(q))) <= math.pi + 1e-12
    assert quat.angle_between(q, neg) == pytest.approx(0.0, abs=1e-6)
    assert quat.to_rotmat(neg) == pytest.approx(quat.to_rotmat(q), abs=1e-15)
    assert quat.canonical(neg) == pytest.approx(quat.canonical(q), abs=0)
    assert quat.canonical(q)[0] >= 0.0
    # error between q and a measurement handed over with the opposite sign is zero
    err = quat.log(quat.mul(quat.conj(q), neg))
    assert max(abs(c) for c in err) < 1e-6


@settings(max_examples=200, deadline=None)
@given(unit)
def test_rotmat_roundtrip(q):
    m = np.reshape(quat.to_rotmat(q), (3, 3))
    back = quat.from_rotmat(m)
    assert back[0] >= 0.0
    assert quat.angle_between(back, q) < 1e-7


@settings(max_examples=100, deadline=None)
@given(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1))
def test_euler_zyx(yaw, pitch, roll):
    ref = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat()
    assert quat.angle_between(quat.from_euler_zyx(yaw, pitch, roll),
                              (ref[3], ref[0], ref[1], ref[2])) < 1e-7
