"""The simulated arm: servo model against the profile, encoder feedback, truth draw, and the
reaction wrench of the truth arm (static closed form, payload, momentum over a move)."""

import math
from dataclasses import replace

import numpy as np
import pytest

from companion.dynamics.arm_params import ArmModelConfig, quat_to_matrix
from sim.arm import SimArm, draw_truth_arm
from sim.profile import load_profile
from sim.servo_model import ServoModel

PROF = load_profile().arm
G = 9.80665
DT = 0.001
H = 0.5 * math.radians(PROF.backlash_deg)  # half the play
STILL = ((0.0, 0.0, 0.0),) * 3  # omega_b, domega_b, a_w


def _servo(q0=0.0, backlash=None):
    backlash = math.radians(PROF.backlash_deg) if backlash is None else backlash
    return ServoModel(PROF.servo_tau_s, PROF.servo_speed_max_radps, backlash, -2.0, 2.0, q0)


def _run(servo, goal, seconds, dt=DT):
    servo.set_goal(goal)
    qs, qds = [], []
    for _ in range(round(seconds / dt)):
        servo.step(dt)
        qs.append(servo.q)
        qds.append(servo.qd)
    return np.array(qs), np.array(qds)


def _arm(seed=3, nominal=None, **kw):
    return SimArm(nominal or ArmModelConfig(), PROF, np.random.default_rng(seed), G, **kw)


def _settle(arm, q, R=None, seconds=1.0):
    R = np.eye(3) if R is None else R
    arm.set_goals(q, arm.t_s)
    for _ in range(round(seconds / DT)):
        f, n = arm.step(DT, R, *STILL)
    return np.array(f), np.array(n)


def _rot(seed):
    q = np.random.default_rng(seed).normal(size=4)
    return quat_to_matrix(tuple(q / np.linalg.norm(q)))


# ------------------------------------------------------------------------------ servo model
@pytest.mark.parametrize("dt", [0.001, 0.0005])
def test_step_response_has_the_profile_time_constant(dt):
    step = 0.05  # rad: starts at 2.5 rad/s, below the speed limit throughout
    q, qd = _run(_servo(), step, 0.3, dt)
    t = dt * np.arange(1, len(q) + 1)
    final = step - H  # the output trails the motor by half the play
    err = final - q
    window = (t > 0.010) & (t < 0.080)
    slope = np.polyfit(t[window], np.log(err[window]), 1)[0]
    assert -1.0 / slope == pytest.approx(PROF.servo_tau_s, rel=0.01)
    assert q.max() <= final + 1e-12  # first order: no overshoot
    assert abs(q[-1] - final) < 1e-6
    assert qd.max() < PROF.servo_speed_max_radps


@pytest.mark.parametrize("goal", [1.5, -1.5])
def test_speed_limit_is_respected_and_reached(goal):
    q, qd = _run(_servo(), goal, 0.6)
    vmax = PROF.servo_speed_max_radps
    assert np.abs(qd).max() <= vmax + 1e-9
    assert np.abs(qd).max() >= vmax - 1e-9  # a 1.5 rad step saturates the loop
    # at 6 rad/s a third of the way takes at least 0.5 / 6 s
    first = np.argmax(np.abs(q) >= 0.5)
    assert (first + 1) * DT >= 0.5 / vmax - 1e-9
    assert abs(q[-1] - (goal - math.copysign(H, goal))) < 1e-6


def test_backlash_is_a_dead_band_on_reversal():
    s = _servo()
    _run(s, 0.1, 0.5)
    from_below = s.q
    assert from_below == pytest.approx(0.1 - H, abs=1e-9)
    # reversing by less than the full play moves the motor, not the output
    q, _ = _run(s, 0.1 - math.radians(0.2), 0.5)
    assert s.motor == pytest.approx(0.1 - math.radians(0.2), abs=1e-9)
    assert np.abs(q - from_below).max() == 0.0
    # past the play the output follows, now trailing from above
    _run(s, 0.1 - math.radians(1.0), 0.5)
    assert s.q == pytest.approx(0.1 - math.radians(1.0) + H, abs=1e-9)
    # the same goal approached from either side differs by the whole backlash
    _run(s, 0.1, 0.5)
    below = s.q
    _run(s, 0.3, 0.5)
    _run(s, 0.1, 0.5)
    assert s.q - below == pytest.approx(math.radians(PROF.backlash_deg), abs=1e-9)


