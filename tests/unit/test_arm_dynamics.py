"""The arm model against references written here from the D-H table alone: an iterative
Newton-Euler of paper eq. 13 (Craig, ch. 6) with a rotating, accelerating base and a tip wrench,
the static closed form, a product of D-H matrices, finite differences and direct sums.

`ne_params` and `newton_euler` are also what `benchmarks/arm.py` times, so they stay plain numpy
with hand-written cross products (np.cross costs ~15 us on 3-vectors).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.config.schema import ConfigError, load
from companion.dynamics.arm import ArmModel, IkStatus
from companion.dynamics.arm_params import ArmModelConfig

G = 9.80665
Z = np.array([0.0, 0.0, 1.0])


# ------------------------------------------------------------------------- reference helpers
def cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def dh(alpha, a, d, theta):
    """Craig's modified D-H link transform ^{i-1}T_i, written out (Craig eq. 3.6)."""
    ca, sa, ct, st_ = math.cos(alpha), math.sin(alpha), math.cos(theta), math.sin(theta)
    return np.array([[ct, -st_, 0.0, a],
                     [st_ * ca, ct * ca, -sa, -sa * d],
                     [st_ * sa, ct * sa, ca, ca * d],
                     [0.0, 0.0, 0.0, 1.0]])


def quat_wxyz_to_R(q):
    w, x, y, z = np.asarray(q) / np.linalg.norm(q)
    return np.array([[w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z]])


def homog(R, p):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def inertia6(six):
    ixx, iyy, izz, ixy, ixz, iyz = six
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def bodies(cfg: ArmModelConfig):
    """(frame index 1..4, mass, CoM in S_i, inertia about CoM in S_i) of every rigid body: the
    four links, the gripper (given in S5, moved to S4 here) and the payload point at the tip."""
    T45 = dh(cfg.dh_alpha_rad[4], cfg.dh_a_m[4], cfg.dh_d_m[4], cfg.dh_theta_offset_rad[4])
    R45, P45 = T45[:3, :3], T45[:3, 3]
    out = [(i + 1, cfg.link_mass_kg[i], np.array(cfg.link_com_m[i]),
            inertia6(cfg.link_inertia_kgm2[i])) for i in range(4)]
    out.append((4, cfg.gripper_mass_kg, P45 + R45 @ np.array(cfg.gripper_com_m),
                R45 @ inertia6(cfg.gripper_inertia_kgm2) @ R45.T))
    out.append((4, cfg.payload_kg, P45 + R45 @ np.array(cfg.p_5_tip_m), np.zeros((3, 3))))
    return out


def ne_params(cfg: ArmModelConfig):
    """Per link i = 1..4: mass, CoM and inertia about the CoM (S_i), link 4 lumped with the
    gripper and payload by the parallel-axis theorem; plus the base and tip geometry."""
    links = []
    for i in range(1, 5):
        parts = [b for b in bodies(cfg) if b[0] == i]
        m = sum(b[1] for b in parts)
        c = sum(b[1] * b[2] for b in parts) / m
        inertia = np.zeros((3, 3))
        for _, mb, cb, Ib in parts:
            r = cb - c
            inertia += Ib + mb * (r @ r * np.eye(3) - np.outer(r, r))
        links.append((m, c, inertia))
    T45 = dh(cfg.dh_alpha_rad[4], cfg.dh_a_m[4], cfg.dh_d_m[4], cfg.dh_theta_offset_rad[4])
    return {"rows": [(cfg.dh_alpha_rad[i], cfg.dh_a_m[i], cfg.dh_d_m[i],
                      cfg.dh_theta_offset_rad[i]) for i in range(4)],
            "links": links, "R_b0": quat_wxyz_to_R(cfg.q_b0), "p_b0": np.array(cfg.p_b0_m),
            "R_4t": T45[:3, :3], "P_4t": T45[:3, 3] + T45[:3, :3] @ np.array(cfg.p_5_tip_m)}


