"""Terrestrial-mode controller (IV-B): each law against hand-computed values, the contact
constraints, and the closed loop that fixes the unit of gamma in eq. 17b."""

import math
import random

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.config.params import VehicleModel
from companion.control.terrestrial import (
    TerrestrialConfig,
    TerrestrialController,
    _wrap_line,
    k_los,
    solve_thrust_pitch,
    thrust_eq18,
)
from companion.dynamics.frames import rotmat
from companion.dynamics.rolling import Surface, attitude_on_surface, rolling_axes
from companion.reference.trajectory import RefSample

G = VehicleModel().gravity_mps2
Z = (0.0, 0.0, 0.0)
DEG = math.pi / 180


def _ctl(**kw):
    """The paper's law alone: no heading band, the rate limit these cases were worked for."""
    kw = {"heading_band_deg": 90.0, "max_heading_rate_radps": 1.5,
          "max_heading_rate_wall_radps": 1.5} | kw
    return TerrestrialController(TerrestrialConfig(**kw), VehicleModel())


def _quiet(**kw):
    """Only what a test looks at: no gains, no friction, no wheel inertia."""
    base = dict(kp_pos=0.0, kp_vel=0.0, ki_vel=0.0, mu_roll=0.0, wheel_inertia_kgm2=0.0,
                yaw_lag_s=0.0, max_accel_mps2=10.0)
    base.update(kw)
    return _ctl(**base)


def test_eq16_p_i_d_terms_by_hand():
    ctl = _ctl(kp_pos=2.0, kd_pos=0.5, ki_pos=1.0, kp_vel=3.0, kd_vel=0.1, ki_vel=2.0,
               vel_d_filter_s=0.0, max_accel_mps2=10.0)
    s, dt = Surface.floor(), 0.01
    q = attitude_on_surface(s, 0.0, 0.0)  # heading +x_w
    ref = RefSample((0.3, 0.2, 0.05), (0.2, 0.0, 0.0), (0.1, 0.0, 0.0), 0.0, 0)
    _, _, i1 = ctl.update(dt, Z, (0.1, 0.0, 0.0), q, ref, s, mass_kg=2.0)
    # in-plane errors (the 5 cm along the normal is dropped): P_e = (0.3, 0.2), dP_e = (0.1, 0)
    ip = (1.0 * 0.3 * dt, 1.0 * 0.2 * dt)
    v1 = (2 * 0.3 + 0.5 * 0.1 + ip[0] + 0.2, 2 * 0.2 + ip[1])
    ev1 = (v1[0] - 0.1, v1[1])
    iv = (2.0 * ev1[0] * dt, 2.0 * ev1[1] * dt)
    a1 = (3 * ev1[0] + iv[0] + 0.1, 3 * ev1[1] + iv[1])  # no D term on the first step
    np.testing.assert_allclose(i1.v_cmd_w, (*v1, 0.0), atol=1e-12)
    np.testing.assert_allclose(i1.a_cmd_w, (*a1, 0.0), atol=1e-12)
    assert i1.a_x_cmd_r == pytest.approx(a1[0])  # eq. 16c: x_r = +x_w
    # second step: the D term of eq. 16b is the difference of V_e
    _, _, i2 = ctl.update(dt, Z, (0.15, 0.0, 0.0), q, ref, s, mass_kg=2.0)
    ip = (2 * ip[0], 2 * ip[1])
    v2 = (2 * 0.3 + 0.5 * 0.05 + ip[0] + 0.2, 2 * 0.2 + ip[1])
    ev2 = (v2[0] - 0.15, v2[1])
    iv = (iv[0] + 2.0 * ev2[0] * dt, iv[1] + 2.0 * ev2[1] * dt)
    a2 = [3 * ev2[i] + iv[i] + 0.1 * (ev2[i] - ev1[i]) / dt + (0.1, 0.0)[i] for i in range(2)]
    np.testing.assert_allclose(i2.a_cmd_w, (*a2, 0.0), atol=1e-9)