def test_output_stays_within_the_joint_limits():
    s = ServoModel(0.02, 6.0, math.radians(0.3), -0.5, 0.5, 0.4)
    q, _ = _run(s, 3.0, 0.5)
    assert q.max() <= 0.5 and s.goal == 0.5
    q, _ = _run(s, -3.0, 0.5)
    assert q.min() >= -0.5


# ------------------------------------------------------------------------------ feedback
def test_encoder_reading_is_whole_ticks_with_one_tick_noise():
    arm = _arm()
    res = arm.tick_rad
    assert math.degrees(res) == pytest.approx(0.0879, abs=1e-4)
    arm.set_goals((1.2, -0.8, 0.6, 1.5), 0.0)
    offsets = []
    last_seq = 0
    for k in range(2000):
        arm.step(DT, np.eye(3), *STILL)
        if k % 4:
            continue
        t_ns = (k + 1) * 1_000_000
        msg = arm.sample(t_ns)
        assert msg.header.source == "servo" and msg.header.seq == last_seq + 1
        last_seq = msg.header.seq
        lat = msg.header.recv_ns - t_ns
        assert 0.5e6 <= lat <= 1.5e6
        assert msg.fresh == (True,) * 4
        for q_read, q_true, qd_read, qd_true in zip(msg.q, arm.q, msg.qd, arm.qd, strict=True):
            ticks = q_read / res
            assert ticks == pytest.approx(round(ticks), abs=1e-9)
            offsets.append(round(ticks) - round(q_true / res))
            assert abs(q_read - q_true) <= 1.5 * res + 1e-12
            assert abs(qd_read - qd_true) <= 0.5 * res + 1e-12
    counts = np.bincount(np.array(offsets) + 1, minlength=3)
    assert len(counts) == 3  # never beyond +-1 tick
    assert np.all(counts > 0.25 * len(offsets))  # and each of -1, 0, +1 occurs


# ------------------------------------------------------------------------------ truth draw
def test_truth_differs_from_nominal_within_the_profile_ranges():
    nom = ArmModelConfig()
    ratios, offsets = [], []
    for seed in range(300):
        tr = draw_truth_arm(nom, PROF, np.random.default_rng(seed))
        r = np.array([*tr.link_mass_kg, tr.gripper_mass_kg]) / np.array(
            [*nom.link_mass_kg, nom.gripper_mass_kg])
        ratios.append(r)
        # inertia scales with the mass: the same part, heavier
        for six_t, six_n, ri in zip([*tr.link_inertia_kgm2, tr.gripper_inertia_kgm2],
                                    [*nom.link_inertia_kgm2, nom.gripper_inertia_kgm2], r,
                                    strict=True):
            assert np.allclose(np.array(six_t), ri * np.array(six_n), rtol=1e-12, atol=0)
        offsets.append(np.linalg.norm(np.subtract(tr.p_b0_m, nom.p_b0_m)))
        assert replace(tr, link_mass_kg=nom.link_mass_kg, link_inertia_kgm2=nom.link_inertia_kgm2,
                       gripper_mass_kg=nom.gripper_mass_kg,
                       gripper_inertia_kgm2=nom.gripper_inertia_kgm2, p_b0_m=nom.p_b0_m) == nom
    ratios = np.array(ratios)
    f = PROF.mass_frac
    assert ratios.min() >= 1 - f and ratios.max() <= 1 + f
    assert ratios.min() < 1 - 0.9 * f and ratios.max() > 1 + 0.9 * f  # the range is used
    # each body drawn on its own: differences between bodies spread like two independent draws
    sigma = f / math.sqrt(3)
    assert np.all((ratios[:, 1:] - ratios[:, :1]).std(axis=0) > 1.0 * sigma)
    assert max(offsets) <= PROF.mount_offset_max_m
    assert max(offsets) > 0.9 * PROF.mount_offset_max_m


def test_same_seed_same_arm_and_readings():
    def run(seed):
        arm = _arm(seed)
        arm.set_goals((0.7, -0.4, 0.9, -1.0), 0.002)
        out = []
        for k in range(400):
            out.append(arm.step(DT, np.eye(3), (0.1, -0.2, 0.05), (0.3, 0.0, 0.0),
                                (0.0, 0.2, 0.1)))
            if k % 4 == 0:
                out.append(arm.sample(k * 1_000_000))
        return arm.truth_cfg, out

    a, b, c = run(11), run(11), run(12)
    assert a == b
    assert c[0] != a[0] and c[1] != a[1]