def newton_euler(par, q, qd, qdd, R_wb, omega_b, domega_b, a_w, f_tip_5=None, n_tip_5=None,
                 g=G):
    """Eq. 13, outward from S0 on the moving vehicle, inward from the tip. Returns the force and
    torque of the arm on the vehicle (body axes, torque about S0) and the joint torques."""
    R_b0, p_b0 = par["R_b0"], par["p_b0"]
    # motion of S0: a point fixed on the rotating, accelerating body, gravity as an upward
    # fictitious acceleration of the base
    a_b = (R_wb.T @ (np.asarray(a_w) - np.array([0.0, 0.0, -g]))
           + cross(domega_b, p_b0) + cross(omega_b, cross(omega_b, p_b0)))
    w, dw, vd = R_b0.T @ omega_b, R_b0.T @ domega_b, R_b0.T @ a_b
    Rs, Ps, Fs, Ns = [], [], [], []
    for i in range(4):
        alpha, a, d, off = par["rows"][i]
        T = dh(alpha, a, d, q[i] + off)
        R, P = T[:3, :3], T[:3, 3]
        Rt = R.T
        vd = Rt @ (cross(dw, P) + cross(w, cross(w, P)) + vd)
        w_in = Rt @ w
        dw = Rt @ dw + cross(w_in, qd[i] * Z) + qdd[i] * Z
        w = w_in + qd[i] * Z
        m, c, inertia = par["links"][i]
        vc = cross(dw, c) + cross(w, cross(w, c)) + vd
        Rs.append(R)
        Ps.append(P)
        Fs.append(m * vc)
        Ns.append(inertia @ dw + cross(w, inertia @ w))
    # Craig's f_{N+1}, n_{N+1}: what the arm exerts on the environment, at the tip
    f = -par["R_4t"] @ (np.zeros(3) if f_tip_5 is None else np.asarray(f_tip_5))
    n = -par["R_4t"] @ (np.zeros(3) if n_tip_5 is None else np.asarray(n_tip_5))
    R_next, P_next = np.eye(3), par["P_4t"]
    tau = np.zeros(4)
    for i in range(3, -1, -1):
        Rf = R_next @ f
        n = Ns[i] + R_next @ n + cross(par["links"][i][1], Fs[i]) + cross(P_next, Rf)
        f = Rf + Fs[i]
        tau[i] = n[2]
        R_next, P_next = Rs[i], Ps[i]
    # f, n: on link 1 by the vehicle, in S1. The vehicle feels the opposite, moved to S0.
    f0 = -(R_next @ f)
    n0 = -(R_next @ n + cross(P_next, R_next @ f))
    return R_b0 @ f0, R_b0 @ n0, tau


def chain_b(cfg: ArmModelConfig, q):
    """T_b0 and the D-H products T_b1..T_b4, T_b5, T_b,tip."""
    T = homog(quat_wxyz_to_R(cfg.q_b0), np.array(cfg.p_b0_m))
    out = [T]
    for i in range(5):
        theta = (q[i] if i < 4 else 0.0) + cfg.dh_theta_offset_rad[i]
        T = T @ dh(cfg.dh_alpha_rad[i], cfg.dh_a_m[i], cfg.dh_d_m[i], theta)
        out.append(T)
    out.append(T @ homog(np.eye(3), np.array(cfg.p_5_tip_m)))
    return out


def rot_from_vec(v):
    th = np.linalg.norm(v)
    if th < 1e-12:
        return np.eye(3)
    k = v / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K


# ------------------------------------------------------------------------------- fixtures
NOMINAL = ArmModelConfig()
# everything a default hides: mount offset and tilt, D-H offsets, products of inertia, payload
SKEWED = dataclasses.replace(
    NOMINAL,
    p_b0_m=(0.003, -0.002, 0.0025),
    q_b0=tuple((np.array([0.69, -0.71, 0.08, -0.05]) / np.linalg.norm([0.69, -0.71, 0.08, -0.05]))
               .tolist()),
    dh_theta_offset_rad=(0.1, -0.2, 0.3, 0.05, 0.4),
    link_inertia_kgm2=((5e-6, 9e-5, 9.2e-5, 1e-6, -2e-6, 3e-7),
                       (6e-6, 8e-6, 9e-6, -1e-6, 5e-7, 2e-7),
                       (5e-6, 7e-6, 8e-6, 4e-7, 0.0, -6e-7),
                       (3e-6, 5e-6, 6e-6, 0.0, 2e-7, 1e-7)),
    gripper_com_m=(0.012, 0.002, -0.003),
    payload_kg=0.03,
)
CONFIGS = {"nominal": NOMINAL, "skewed": SKEWED}
MODELS = {k: ArmModel(c) for k, c in CONFIGS.items()}
PARAMS = {k: ne_params(c) for k, c in CONFIGS.items()}