def test_eq16c_projects_on_the_heading():
    ctl = _quiet()
    s = Surface(60 * DEG, 0.7)
    alpha = 0.4
    x_r, y_r, n = rolling_axes(s, alpha)
    a_d = tuple(0.3 * x_r[i] + 0.5 * y_r[i] + 0.2 * n[i] for i in range(3))
    ref = RefSample(Z, Z, a_d, 0.0, 0)
    _, _, info = ctl.update(0.01, Z, Z, attitude_on_surface(s, alpha, 1.0), ref, s, mass_kg=2.0)
    assert info.a_x_cmd_r == pytest.approx(0.3)


@pytest.mark.parametrize("deg, k, f", [(0, 1.1051, 0.6728), (30, 1.176833, 0.681624),
                                       (60, 1.248566, 0.689352), (90, 1.320299, 0.695982)])
def test_eq17b_and_eq18_in_radians(deg, k, f):
    cfg = TerrestrialConfig()
    assert k_los(cfg, deg * DEG) == pytest.approx(k, abs=1e-6)
    assert thrust_eq18(cfg, deg * DEG, 2.0, G) == pytest.approx(f * 2.0 * G, abs=1e-5)
    # read in degrees eq. 18 would ask a negative thrust beyond about 23 deg
    assert (cfg.thrust_c2 * deg ** 2 + cfg.thrust_c1 * deg + cfg.thrust_c0 < 0) == (deg > 23)


@pytest.mark.parametrize("gamma", [0.0, 90 * DEG])
def test_eq17_in_closed_form_heads_along_the_path_plus_k_times_the_los_error(gamma):
    """alpha = theta + K (q - theta): on the path the path's heading, off it K times the LOS
    angle's departure (so dalpha = K dq at a fixed path direction, eq. 17); held inside
    los_min_dist; a reversal of the reference (theta and q jump by pi) turns nothing."""
    ctl = _quiet(max_heading_rate_radps=100.0, max_heading_rate_wall_radps=100.0,
                 los_min_dist_m=0.005)
    s = Surface(gamma, 0.3)
    q = attitude_on_surface(s, 0.2, 0.5)
    k = k_los(ctl.cfg, gamma)
    lead = ctl.cfg.los_min_lead_m  # 0.1 m/s x los_lookahead_s 0.5 s = 0.05 m: the minimum

    def ref_to(target_ab, theta, speed=0.1):
        """The reference moving along heading theta whose LOS point is target_ab (a along
        x_r(0.2), b along its axle) from the vehicle at the origin."""
        x_r, y_r, _ = rolling_axes(s, 0.2)
        d = rolling_axes(s, theta)[0]
        p = tuple(target_ab[0] * x_r[i] + target_ab[1] * y_r[i] - lead * d[i]
                  for i in range(3))
        return RefSample(p, tuple(speed * x for x in d), Z, 0.0, 0)

    _, _, i0 = ctl.update(0.1, Z, Z, q, ref_to((1.0, 0.0), 0.2), s)  # on the path's line
    assert i0.alpha_sp_rad == pytest.approx(0.2) and i0.los_rad == pytest.approx(0.2)
    _, _, i1 = ctl.update(0.1, Z, Z, q, ref_to((1.0, 0.1), 0.2), s)
    assert i1.alpha_sp_rad == pytest.approx(0.2 + k * math.atan(0.1))
    _, _, i2 = ctl.update(0.1, Z, Z, q, ref_to((1.0, 0.2), 0.2), s)
    assert i2.alpha_sp_rad - i1.alpha_sp_rad == pytest.approx(
        k * (math.atan(0.2) - math.atan(0.1)))  # eq. 17
    # the path turned by 0.3 with the LOS point: alpha follows it, one for one
    _, _, i3 = ctl.update(0.1, Z, Z, q, ref_to((1.0, math.tan(0.3)), 0.5), s)
    assert i3.alpha_sp_rad == pytest.approx(0.5)
    # inside los_min_dist the heading is held
    _, _, i4 = ctl.update(0.1, Z, Z, q, ref_to((0.001, 0.003), 0.5), s)
    assert math.isnan(i4.los_rad) and i4.alpha_sp_rad == pytest.approx(i3.alpha_sp_rad)
    # the reference reverses: its motion and the LOS point behind the vehicle, the same line
    _, _, i5 = ctl.update(0.1, Z, Z, q, ref_to((-1.0, -math.tan(0.3)), 0.5 + math.pi), s)
    assert i5.alpha_sp_rad == pytest.approx(0.5)