# ------------------------------------------------------------------------------ wrench
def _arm_com_b(arm):
    """Arm centre of mass in body from the link frames (not via com_and_inertia)."""
    cfg, model = arm.truth_cfg, arm.model
    q = np.array(arm.q)
    m_sum, moment = 0.0, np.zeros(3)
    for i in range(4):
        R, p = model.frame_pose_b(q, f"joint{i + 1}")
        m_sum += cfg.link_mass_kg[i]
        moment += cfg.link_mass_kg[i] * (p + R @ np.array(cfg.link_com_m[i]))
    R, p = model.frame_pose_b(q, "s5")
    m_sum += cfg.gripper_mass_kg
    moment += cfg.gripper_mass_kg * (p + R @ np.array(cfg.gripper_com_m))
    return m_sum, moment / m_sum


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_static_wrench_is_the_truth_arms_weight_and_its_moment(seed):
    com_b = (0.002, -0.003, 0.004)
    arm = _arm(seed, vehicle_com_b=com_b)
    R = _rot(seed)
    f_w, n_b = _settle(arm, (0.4, -0.9, 0.7, 1.1), R)
    m, c_b = _arm_com_b(arm)
    nom = ArmModelConfig()
    assert m == pytest.approx(arm.mass_kg, rel=1e-12)
    assert abs(m - nom.mass_kg) <= PROF.mass_frac * nom.mass_kg
    assert m != pytest.approx(nom.mass_kg, rel=1e-6)  # the truth, not the nominal
    assert np.allclose(f_w, (0.0, 0.0, -m * G), atol=1e-9)
    f_b = R.T @ f_w
    assert np.allclose(n_b, np.cross(c_b - np.array(com_b), f_b), atol=1e-9)


def test_payload_adds_its_weight_at_the_tip():
    arm = _arm(5)
    R = _rot(5)
    q = (-0.3, 0.8, -0.5, 0.6)
    f0, n0 = _settle(arm, q, R)
    m0 = arm.mass_kg
    arm.attach_payload(0.030)
    f1, n1 = _settle(arm, q, R, seconds=0.01)
    assert arm.mass_kg == pytest.approx(m0 + 0.030, rel=1e-12)
    assert np.allclose(f1 - f0, (0.0, 0.0, -0.030 * G), atol=1e-9)
    p_tip_b = np.array(arm.tip_w((0.0, 0.0, 0.0), np.eye(3)))
    assert np.allclose(n1 - n0, np.cross(p_tip_b, R.T @ (f1 - f0)), atol=1e-9)
    arm.release_payload()
    f2, n2 = _settle(arm, q, R, seconds=0.01)
    assert np.allclose(f2, f0, atol=1e-12) and np.allclose(n2, n0, atol=1e-12)


def test_tip_in_world_follows_the_vehicle_pose():
    arm = _arm(6)
    _settle(arm, (0.2, 0.5, -0.4, 0.9))
    R = _rot(6)
    p = np.array([0.3, -1.0, 1.5])
    tip_b = np.array(arm.tip_w((0.0, 0.0, 0.0), np.eye(3)))
    assert np.allclose(arm.tip_w(p, R), p + R @ tip_b, atol=1e-12)
    # the mount offset moves the tip: truth tip differs from the nominal arm's at the same q
    from companion.dynamics.arm import ArmModel
    nominal_tip = ArmModel(ArmModelConfig()).tip_pose_b(np.array(arm.q))[1]
    assert 0.0 < np.linalg.norm(tip_b - nominal_tip) <= PROF.mount_offset_max_m + 1e-12


def test_move_from_rest_to_rest_hands_no_net_momentum_to_the_vehicle():
    """Over a move that starts and ends at rest the arm's momentum is unchanged, so the force on
    the vehicle integrates to the weight alone; a wrench that dropped qd or qdd would not."""
    arm = _arm(7)
    _settle(arm, (0.0, 0.0, 0.0, 0.0))
    m = arm.mass_kg
    arm.set_goals((1.5, -1.2, 1.0, 1.8), arm.t_s)
    impulse = np.zeros(3)
    peak = 0.0
    for _ in range(1500):
        f, _ = arm.step(DT, np.eye(3), *STILL)
        dyn = np.array(f) + (0.0, 0.0, m * G)
        impulse += dyn * DT
        peak = max(peak, float(np.linalg.norm(dyn)))
    assert peak > 0.5  # the move pushes the vehicle hard ...
    assert np.linalg.norm(impulse) < 1e-3 * peak * 1.5  # ... and nets to nothing


