"""Rolling-frame kinematics (eqs. 2-5) against an independent construction of wheel contact.

The reference here does not use companion.dynamics.rolling's frames: the plane comes from
scipy rotations (n = R_z(az) R_y(gamma) e_z, uphill = -R_z(az) R_y(gamma) e_x), the heading by
Rodrigues about n, and contact is checked on the wheels themselves: two discs of radius r at
+-l along y_b, each touching the plane iff its lowest point lies on it.
"""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from companion.dynamics.frames import rotmat
from companion.dynamics.rolling import (
    Surface,
    attitude_on_surface,
    contact_angles,
    delta_of,
    in_plane_angle,
    mat_vec,
    pose_on_surface,
    rolling_axes,
    rot_r_b,
    rot_r_w,
    rot_w_r,
)

R_WH, L_HALF = 0.17, 0.24  # sim profile: wheel radius, half track

gammas = st.floats(0.0, math.pi / 2)
alphas = st.floats(-math.pi, math.pi, exclude_min=True)
azimuths = st.floats(-math.pi, math.pi)
betas = st.floats(-math.pi, math.pi)


def _plane(gamma, az):
    rot = Rotation.from_euler("ZY", [az, gamma])  # intrinsic: R_z(az) R_y(gamma)
    return rot.apply([0.0, 0.0, 1.0]), -rot.apply([1.0, 0.0, 0.0])


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def _wheel_gaps(R, n):
    """Signed distance from the plane (through the origin) to each wheel's lowest point, the
    body centre placed at height r_wh above the plane along n."""
    c = R_WH * n
    axle = R[:, 1]
    gaps = []
    for side in (1.0, -1.0):
        centre = c + side * L_HALF * axle
        # the disc's reach towards the plane: r times the part of n normal to the axle
        reach = R_WH * math.sqrt(max(0.0, 1.0 - float(axle @ n) ** 2))
        gaps.append(float(centre @ n) - reach)
    return gaps


@given(gammas, alphas, azimuths, betas)
def test_attitude_keeps_both_wheels_on_the_plane(gamma, alpha, az, beta):
    s = Surface(gamma, az)
    n, _ = _plane(gamma, az)
    np.testing.assert_allclose(s.normal_w, n, atol=1e-12)
    R = np.array(rotmat(attitude_on_surface(s, alpha, beta)))
    assert _wheel_gaps(R, n) == pytest.approx([0.0, 0.0], abs=1e-9)
    # the thrust axis in the rolling frame is [sin b, 0, cos b] (eq. 6a)
    Rr = np.array(rot_w_r(s, alpha))
    np.testing.assert_allclose(Rr.T @ R[:, 2], [math.sin(beta), 0.0, math.cos(beta)],
                               atol=1e-9)


@given(gammas, alphas, azimuths)
def test_eqs_2_and_3_against_the_geometric_axle(gamma, alpha, az):
    n, up = _plane(gamma, az)
    heading = Rotation.from_rotvec(alpha * n).apply(up)
    axle = np.cross(n, heading)
    phi, dpsi, delta = contact_angles(gamma, alpha)
    # eq. 2a: the axle's elevation; eq. 3: the heading's elevation
    assert phi == pytest.approx(math.asin(np.clip(axle[2], -1, 1)), abs=1e-7)
    assert delta == pytest.approx(math.asin(np.clip(heading[2], -1, 1)), abs=1e-7)
    assert delta == pytest.approx(delta_of(Surface(gamma, az), alpha), abs=1e-9)
    # eq. 2b: the Z-X-Y yaw of any attitude with that axle, relative to the uphill yaw
    R = np.column_stack([heading, axle, n])
    yaw_zxy, roll_zxy, _ = Rotation.from_matrix(R).as_euler("ZXY")
    if abs(abs(phi) - math.pi / 2) > 1e-3:  # gimbal lock: the axle vertical
        assert roll_zxy == pytest.approx(phi, abs=1e-6)
        psi_s = az + math.pi
        assert _wrap(yaw_zxy - psi_s - dpsi) == pytest.approx(0.0, abs=1e-6)


@given(gammas, alphas, azimuths)
def test_eq_4_is_the_transpose_of_the_frame_construction(gamma, alpha, az):
    s = Surface(gamma, az)
    np.testing.assert_allclose(np.array(rot_r_w(s, alpha)), np.array(rot_w_r(s, alpha)).T,
                               atol=1e-12)


@given(gammas, alphas)
def test_weight_in_the_rolling_frame_eq_8(gamma, alpha):
    m, g = 2.0, 9.81
    f = mat_vec(rot_r_w(Surface(gamma, 0.4), alpha), (0.0, 0.0, m * g))
    np.testing.assert_allclose(
        f, [m * g * math.cos(alpha) * math.sin(gamma), -m * g * math.sin(alpha) * math.sin(gamma),
            m * g * math.cos(gamma)], atol=1e-9)


def test_eq_5_rotor_force_in_the_rolling_frame():
    b, u1 = 0.4, 12.0
    np.testing.assert_allclose(mat_vec(rot_r_b(b), (0.0, 0.0, u1)),
                               [u1 * math.sin(b), 0.0, u1 * math.cos(b)], atol=1e-12)