def test_eq19_on_the_floor_pitch_from_the_forward_acceleration():
    ctl, m = _quiet(), 2.0
    s = Surface.floor()
    ref = RefSample(Z, Z, (0.5, 0.0, 0.0), 0.0, 0)
    q_sp, thrust, info = ctl.update(0.01, Z, Z, attitude_on_surface(s, 0.0, 0.0), ref, s,
                                    mass_kg=m)
    u18 = 0.6728 * m * G
    f_z = math.sqrt(u18 ** 2 - 1.0 ** 2)  # F_x = m A = 1 N
    assert thrust == pytest.approx(u18)
    assert info.beta_sp_rad == pytest.approx(math.atan2(1.0, f_z))
    assert info.theta_sp_rad == pytest.approx(info.beta_sp_rad)  # delta = 0 on the floor
    assert info.normal_force_n == pytest.approx(m * G - f_z)
    assert not (info.thrust_raised or info.saturated)
    z_b = np.array(rotmat(q_sp))[:, 2]
    np.testing.assert_allclose(z_b * thrust, (1.0, 0.0, f_z), atol=1e-9)


@pytest.mark.parametrize("policy", ["raise", "eq18"])
def test_eq19_on_a_wall_the_thrust_presses_and_holds_the_weight(policy):
    ctl, m = _quiet(thrust_policy=policy), 2.0
    s = Surface(90 * DEG, 0.0)
    q = attitude_on_surface(s, 0.0, 100 * DEG)  # heading up the wall
    ref = RefSample(Z, Z, Z, 0.0, 0)
    q_sp, thrust, info = ctl.update(0.01, Z, Z, q, ref, s, mass_kg=m)
    f_min = ctl.cfg.min_normal_force_n
    n = np.array(s.normal_w)
    force_w = np.array(info.force_w)
    assert force_w @ n == pytest.approx(-f_min)  # pressing into the wall
    assert info.normal_force_n == pytest.approx(f_min)
    assert math.pi / 2 < info.beta_sp_rad < math.pi and info.delta_rad == pytest.approx(
        math.pi / 2)
    z_b = np.array(rotmat(q_sp))[:, 2]
    np.testing.assert_allclose(z_b * thrust, force_w, atol=1e-9)
    if policy == "raise":  # eq. 18's 0.70 mg cannot hold m g: raised, the weight carried
        assert info.thrust_raised and not info.saturated
        assert force_w[2] == pytest.approx(m * G)
        assert thrust == pytest.approx(math.hypot(m * G, f_min))
    else:  # eq. 18 kept: the tangential component is short, and reported
        u18 = 0.695982 * m * G
        assert info.saturated and not info.thrust_raised
        assert thrust == pytest.approx(u18, rel=1e-6)
        assert info.shortfall_n == pytest.approx(m * G - math.sqrt(u18 ** 2 - f_min ** 2),
                                                 rel=1e-5)


def test_wall_sideways_needs_more_than_the_thrust_limit():
    # heading along the wall: the weight is lateral, held by friction only
    ctl, m = _quiet(), 2.22
    s = Surface(90 * DEG, 0.0)
    q = attitude_on_surface(s, 90 * DEG, 180 * DEG)
    _, thrust, info = ctl.update(0.01, Z, Z, q, RefSample(Z, Z, Z, 0.0, 0), s, mass_kg=m)
    need = m * G / (0.6 * 0.7)
    assert info.normal_force_req_n == pytest.approx(need)
    assert info.saturated and thrust == pytest.approx(0.9 * VehicleModel().max_thrust_n)
    assert info.normal_force_n < info.normal_force_req_n  # the contact cannot be guaranteed


def test_arm_torque_about_the_heading_is_taken_by_the_wheels():
    ctl, m = _quiet(), 2.22
    s = Surface.floor()
    q = attitude_on_surface(s, 0.0, 0.0)
    _, thrust, info = ctl.update(0.01, Z, Z, q, RefSample(Z, Z, Z, 0.0, 0), s,
                                 arm_torque_b=(4.0, 0.5, 0.2), mass_kg=m)
    assert info.normal_force_req_n == pytest.approx(4.0 / 0.24)
    # eq. 18 would leave 0.33 mg on the wheels; the thrust is lowered, not flipped
    assert info.normal_force_n == pytest.approx(4.0 / 0.24)
    assert thrust == pytest.approx(m * G - 4.0 / 0.24) and info.beta_sp_rad == pytest.approx(0)
    np.testing.assert_allclose(info.arm_torque_ff_b, (0.0, 0.5, 0.2), atol=1e-12)