# ------------------------------------------------------------------------------ commands
def test_goals_take_effect_at_their_time():
    arm = _arm(8)
    arm.set_goals((0.5, 0.0, 0.0, 0.0), 0.010)
    for _ in range(10):
        arm.step(DT, np.eye(3), *STILL)
    assert arm.q[0] == 0.0 and arm.servos[0].motor == 0.0
    arm.step(DT, np.eye(3), *STILL)
    assert arm.servos[0].motor > 0.0  # the motor starts (the output follows past the play)
    with pytest.raises(ValueError):
        arm.set_goals((0.1, 0.2), 0.0)


def test_gripper_closes_at_its_travel_rate():
    with pytest.raises(ValueError):
        _arm(9).set_gripper(True, 0.0)
    arm = _arm(9, nominal=replace(ArmModelConfig(), gripper_servo_id=5))
    arm.set_gripper(True, 0.0)
    for _ in range(round(0.5 * PROF.gripper_travel_s / DT)):
        arm.step(DT, np.eye(3), *STILL)
    assert arm.gripper_closure == pytest.approx(0.5, abs=1e-9) and not arm.gripper_closed
    for _ in range(round(0.6 * PROF.gripper_travel_s / DT)):
        arm.step(DT, np.eye(3), *STILL)
    assert arm.gripper_closed
    arm.set_gripper(False, arm.t_s)
    for _ in range(round(1.1 * PROF.gripper_travel_s / DT)):
        arm.step(DT, np.eye(3), *STILL)
    assert arm.gripper_closure == 0.0


def test_optional_acceleration_limit_trims_the_onset_only():
    s = ServoModel(PROF.servo_tau_s, PROF.servo_speed_max_radps, 0.0, -2.0, 2.0,
                   accel_max_radps2=500.0)
    q, qd = _run(s, 1.0, 0.6)
    qdd = np.diff(np.concatenate([[0.0], qd])) / DT
    assert np.abs(qdd).max() <= 500.0 + 1e-6
    assert qd.max() == pytest.approx(PROF.servo_speed_max_radps, abs=1e-9)
    assert abs(q[-1] - 1.0) < 1e-6 and q.max() <= 1.0 + 1e-12  # decel (<= 300) never binds
    # the profile's default has no limit: a saturating step jumps to full speed in one step
    _, qd0 = _run(_servo(backlash=0.0), 1.0, 0.01)
    assert qd0[0] == pytest.approx(PROF.servo_speed_max_radps)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_wrench_of_the_resting_arm_is_pinocchios_rnea(seed):
    """With every joint still, the arm's wrench comes from its composite inertia (Newton-Euler of
    one rigid body): the same as RNEA with qd = qdd = 0, under rotation, angular acceleration
    and any apparent acceleration, with and without a payload."""
    rng = np.random.default_rng(seed)
    arm = _arm(seed=seed)
    for payload in (0.0, 0.03):
        arm.attach_payload(payload)
        q = rng.uniform(-1.0, 1.0, 4)
        for s, qi in zip(arm.servos, q, strict=True):
            s.q = float(qi)
        zeros = np.zeros(4)
        for _ in range(5):
            w, dw = rng.normal(size=3) * 2.0, rng.normal(size=3) * 20.0
            a = rng.normal(size=3) * 3.0 + (0.0, 0.0, G)
            f, n = arm.model.base_wrench_b(np.array([s.q for s in arm.servos]), zeros, zeros,
                                           w, dw, a, at_body_origin=True)
            got = arm._rigid_wrench_b(tuple(w), tuple(dw), tuple(a))
            assert got == pytest.approx(np.concatenate([f, n]), rel=1e-9, abs=1e-12)


def test_resting_arm_takes_the_rigid_wrench_and_a_moving_one_rnea():
    arm = _arm(seed=4)
    _settle(arm, (0.3, -0.2, 0.4, 0.1))
    calls = []
    rnea = arm.model.base_wrench_b
    arm.model.base_wrench_b = lambda *a, **k: calls.append(1) or rnea(*a, **k)
    arm.step_q(DT, (1.0, 0.0, 0.0, 0.0), (0.1, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, G))
    assert not calls
    arm.set_goals((0.5, -0.2, 0.4, 0.1), arm.t_s)
    arm.step_q(DT, (1.0, 0.0, 0.0, 0.0), (0.1, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, G))
    assert calls