def random_state(rng, cfg=NOMINAL):
    R_wb = rot_from_vec(rng.normal(size=3) * 2.0)
    return dict(q=rng.uniform(cfg.q_min_rad, cfg.q_max_rad), qd=rng.normal(size=4) * 3.0,
                qdd=rng.normal(size=4) * 20.0, R_wb=R_wb, omega_b=rng.normal(size=3) * 2.0,
                domega_b=rng.normal(size=3) * 5.0, a_w=rng.normal(size=3) * 3.0)


# ------------------------------------------------------------------------------- dynamics
@pytest.mark.parametrize("name", CONFIGS)
@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), with_tip=st.booleans())
def test_base_wrench_matches_newton_euler(name, seed, with_tip):
    rng = np.random.default_rng(seed)
    s = random_state(rng, CONFIGS[name])
    tip = dict(f_tip_5=rng.normal(size=3) * 5.0, n_tip_5=rng.normal(size=3) * 0.3) if with_tip \
        else {}
    tau = np.zeros(4)
    f0, n0 = MODELS[name].base_wrench(**s, **tip, tau_out=tau)
    f_ref, n_ref, tau_ref = newton_euler(PARAMS[name], **s, **tip)
    np.testing.assert_allclose(f0, f_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(n0, n_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(tau, tau_ref, rtol=0, atol=1e-9)


def test_base_wrench_sees_the_vehicle_rotation():
    """The reference must be able to tell: spinning the vehicle alone changes the wrench (what
    the fixed-base gravity trick would miss), and the model follows the reference there."""
    rng = np.random.default_rng(7)
    s = random_state(rng)
    still = dict(s, omega_b=np.zeros(3))
    d_model = np.subtract(MODELS["nominal"].base_wrench(**s)[0],
                          MODELS["nominal"].base_wrench(**still)[0])
    d_ref = newton_euler(PARAMS["nominal"], **s)[0] - newton_euler(PARAMS["nominal"], **still)[0]
    assert np.linalg.norm(d_ref) > 0.05
    np.testing.assert_allclose(d_model, d_ref, atol=1e-9)


@pytest.mark.parametrize("name", CONFIGS)
def test_static_wrench_is_weight_and_its_moment(name):
    """At rest: the arm's weight and its moment about S0 from the body CoMs, plus a tip load."""
    cfg, arm = CONFIGS[name], MODELS[name]
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.uniform(cfg.q_min_rad, cfg.q_max_rad)
        R_wb = rot_from_vec(rng.normal(size=3))
        f_tip, n_tip = rng.normal(size=3), rng.normal(size=3) * 0.1
        g_b = R_wb.T @ np.array([0.0, 0.0, -G])
        T = chain_b(cfg, q)
        p_b0 = np.array(cfg.p_b0_m)
        f_ref, n_ref = np.zeros(3), np.zeros(3)
        for i, m, c, _ in bodies(cfg):
            p = T[i][:3, :3] @ c + T[i][:3, 3]
            f_ref += m * g_b
            n_ref += np.cross(p - p_b0, m * g_b)
        R_b5, p_tip = T[6][:3, :3], T[6][:3, 3]
        f_ref += R_b5 @ f_tip
        n_ref += np.cross(p_tip - p_b0, R_b5 @ f_tip) + R_b5 @ n_tip
        zero = np.zeros(4)
        f0, n0 = arm.base_wrench(q, zero, zero, R_wb, np.zeros(3), np.zeros(3), np.zeros(3),
                                 f_tip, n_tip)
        np.testing.assert_allclose(f0, f_ref, atol=1e-12)
        np.testing.assert_allclose(n0, n_ref, atol=1e-12)
        # about the body origin instead of S0
        fb, nb = arm.base_wrench(q, zero, zero, R_wb, np.zeros(3), np.zeros(3), np.zeros(3),
                                 f_tip, n_tip, at_body_origin=True)
        np.testing.assert_allclose(fb, f_ref, atol=1e-12)
        np.testing.assert_allclose(nb, n_ref + np.cross(p_b0, f_ref), atol=1e-12)


def test_hover_level_pulls_down_and_pitches_nose_down():
    arm = MODELS["nominal"]
    z = np.zeros(4)
    f0, n0 = arm.base_wrench(z, z, z, np.eye(3), np.zeros(3), np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(f0, [0.0, 0.0, -0.18 * G], atol=1e-12)
    assert n0[1] > 0.2  # arm stretched forward along x_b: a positive moment about y_b (FLU)


def test_payload_at_rest_equals_its_weight_as_a_tip_force():
    cfg = NOMINAL
    empty, held = ArmModel(cfg), ArmModel(cfg)
    held.set_payload(0.03)
    rng = np.random.default_rng(11)
    z = np.zeros(4)
    for _ in range(10):
        q = rng.uniform(cfg.q_min_rad, cfg.q_max_rad)
        R_wb = rot_from_vec(rng.normal(size=3))
        R_b5 = empty.tip_pose_b(q)[0]
        w_5 = R_b5.T @ R_wb.T @ np.array([0.0, 0.0, -0.03 * G])
        a = held.base_wrench(q, z, z, R_wb, np.zeros(3), np.zeros(3), np.zeros(3))
        b = empty.base_wrench(q, z, z, R_wb, np.zeros(3), np.zeros(3), np.zeros(3), w_5)
        np.testing.assert_allclose(a[0], b[0], atol=1e-12)
        np.testing.assert_allclose(a[1], b[1], atol=1e-12)
    assert held.mass_kg == pytest.approx(0.21)
    held.set_payload(0.0)
    assert held.mass_kg == pytest.approx(0.18)


def test_base_wrench_accepts_tuples_and_returns_fresh_arrays():
    arm = MODELS["nominal"]
    s = random_state(np.random.default_rng(5))
    ref = arm.base_wrench(**s)
    as_tuples = {k: (tuple(map(tuple, v)) if v.ndim == 2 else tuple(v)) for k, v in s.items()}
    got = arm.base_wrench(**as_tuples)
    np.testing.assert_allclose(got[0], ref[0], atol=0)
    np.testing.assert_allclose(got[1], ref[1], atol=0)
    before = got[0].copy()
    arm.base_wrench(**random_state(np.random.default_rng(6)))
    np.testing.assert_array_equal(got[0], before)


# ------------------------------------------------------------------------------- kinematics
@pytest.mark.parametrize("name", CONFIGS)
def test_forward_kinematics_matches_dh_product(name):
    cfg, arm = CONFIGS[name], MODELS[name]
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = rng.uniform(cfg.q_min_rad, cfg.q_max_rad)
        T = chain_b(cfg, q)
        R_b5, p_b = arm.tip_pose_b(q)
        np.testing.assert_allclose(R_b5, T[6][:3, :3], atol=1e-12)
        np.testing.assert_allclose(p_b, T[6][:3, 3], atol=1e-12)
        T_0tip = np.linalg.inv(T[0]) @ T[6]
        R_05, p_0 = arm.tip_pose_0(q)
        np.testing.assert_allclose(R_05, T_0tip[:3, :3], atol=1e-12)
        np.testing.assert_allclose(p_0, T_0tip[:3, 3], atol=1e-12)
        for i in range(1, 5):
            R, p = arm.frame_pose_b(q, f"joint{i}")
            np.testing.assert_allclose(p, T[i][:3, 3], atol=1e-12)
            np.testing.assert_allclose(R, T[i][:3, :3], atol=1e-12)
        p_wb, R_wb = rng.normal(size=3), rot_from_vec(rng.normal(size=3))
        R_w5, p_w = arm.tip_pose_w(q, p_wb, R_wb)
        np.testing.assert_allclose(p_w, p_wb + R_wb @ T[6][:3, 3], atol=1e-12)
        np.testing.assert_allclose(R_w5, R_wb @ T[6][:3, :3], atol=1e-12)


@pytest.mark.parametrize("name", CONFIGS)
def test_jacobian_matches_finite_differences(name):
    cfg, arm = CONFIGS[name], MODELS[name]
    rng = np.random.default_rng(2)
    h = 1e-6
    for _ in range(20):
        q = rng.uniform(cfg.q_min_rad, cfg.q_max_rad)
        J = arm.tip_jacobian_b(q)
        R0 = arm.tip_pose_b(q)[0]
        for k in range(4):
            dq = np.zeros(4)
            dq[k] = h
            Rp, pp = arm.tip_pose_b(q + dq)
            Rm, pm = arm.tip_pose_b(q - dq)
            np.testing.assert_allclose(J[0:3, k], (pp - pm) / (2 * h), atol=1e-8)
            W = (Rp - Rm) / (2 * h) @ R0.T  # skew(omega) for a unit rate of joint k
            np.testing.assert_allclose(J[3:6, k], [W[2, 1], W[0, 2], W[1, 0]], atol=1e-8)


@pytest.mark.parametrize("name", CONFIGS)
def test_ik_round_trip_within_limits(name):
    cfg, arm = CONFIGS[name], MODELS[name]
    rng = np.random.default_rng(4)
    margin = 0.05
    for _ in range(40):
        q_true = rng.uniform(np.array(cfg.q_min_rad) + margin, np.array(cfg.q_max_rad) - margin)
        target = arm.tip_pose_b(q_true)[1]
        res = arm.ik_tip_b(target)
        assert res.status is IkStatus.REACHED and res.reached, res
        assert np.all(res.q >= arm.q_min) and np.all(res.q <= arm.q_max)
        assert np.linalg.norm(arm.tip_pose_b(res.q)[1] - target) <= 1e-6
        # warm start near the answer: stays on the same branch
        warm = arm.ik_tip_b(target, q_true + rng.normal(size=4) * 0.01)
        assert warm.reached and np.linalg.norm(warm.q - q_true) < 0.05


def test_ik_world_target_for_a_vehicle_pose():
    arm = MODELS["nominal"]
    q_true = np.array([0.4, -0.6, 0.3, 0.9])
    p_wb, R_wb = np.array([1.0, -2.0, 0.8]), rot_from_vec(np.array([0.2, -0.4, 1.2]))
    target_w = arm.tip_pose_w(q_true, p_wb, R_wb)[1]
    res = arm.ik_tip_w(target_w, p_wb, R_wb)
    assert res.reached
    np.testing.assert_allclose(arm.tip_pose_w(res.q, p_wb, R_wb)[1], target_w, atol=1e-6)


def test_ik_reports_unreachable_targets():
    arm = MODELS["nominal"]
    far = arm.ik_tip_b([0.5, 0.0, 0.0])
    assert far.status is IkStatus.OUT_OF_REACH and not far.reached and far.error_m > 0.2
    # a target inside the reach sphere but behind narrow joint limits
    tight = ArmModel(dataclasses.replace(NOMINAL, q_min_rad=(-0.1,) * 4, q_max_rad=(0.1,) * 4))
    target = arm.tip_pose_b([2.0, 0.0, 0.0, 0.0])[1]
    res = tight.ik_tip_b(target)
    assert res.status is IkStatus.NOT_REACHED and not res.reached
    assert np.all(np.abs(res.q) <= 0.1 + 1e-15)
    assert res.error_m == pytest.approx(np.linalg.norm(tight.tip_pose_b(res.q)[1] - target))
    assert res.error_m > 0.1


# ------------------------------------------------------------------------------- mass props
@pytest.mark.parametrize("name", CONFIGS)
def test_com_and_inertia_match_direct_sum(name):
    cfg, arm = CONFIGS[name], MODELS[name]
    rng = np.random.default_rng(9)
    for _ in range(20):
        q = rng.uniform(cfg.q_min_rad, cfg.q_max_rad)
        T = chain_b(cfg, q)
        parts = [(m, T[i][:3, :3] @ c + T[i][:3, 3], T[i][:3, :3] @ I @ T[i][:3, :3].T)
                 for i, m, c, I in bodies(cfg)]
        mass = sum(m for m, _, _ in parts)
        com = sum(m * p for m, p, _ in parts) / mass
        inertia = sum(I + m * ((p - com) @ (p - com) * np.eye(3) - np.outer(p - com, p - com))
                      for m, p, I in parts)
        got_m, got_c, got_I = arm.com_and_inertia(q)
        assert got_m == pytest.approx(cfg.mass_kg, abs=1e-15)
        assert got_m == pytest.approx(mass, abs=1e-15)
        np.testing.assert_allclose(got_c, com, atol=1e-12)
        np.testing.assert_allclose(got_I, inertia, atol=1e-14)


# ------------------------------------------------------------------------------- config
def test_nominal_arm_weighs_the_paper_180_g():
    assert NOMINAL.mass_kg == pytest.approx(0.18, abs=1e-12)


@pytest.mark.parametrize("change, fragment", [
    ({"q_min_rad": [0.5, -1, -1, -1], "q_max_rad": [0.4, 1, 1, 1]}, "must be below"),
    ({"link_inertia_kgm2": [[1e-6, 1e-6, 1e-4, 0, 0, 0]] + [[1e-5, 1e-5, 1e-5, 0, 0, 0]] * 3},
     "triangle"),
    ({"q_b0": [1.0, 0.1, 0.0, 0.0]}, "unit quaternion"),
    ({"gripper_servo_id": 3}, "distinct"),
    ({"link_mass_kg": [0.06, -0.01, 0.03, 0.02]}, "below the minimum"),
])
def test_config_refuses_bad_values(change, fragment):
    with pytest.raises(ConfigError, match=fragment):
        load(ArmModelConfig, change)
    assert load(ArmModelConfig, {"gripper_servo_id": 5}).gripper_servo_id == 5


# ---------------------------------------------------------------- the spare degree of freedom
def _centring_cost(arm, q):
    u = (np.asarray(q) - arm._q_mid) / arm._q_half
    return float(np.sum(u[1:] ** 2))


def test_centring_step_keeps_the_tip_and_moves_away_from_the_limits():
    arm = MODELS["nominal"]
    rng = np.random.default_rng(7)
    for _ in range(30):
        q = rng.uniform(arm.q_min + 0.05, arm.q_max - 0.05)
        q1 = arm.centring_step(q, 1e-3)
        moved = np.linalg.norm(q1 - q)
        # along the null space: the tip moves by second order only
        assert np.linalg.norm(arm.tip_pose_b(q1)[1] - arm.tip_pose_b(q)[1]) <= 0.05 * moved + 1e-9
        assert _centring_cost(arm, q1) <= _centring_cost(arm, q) + 1e-12
    # joint 1 turns all round: never pulled towards its middle for its own sake
    q = np.array([2.5, 0.0, 0.0, 0.0])
    assert arm.centring_step(q, 0.01)[0] == pytest.approx(2.5, abs=1e-12)


# the tip goals in the body frame (mm) of circle-terrestrial-90 seed 1, every 0.2 s from 8.0 s:
# 9.4-10.4 s lie beyond the arm's reach across the body (|y| > 104 mm)
_WALL_GOALS_MM = [
    (170.1, -0.3, 31.8), (153.0, 5.7, 80.8), (148.8, 19.1, 88.4), (154.4, 37.3, 78.2),
    (154.5, 55.8, 80.0), (150.5, 82.6, 92.7), (145.0, 101.9, 106.3), (105.5, 109.8, 139.5),
    (107.4, 114.3, 135.6), (120.3, 115.6, 125.3), (122.8, 115.1, 125.3), (133.1, 112.9, 117.4),
    (144.4, 108.5, 110.0), (153.9, 98.8, 105.6), (163.5, 86.9, 99.8), (163.0, 78.6, 101.0),
    (162.8, 70.8, 94.2), (163.0, 64.7, 83.0), (169.7, 61.5, 57.3), (171.1, 56.1, 48.0),
    (166.4, 45.5, 59.4), (151.1, 30.3, 87.9), (130.4, 12.3, 114.1), (108.0, -3.0, 135.2),
    (96.9, -19.0, 143.4), (97.6, -36.0, 142.9), (108.0, -54.2, 136.4), (114.4, -73.8, 133.6),
    (114.8, -94.5, 134.0)]


def test_tracking_with_centring_escapes_the_joint_limit_trap():
    """A wall drawing (circle-terrestrial-90, seed 1): reaching for targets beyond the arm's
    reach pushed joints 3 and 4 into their limits, and there the warm-started IK stayed: the
    tip froze across the body while the target moved 15 cm back into reach. The same goals at
    250 Hz, warm-started as the tip tracker does: without centring the last 1.6 s end 9 cm
    off; with it the out-of-reach stretch costs ~1 cm and every later goal is reached."""
    arm = MODELS["nominal"]
    goals = np.array(_WALL_GOALS_MM) / 1000.0
    path = np.concatenate([np.linspace(goals[i], goals[i + 1], 50, endpoint=False)
                           for i in range(len(goals) - 1)])

    def errors(step):
        q = arm.ik_tip_b(goals[0], q0=[-0.98, 1.12, 0.0, 0.7]).q  # the drawing's first pose
        out = []
        for p in path:
            if step:
                q = arm.centring_step(q, step)
            res = arm.ik_tip_b(p, q0=q, tol_m=2e-6, max_iter=12, restarts=0)
            q = res.q
            out.append(res.error_m)
        return np.array(out)

    stuck, free = errors(0.0), errors(1.5 / 250)
    assert stuck[-400:].max() > 0.05  # the trap is real
    assert free[-400:].max() < 1e-5
    assert free.max() < 0.02