def test_arm_force_enters_eq19():
    ctl, m = _quiet(), 2.0
    s = Surface.floor()
    q = attitude_on_surface(s, 0.0, 0.0)
    _, _, info = ctl.update(0.01, Z, Z, q, RefSample(Z, Z, Z, 0.0, 0), s,
                            arm_force_w=(-1.0, 0.0, -1.5), mass_kg=m)
    assert info.force_r[0] == pytest.approx(1.0)  # the rotors meet the arm's backward pull
    assert info.normal_force_n == pytest.approx(m * G + 1.5 - info.force_r[2])


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, math.pi / 2), st.floats(-math.pi, math.pi), st.floats(-1.0, 1.0),
       st.floats(-0.3, 0.3), st.floats(-3.0, 3.0), st.floats(-3.0, 3.0))
def test_eq19_identity_and_the_axle_in_the_plane(gamma, alpha, a_x, v_x, f0x, f0z):
    ctl, m = _ctl(kp_pos=0.0, kp_vel=0.0, ki_vel=0.0, max_accel_mps2=10.0), 2.22
    s = Surface(gamma, 1.1)
    x_r, _, n = rolling_axes(s, alpha)
    f_arm = tuple(f0x * x_r[i] + f0z * n[i] for i in range(3))
    ref = RefSample(Z, tuple(v_x * x for x in x_r), tuple(a_x * x for x in x_r), 0.0, 0)
    q_sp, thrust, info = ctl.update(0.01, Z, Z, attitude_on_surface(s, alpha, 0.3), ref, s,
                                    arm_force_w=f_arm, mass_kg=m)
    c = ctl.cfg
    y_sp = np.array(rotmat(q_sp))[:, 1]
    assert y_sp @ np.array(n) == pytest.approx(0.0, abs=1e-9)  # roll 0 w.r.t. the rolling frame
    if info.saturated:
        assert info.shortfall_n >= -1e-9
        return
    assert info.normal_force_n >= info.normal_force_req_n - 1e-9
    sgn = math.tanh(v_x / c.roll_speed_eps_mps)
    f_wh = 2 * c.wheel_inertia_kgm2 * a_x / c.wheel_radius_m ** 2
    fn = info.normal_force_n
    num = m * a_x + m * G * math.cos(alpha) * math.sin(gamma) + c.mu_roll * sgn * fn + f_wh - f0x
    den = m * G * math.cos(gamma) - f0z - fn
    assert info.beta_sp_rad == pytest.approx(math.atan2(num, den), abs=1e-9)  # eq. 19, atan2
    assert thrust == pytest.approx(math.hypot(num, den))
    if not info.thrust_raised and abs(thrust - info.thrust_eq18_n) > 1e-6:
        assert fn == pytest.approx(info.normal_force_req_n)  # lowered only for the contact


def test_solver_root_choice_and_continuity():
    # floor-like: the smaller normal force (thrust away from the surface)
    sol = solve_thrust_pitch(0.0, 20.0, 0.0, 2.0, 13.0, 40.0)
    assert (sol.normal_force, sol.f_z) == (pytest.approx(7.0), pytest.approx(13.0))
    # smaller root just below the contact minimum: F_n = the minimum, the thrust a bit lower
    a = solve_thrust_pitch(0.0, 20.0, 0.0, 7.0 + 1e-6, 13.0, 40.0)
    assert a.normal_force == pytest.approx(7.0) and a.thrust == pytest.approx(13.0)
    # infeasible, raise vs eq. 18 kept
    r = solve_thrust_pitch(20.0, 0.0, 0.03, 2.0, 14.0, 40.0)
    assert r.raised and r.normal_force == pytest.approx(2.0)
    assert r.f_x == pytest.approx(20.06) and r.f_z == pytest.approx(-2.0)
    e = solve_thrust_pitch(20.0, 0.0, 0.03, 2.0, 14.0, 40.0, raise_thrust=False)
    assert e.saturated and e.thrust == pytest.approx(14.0) and e.shortfall > 5.0


