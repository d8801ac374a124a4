"""ENU/FLU <-> NED/FRD conversions of the PX4 adapter, checked against rotation matrices."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.adapters.px4 import frames as F
from companion.dynamics.frames import qangle, qexp, qmul, qrotate, rotmat

S = math.sqrt(0.5)
M_NED_ENU = ((0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, -1.0))
M_FRD_FLU = ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0))

finite = st.floats(-10.0, 10.0, allow_nan=False)
vec = st.tuples(finite, finite, finite)


def mat_vec(m, v):
    return tuple(sum(m[i][k] * v[k] for k in range(3)) for i in range(3))


@st.composite
def quats(draw):
    q = draw(st.tuples(finite, finite, finite, finite))
    n = math.sqrt(sum(c * c for c in q))
    if n < 1e-3:
        return (1.0, 0.0, 0.0, 0.0)
    return tuple(c / n for c in q)


def close(a, b, tol=1e-9):
    return all(abs(x - y) <= tol for x, y in zip(a, b, strict=True))


def test_vectors_known_values():
    assert F.ned_from_enu((1.0, 2.0, 3.0)) == (2.0, 1.0, -3.0)  # east 1, north 2, up 3
    assert F.frd_from_flu((1.0, 2.0, 3.0)) == (1.0, -2.0, -3.0)
    assert F.frd_local((1.0, 2.0, 3.0)) == (1.0, -2.0, -3.0)


@given(vec)
def test_vector_maps_are_their_own_inverse(v):
    assert F.enu_from_ned(F.ned_from_enu(v)) == v
    assert F.flu_from_frd(F.frd_from_flu(v)) == v


def test_level_facing_east_is_yaw_90_in_ned():
    # our identity: body x along world x = east; PX4: heading 90 deg (east), level
    q = F.q_ned_frd_from_enu_flu((1.0, 0.0, 0.0, 0.0))
    assert close(q, (S, 0.0, 0.0, S))
    # facing north in ENU (yaw +90 about up) is PX4's identity
    q = F.q_ned_frd_from_enu_flu((S, 0.0, 0.0, S))
    assert close(q, (1.0, 0.0, 0.0, 0.0))


def test_nose_up_pitch_keeps_its_sign():
    # PX4: heading north, pitch +10 deg (nose up) = +10 deg about FRD y (right wing)
    th = math.radians(10.0)
    q_px4 = (math.cos(th / 2), 0.0, math.sin(th / 2), 0.0)
    # ours: heading north = yaw 90 about z up, then nose up = -10 deg about FLU y (left)
    q_ours = qmul((S, 0.0, 0.0, S), (math.cos(-th / 2), 0.0, math.sin(-th / 2), 0.0))
    assert qangle(F.q_ned_frd_from_enu_flu(q_ours), q_px4) < 1e-12
    # the nose (body x) points up in both
    assert qrotate(q_ours, (1.0, 0.0, 0.0))[2] > 0.17
    assert qrotate(q_px4, (1.0, 0.0, 0.0))[2] < -0.17  # NED z is down


@given(quats())
def test_quaternion_matches_the_matrix_composition(q):
    r_ned_frd = rotmat(F.q_ned_frd_from_enu_flu(q))
    r = rotmat(q)
    # M_ned_enu R M_flu_frd
    want = tuple(tuple(sum(M_NED_ENU[i][a] * r[a][b] * M_FRD_FLU[b][j]
                           for a in range(3) for b in range(3)) for j in range(3))
                 for i in range(3))
    for i in range(3):
        assert close(r_ned_frd[i], want[i], 1e-9)


@given(quats(), vec)
def test_rotating_a_body_vector_commutes_with_the_conversion(q, v):
    # a body vector rotated into the world, then converted == converted, then rotated
    lhs = F.ned_from_enu(qrotate(q, v))
    rhs = qrotate(F.q_ned_frd_from_enu_flu(q), F.frd_from_flu(v))
    assert close(lhs, rhs, 1e-8)


@given(quats())
def test_antipodal_quaternions_give_the_same_answer(q):
    neg = (-q[0], -q[1], -q[2], -q[3])
    a, b = F.q_ned_frd_from_enu_flu(q), F.q_ned_frd_from_enu_flu(neg)
    assert close(a, b, 1e-12)
    assert a[0] >= 0.0
    assert next(c for c in a if c != 0.0) > 0.0
    a, b = F.q_enu_flu_frd_frd(q), F.q_enu_flu_frd_frd(neg)
    assert close(a, b, 1e-12)


@given(quats())
def test_round_trip_is_the_same_rotation(q):
    back = F.q_enu_flu_from_ned_frd(F.q_ned_frd_from_enu_flu(q))
    assert qangle(back, q) < 1e-7
    back = F.q_enu_flu_frd_frd(F.q_enu_flu_frd_frd(q))
    assert qangle(back, q) < 1e-7


@pytest.mark.parametrize("q", [(0.0, 0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0),
                               (0.0, S, S, 0.0), (S, 0.0, 0.0, -S)])
def test_half_turns_have_one_representation(q):
    # w = 0 in the input or the output: "w >= 0" alone would keep both signs
    neg = tuple(-c for c in q)
    for f in (F.q_ned_frd_from_enu_flu, F.q_enu_flu_frd_frd):
        assert f(q) == f(neg)
    assert F.q_ned_frd_from_enu_flu((0.0, 0.0, 0.0, 1.0)) == (S, 0.0, 0.0, -S)


@given(quats(), vec)
def test_local_frd_quaternion_matches_its_vector_map(q, v):
    lhs = F.frd_local(qrotate(q, v))
    rhs = qrotate(F.q_enu_flu_frd_frd(q), F.frd_from_flu(v))
    assert close(lhs, rhs, 1e-8)


def test_small_rotation_about_up_is_about_down_in_ned():
    q = qmul((S, 0.0, 0.0, S), qexp(0.0, 0.0, 0.1))  # north, then yaw left 0.1 rad
    q_ned = F.q_ned_frd_from_enu_flu(q)
    # PX4 yaw = heading from north, clockwise positive: turning left is negative
    yaw = math.atan2(2 * (q_ned[0] * q_ned[3] + q_ned[1] * q_ned[2]),
                     1 - 2 * (q_ned[2] ** 2 + q_ned[3] ** 2))
    assert abs(yaw + 0.1) < 1e-12