@given(alphas)
def test_floor_degenerates_to_dpsi_equals_alpha(alpha):
    phi, dpsi, delta = contact_angles(0.0, alpha)
    assert (phi, delta) == (pytest.approx(0.0, abs=1e-12), pytest.approx(0.0, abs=1e-12))
    assert _wrap(dpsi - alpha) == pytest.approx(0.0, abs=1e-12)
    # on the floor alpha is the world yaw, and the attitude is a plain yaw then pitch
    q = attitude_on_surface(Surface.floor(), alpha, 0.2)
    yaw, pitch, roll = Rotation.from_matrix(rotmat(q)).as_euler("ZYX")
    assert _wrap(yaw - alpha) == pytest.approx(0.0, abs=1e-9)
    assert (pitch, roll) == (pytest.approx(0.2, abs=1e-9), pytest.approx(0.0, abs=1e-9))


@given(st.floats(-math.pi / 2 + 1e-6, math.pi / 2 - 1e-6))  # at +-90 deg the axle is vertical
def test_wall_degenerates_to_phi_equals_minus_alpha(alpha):
    phi, dpsi, delta = contact_angles(math.pi / 2, alpha)
    assert phi == pytest.approx(-alpha, abs=1e-9)
    assert dpsi == pytest.approx(0.0, abs=1e-9)  # the vehicle faces the wall
    assert delta == pytest.approx(math.pi / 2 - abs(alpha), abs=1e-9)


@given(st.floats(math.pi / 2 + 1e-6, math.pi))
def test_atan2_keeps_the_branch_beyond_90_degrees(alpha):
    # heading down the slope: eq. 2b's plain atan would say dpsi in (-90, 90) degrees
    _, dpsi, delta = contact_angles(0.5, alpha)
    assert abs(dpsi) > math.pi / 2 and delta < 0.0
    _, dpsi_wall, _ = contact_angles(math.pi / 2, alpha)
    assert abs(dpsi_wall) == pytest.approx(math.pi, abs=1e-9)


def test_z_x_y_roll_is_not_px4s_z_y_x_roll():
    # 60 deg slope, heading 30 deg off uphill, thrust along the normal: building the setpoint
    # from eq. 2a's roll in PX4's Z-Y-X order would tilt the axle out of the plane
    gamma, alpha, beta = math.radians(60), math.radians(30), 0.0
    s = Surface(gamma, 0.0)
    R = np.array(rotmat(attitude_on_surface(s, alpha, beta)))
    yaw, pitch, roll = Rotation.from_matrix(R).as_euler("ZYX")
    phi, _, _ = contact_angles(gamma, alpha)
    assert abs(roll - phi) > 0.1
    wrong = Rotation.from_euler("ZYX", [yaw, pitch, phi]).as_matrix()
    assert max(abs(x) for x in _wheel_gaps(wrong, np.array(s.normal_w))) > 0.01


@given(gammas, alphas, azimuths, betas)
def test_pose_on_surface_inverts_the_attitude(gamma, alpha, az, beta):
    s = Surface(gamma, az)
    p = pose_on_surface(s, attitude_on_surface(s, alpha, beta))
    assert _wrap(p.alpha_rad - alpha) == pytest.approx(0.0, abs=1e-7)
    assert _wrap(p.beta_rad - beta) == pytest.approx(0.0, abs=1e-7)
    assert _wrap(p.theta_rad - (beta - delta_of(s, alpha))) == pytest.approx(0.0, abs=1e-7)
    assert p.axle_tilt_rad == pytest.approx(0.0, abs=1e-9)


def test_pose_on_surface_reports_a_lifted_wheel():
    s = Surface(math.radians(60), 1.0)
    q = attitude_on_surface(s, 0.3, 0.5)
    x_r, _, _ = rolling_axes(s, 0.3)
    tilt = Rotation.from_rotvec(0.05 * np.array(x_r))  # roll about the heading: a wheel lifts
    R = tilt.as_matrix() @ np.array(rotmat(q))
    from companion.dynamics.frames import qfrom_rotmat
    p = pose_on_surface(s, qfrom_rotmat(tuple(map(tuple, R))))
    assert abs(p.axle_tilt_rad) == pytest.approx(0.05, abs=1e-9)
    assert p.alpha_rad == pytest.approx(0.3, abs=1e-9)


def test_surface_from_normal_and_in_plane_angle():
    n, _ = _plane(math.radians(30), -2.0)
    s = Surface.from_normal(tuple(3.0 * n))
    assert (s.gamma_rad, s.azimuth_rad) == (pytest.approx(math.radians(30)), pytest.approx(-2.0))
    assert Surface.from_normal((0.0, 0.0, 2.0)) == Surface.floor()
    x_r, _, _ = rolling_axes(s, 2.2)
    assert in_plane_angle(s, tuple(0.5 * np.array(x_r) + 0.3 * n)) == pytest.approx(2.2)
    assert in_plane_angle(s, tuple(n)) is None
    with pytest.raises(ValueError):
        Surface(math.radians(95))