def _circle_error(slope, gamma, seconds=30.0, dt=0.01, seed=1, **kw):
    """Unicycle on the surface: the heading follows the setpoint through PX4's yaw loop
    (P 2.8 1/s, 200 deg/s, a 50 ms rate lag, 20 ms delay), the speed integrates ^rA_x,d,
    positions carry 0.2 mm noise. Returns the worst distance from the circle after 5 s."""
    ctl = _ctl(k_los_slope=slope, **kw)
    rnd = random.Random(seed)
    s = Surface(gamma, 0.0)
    u, v = s.uphill_w, s.across_w
    r, V = 0.15, 0.1
    w = V / r

    def ref_at(t):
        ca, sa = math.cos(w * t), math.sin(w * t)
        return RefSample(tuple(r * (ca * u[i] + sa * v[i]) for i in range(3)),
                         tuple(V * (-sa * u[i] + ca * v[i]) for i in range(3)),
                         tuple(-V * w * (ca * u[i] + sa * v[i]) for i in range(3)), 0.0, 0)

    p, alpha, spd, beta, rate, hist, worst, t = ref_at(0).p_w, math.pi / 2, V, 1.6, 0.0, [], 0, 0
    while t < seconds:
        x_r, _, _ = rolling_axes(s, alpha)
        v_w = tuple(spd * x for x in x_r)
        p_m = tuple(x + rnd.gauss(0.0, 2e-4) for x in p)
        _, _, info = ctl.update(dt, p_m, v_w, attitude_on_surface(s, alpha, beta), ref_at(t), s,
                                mass_kg=2.22)
        hist.append(info.alpha_sp_rad)
        e = (hist[max(0, len(hist) - 3)] - alpha + math.pi) % (2 * math.pi) - math.pi
        rate += (max(-3.5, min(3.5, 2.8 * e)) - rate) * dt / 0.05
        alpha += rate * dt
        spd += info.a_x_cmd_r * dt
        beta = info.beta_sp_rad
        p = tuple(p[i] + v_w[i] * dt for i in range(3))
        t += dt
        if t > 5.0:
            worst = max(worst, abs(math.sqrt(sum(x * x for x in p)) - r))
    return worst


@pytest.mark.parametrize("deg", [30, 90])
def test_eq17b_unit_from_the_closed_loop(deg):
    # the decision of the module docstring: gamma in rad keeps the circle, in degrees it is lost
    # (a steady circle, so with the turn-rate lead for PX4's yaw lag: without it the heading
    # lags 14 deg and the circle is held ~1 cm off)
    lead = {"yaw_lag_s": 0.357}
    assert _circle_error(0.137, deg * DEG, **lead) < 0.002
    assert _circle_error(0.137 * 180 / math.pi, deg * DEG, **lead) > 0.02


@pytest.mark.parametrize("side", [0.02, -0.03])
def test_eq17_a_reversing_reference_re_aims_the_back_once(side):
    """The reference rolls ahead along the heading line, stops and rolls back (a lens' bottom),
    the vehicle 2-3 cm beside it. Through the reversal the LOS point jumps from ahead of the
    vehicle to behind it: the heading goes from K times the LOS angle of the lateral error on
    one side of the line to K times it on the other, and never further (summing eq. 17's
    increments through the jump would sweep it round by K pi)."""
    ctl = _quiet(max_heading_rate_radps=10.0, max_heading_rate_wall_radps=10.0)
    s = Surface(90 * DEG, 0.3)
    a0 = 0.1
    x_r, y_r, _ = rolling_axes(s, a0)
    q = attitude_on_surface(s, a0, 0.5)
    k = k_los(ctl.cfg, s.gamma_rad)
    lead = ctl.cfg.los_min_lead_m
    alphas = []
    for j in range(60):
        v = 0.1 * math.cos(math.pi * j / 59)  # +0.1 m/s down to -0.1 m/s
        ref = RefSample(tuple(side * y_r[i] for i in range(3)),
                        tuple(v * x_r[i] for i in range(3)), Z, 0.0, 0)
        _, _, info = ctl.update(0.01, Z, Z, q, ref, s)
        alphas.append(info.alpha_sp_rad)
    # ahead: the line to the point a lead ahead and `side` across; behind: the mirror one
    los = math.atan2(side, max(ctl.cfg.los_lookahead_s * 0.1, lead))
    turned = [_wrap_line(a - a0) for a in alphas]
    assert max(abs(t) for t in turned) <= k * abs(los) + 1e-6
    assert turned[25] == pytest.approx(k * los, abs=1e-6)
    assert turned[-1] == pytest.approx(-k * los, abs=1e-6)


def _ff_parts(info, q, s, alpha):
    """The torque the rotors must meet (arm_torque_ff_b) along body z, the normal and the
    axle, and the x_r axis in body axes."""
    R = np.array(rotmat(q))
    x_r, y_r, n = (R.T @ np.array(a) for a in rolling_axes(s, alpha))
    ff = np.array(info.arm_torque_ff_b)
    return ff, ff[2], ff @ n, ff @ y_r, x_r


@pytest.mark.parametrize("beta_deg", [120.0, 150.0, 165.0])
def test_on_a_wall_the_heading_torque_goes_through_roll_not_yaw(beta_deg):
    # the arm's torque about the normal (its weight ahead of the axle at a heading off uphill):
    # PX4 is sent none of it about z_b, all of it about the normal, the axle's part unchanged;
    # the x_r part that costs is carried by the wheels, which the normal force must allow
    ctl, m = _quiet(heading_kp_nm=0.0, heading_kd_nms=0.0), 2.22
    s, alpha = Surface(90 * DEG, 0.0), 20 * DEG
    q = attitude_on_surface(s, alpha, beta_deg * DEG)
    R = np.array(rotmat(q))
    x_r, y_r, n = (R.T @ np.array(a) for a in rolling_axes(s, alpha))
    arm = 0.1 * n + 0.05 * y_r + 0.2 * x_r
    _, _, info = ctl.update(0.01, Z, Z, q, RefSample(Z, Z, Z, 0.0, 0), s,
                            arm_torque_b=tuple(arm), mass_kg=m)
    ff, ff_z, ff_n, ff_y, _ = _ff_parts(info, q, s, alpha)
    assert ff_z == pytest.approx(0.0, abs=1e-12)
    assert ff_n == pytest.approx(0.1) and ff_y == pytest.approx(0.05)
    # the wheels carry what is left about x_r: the arm's, less what the roll axis adds
    left = (arm - ff) @ x_r
    assert info.normal_force_req_n >= abs(left) / ctl.cfg.half_track_m - 1e-9


def test_on_the_floor_the_heading_torque_stays_yaw():
    ctl, m = _quiet(heading_kp_nm=0.0, heading_kd_nms=0.0), 2.22
    s = Surface.floor()
    q = attitude_on_surface(s, 0.3, 0.0)
    _, _, info = ctl.update(0.01, Z, Z, q, RefSample(Z, Z, Z, 0.0, 0), s,
                            arm_torque_b=(0.0, 0.5, 0.2), mass_kg=m)
    np.testing.assert_allclose(info.arm_torque_ff_b, (0.0, 0.5, 0.2), atol=1e-12)


def test_heading_loop_torque_on_a_surface():
    # held setpoint, measured heading 0.1 rad past it and turning on at 0.2 rad/s: the rotors
    # are asked for Kp * error + Kd * (setpoint rate - turn rate) about the normal, in the
    # share of the heading that is body yaw (cos^2 beta)
    kp, kd = 1.5, 0.3
    ctl, m = _quiet(heading_kp_nm=kp, heading_kd_nms=kd), 2.22
    s, beta = Surface(90 * DEG, 0.0), 140 * DEG
    ref = RefSample(Z, Z, Z, 0.0, 0)
    ctl.update(0.01, Z, Z, attitude_on_surface(s, 0.0, beta), ref, s, mass_kg=m)
    q = attitude_on_surface(s, 0.1, beta)
    n_b = np.array(rotmat(q)).T @ np.array(s.normal_w)
    _, _, info = ctl.update(0.01, Z, Z, q, ref, s, mass_kg=m, omega_b=tuple(0.2 * n_b))
    assert info.alpha_sp_rad == pytest.approx(0.0)
    _, ff_z, ff_n, _, _ = _ff_parts(info, q, s, 0.1)
    assert -ff_n == pytest.approx(math.cos(beta) ** 2 * (kp * -0.1 + kd * (0.0 - 0.2)))
    assert ff_z == pytest.approx(0.0, abs=1e-12)
