"""The contact-force MHE (paper IV-C, eqs. 20-23): Kalman-filter equivalence without constraints,
no pulling force after a contact loss, convergence on 30/60/90 deg surfaces with the profile's
noise, the nonlinear (ipopt) form, the configuration."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from companion.config.schema import describe, load
from companion.estimation.mhe import ContactMhe, MheConfig
from companion.estimation.mhe.model import rotmat_np
from companion.estimation.mhe.synthetic import make_stream, run

G = 9.80665


def _reference_kf(cfg: MheConfig, mass: float, st, k_end: int):
    """An independent KF in SI units (filterpy, Joseph form) on the MHE's linear model: eq. 1
    with u measured, F a random walk, the input noise linearised at the measured u."""
    kf = KalmanFilter(dim_x=9, dim_z=3)
    kf.H = np.hstack((np.eye(3), np.zeros((3, 6))))
    kf.R = np.eye(3) * cfg.mocap_pos_std_m ** 2
    out = []
    for k in range(k_end):
        if k == 0:
            kf.x = np.concatenate((st.p_w[0], np.zeros(6)))
            kf.P = np.diag([1.0] * 3 + [cfg.init_vel_std_mps ** 2] * 3
                           + [cfg.init_force_std_n ** 2] * 3)
        else:
            dt = (st.t_ns[k] - st.t_ns[k - 1]) * 1e-9
            r = rotmat_np(st.q_wb[k - 1])
            z, thr = r[:, 2], st.thrust_n[k - 1]
            b = (thr * z + st.arm_force_w[k - 1]) / mass - np.array((0, 0, G))
            cov = ((cfg.thrust_std_frac * thr) ** 2 * np.outer(z, z)
                   + (thr * cfg.tilt_std_rad) ** 2 * (np.eye(3) - np.outer(z, z))) / mass ** 2
            cov += cfg.accel_std_mps2 ** 2 * np.eye(3)
            f = np.eye(9)
            f[0:3, 3:6] = dt * np.eye(3)
            f[0:3, 6:9] = dt * dt / (2 * mass) * np.eye(3)
            f[3:6, 6:9] = dt / mass * np.eye(3)
            gm = np.vstack((0.5 * dt * dt * np.eye(3), dt * np.eye(3)))
            q = np.zeros((9, 9))
            q[0:6, 0:6] = gm @ cov @ gm.T
            q[6:9, 6:9] = cfg.force_rw_n_per_sqrt_s ** 2 * dt * np.eye(3)
            kf.F, kf.Q = f, q
            kf.predict(u=np.concatenate((0.5 * dt * dt * b, dt * b, np.zeros(3))),
                       B=np.eye(9))
        kf.update(st.p_w[k])
        out.append(kf.x.copy())
    return np.array(out)


def test_unconstrained_mhe_equals_the_kalman_filter():
    """With no constraint the window's newest state is the KF posterior (arrival cost = the KF
    prior at the window's first node): to 1e-9 N and 1e-9 m, on the realistic stream (varying
    dt from lost frames, contact onset)."""
    cfg = MheConfig(friction_cone=False, noise_bound_sigma=0.0, force_bound_n=1e4)
    st = make_stream(60.0, seed=3, t_approach=0.5, t_roll=0.6)
    mhe = ContactMhe(cfg, st.mass_nominal)
    sols, idx = run(mhe, st, every=7)
    ref = _reference_kf(cfg, st.mass_nominal, st, len(st.t_ns))
    checked = 0
    for s, k in zip(sols, idx, strict=True):
        if s.status == "warmup":
            continue
        assert s.status == "ok"
        np.testing.assert_allclose(s.force_w, ref[k, 6:9], rtol=0, atol=1e-9)
        np.testing.assert_allclose(s.p_w, ref[k, 0:3], rtol=0, atol=1e-9)
        np.testing.assert_allclose(s.v_w, ref[k, 3:6], rtol=0, atol=1e-9)
        checked += 1
    assert checked > 20
    # and the force is really being estimated (the comparison is not between two zeros)
    assert np.linalg.norm(sols[-1].force_w - st.force_true_w[idx[-1]]) < 1.0
    assert np.linalg.norm(sols[-1].force_w) > 5.0


def test_velocity_rows_keep_the_equivalence():
    """Velocity measurements on some nodes (the paper's h measures V too): still the filter's
    answer, and the velocity is fused (the estimate moves towards a biased velocity)."""
    st = make_stream(30.0, seed=2, t_approach=0.5, t_roll=0.4, noise=False)
    cfg = MheConfig(friction_cone=False, noise_bound_sigma=0.0)
    a, b = ContactMhe(cfg, st.mass_nominal), ContactMhe(cfg, st.mass_nominal)
    for k in range(len(st.t_ns)):
        args = (int(st.t_ns[k]), tuple(st.p_w[k]), st.q_wb[k], float(st.thrust_n[k]),
                tuple(st.arm_force_w[k]))
        v = tuple(st.v_true_w[k] + 0.05) if k % 3 == 0 else None  # 5 cm/s off
        a.push(*args, v_w=v)
        b.push(*args)
    sa = a.solve()
    x, _ = a.filter_state()
    np.testing.assert_allclose(sa.force_w, x[6:9], atol=1e-9)
    np.testing.assert_allclose(sa.v_w, x[3:6], atol=1e-9)
    assert np.mean(np.subtract(sa.v_w, b.solve().v_w)) > 1e-3


def test_contact_loss_never_reports_a_pulling_force():
    """After the contact ends (F = 0 true) the unconstrained filter's force wanders to pulling
    values; the MHE's stays in the friction cone about the held normal, so it never pulls."""
    st = make_stream(60.0, seed=1, t_approach=0.5, t_roll=1.5, t_loss=1.5)
    mhe = ContactMhe(MheConfig(), st.mass_nominal)
    n = st.normal_w
    kf_min, pulls, after = math.inf, [], 0
    for k in range(len(st.t_ns)):
        mhe.push(int(st.t_ns[k]), tuple(st.p_w[k]), st.q_wb[k], float(st.thrust_n[k]),
                 tuple(st.arm_force_w[k]))
        if k % 2:
            continue
        s = mhe.solve()
        assert s.ok
        if st.t_ns[k] < st.t_loss_ns:
            continue
        after += 1
        pulls.append(float(np.dot(s.force_w, n)))
        x, _ = mhe.filter_state()
        kf_min = min(kf_min, float(np.dot(x[6:9], n)))
        if st.t_ns[k] > st.t_loss_ns + 0.3e9:
            assert not s.contact and not s.converged and s.confidence == 0.0
    assert after > 100
    assert kf_min < -0.05  # the filter alone would have pulled
    assert min(pulls) >= -1e-9, min(pulls)


@pytest.mark.parametrize("gamma_deg", [30.0, 60.0, 90.0])
def test_converges_on_inclined_surfaces(gamma_deg):
    """The profile's sensor noise (mocap 0.2 mm at 240 Hz with lost frames, EKF attitude error),
    a 2 % thrust bias seen through the thrust scale learnt in free flight, +2 % mass, rolling
    friction 30 % off nominal, lateral wheel friction: inclination RMS < 1 deg from 0.5 s after
    the contact, every estimate within 2 deg from then on, converged and confident."""
    st = make_stream(gamma_deg, seed=0, disturbance_n=0.0)
    assert abs(st.thrust_scale_est - 1.02 / 1.02) < 0.01  # the scale absorbed bias and mass
    mhe = ContactMhe(MheConfig(), st.mass_nominal)
    sols, idx = run(mhe, st, every=2)  # a solve per two mocap samples (120 Hz)
    t = (st.t_ns[idx] - st.t_contact_ns) * 1e-9
    err = np.degrees(np.array([s.inclination_rad for s in sols]) - st.gamma_rad)
    late = t >= 0.5
    assert np.all(np.isfinite(err[late]))
    assert np.sqrt(np.mean(err[late] ** 2)) < 1.0
    assert np.max(np.abs(err[late])) < 2.0
    conv = [tt for tt, s in zip(t, sols, strict=True) if s.converged]
    assert conv and conv[0] < 1.5
    assert all(s.converged for s, tt in zip(sols, t, strict=True) if tt > conv[0])
    assert all(s.status == "ok" for s, tt in zip(sols, t, strict=True) if tt > -0.5)
    # before the contact (once the start-up prior has been forgotten) there is none to report
    assert not any(s.contact for s, tt in zip(sols, t, strict=True) if -0.7 < tt < -0.1)


def test_a_wrong_cone_is_left_behind():
    """Told the floor (a cone about +z) while the contact is a wall: the constrained estimate
    still finds the wall (the cone is released or walks with the confident normal)."""
    st = make_stream(90.0, seed=5, disturbance_n=0.0, t_approach=0.5, t_roll=2.0)
    mhe = ContactMhe(MheConfig(), st.mass_nominal)
    mhe.push(int(st.t_ns[0]), tuple(st.p_w[0]), st.q_wb[0], float(st.thrust_n[0]),
             tuple(st.arm_force_w[0]))
    mhe.set_cone_normal((0.0, 0.0, 1.0))
    sols, _ = run(mhe, st, every=3, start=1)
    last = sols[-1]
    assert last.converged and last.cone_active
    assert abs(math.degrees(last.inclination_rad) - 90.0) < 1.0


def test_wheels_normal_beats_the_force_direction_under_lateral_friction():
    """Heading across a 60 deg slope the wheels hold ~m g sin(60) sideways: the force direction
    (the paper's reading) is off by degrees, the normal with the axle component removed is not.
    The force's readings alone (no plane fit: test_mhe_geometry.py)."""
    st = make_stream(60.0, seed=2, disturbance_n=0.0, heading0_deg=60.0, t_roll=2.0)
    errs = {}
    for model in ("wheels", "force"):
        mhe = ContactMhe(MheConfig(normal_model=model, geometry=False), st.mass_nominal)
        sols, idx = run(mhe, st, every=3)
        t = (st.t_ns[idx] - st.t_contact_ns) * 1e-9
        e = np.degrees(np.array([s.inclination_rad for s in sols]) - st.gamma_rad)
        errs[model] = float(np.sqrt(np.mean(e[t >= 0.5] ** 2)))
    assert errs["wheels"] < 1.0
    assert errs["force"] > 3.0


def test_nlp_form_agrees_with_the_qp():
    """The paper's nonlinear form (u estimated, ipopt) on the same data lands within 0.5 deg of
    the QP (the QP is its linearisation at the measured u)."""
    st = make_stream(60.0, seed=0, disturbance_n=0.0, t_approach=0.5, t_roll=1.2)
    out = {}
    for solver in ("qp", "nlp"):
        mhe = ContactMhe(MheConfig(solver=solver), st.mass_nominal)
        sols, _ = run(mhe, st, every=12)
        assert all(s.ok for s in sols)
        out[solver] = sols[-1]
    assert abs(out["qp"].inclination_rad - out["nlp"].inclination_rad) < math.radians(0.5)
    assert np.linalg.norm(np.subtract(out["qp"].force_w, out["nlp"].force_w)) < 0.5


def test_warm_start_does_not_change_the_answer():
    """Deterministic: solving every push (warm-started) or only now and then (cold) gives the
    same estimate at the same node."""
    st = make_stream(30.0, seed=4, t_approach=0.5, t_roll=0.8)
    a = ContactMhe(MheConfig(), st.mass_nominal)
    b = ContactMhe(MheConfig(), st.mass_nominal)
    sa, ia = run(a, st, every=1)
    sb, ib = run(b, st, every=40)
    by_k = dict(zip(ia.tolist(), sa, strict=True))
    for s, k in zip(sb, ib, strict=True):
        np.testing.assert_allclose(s.force_w, by_k[k].force_w, atol=1e-7)


def _lockstep(a, b, st, every=2, at=None):
    """Push the stream into both estimators, solve both every `every` pushes (calling at(k)
    first at push k): per solve (k, a's solution, b's, which of a's paths answered: 'window'
    (the unconstrained window), 'cone' (the cone nodes' QP), 'qp' or '' (warm-up, failed))."""
    out = []
    for k in range(len(st.t_ns)):
        if at is not None:
            at(k)
        for m in (a, b):
            m.push(int(st.t_ns[k]), tuple(st.p_w[k]), st.q_wb[k], float(st.thrust_n[k]),
                   tuple(st.arm_force_w[k]))
        if k % every == every - 1:
            c0 = (a.fast_solves, a.cone_solves, a.qp_solves)
            sa = a.solve()
            c1 = (a.fast_solves, a.cone_solves, a.qp_solves)
            path = next((p for p, x, y in zip(("window", "cone", "qp"), c0, c1, strict=True)
                         if y > x), "")
            out.append((k, sa, b.solve(), path if sa.ok else ""))
    return out


@pytest.mark.parametrize("noise_bound", [6.0, 2.5])
def test_shortcuts_are_the_qp_optimum_and_hand_over_when_constraints_bind(noise_bound):
    """The unconstrained window (an RTS pass over the arrival filter, smoother.py) answers while
    it satisfies every constraint; after a contact loss the cone binds (the filter would pull)
    and the cone nodes' QP (reduced.py) answers while the boxes stay clear; when a box might
    bind (the tight noise bound) the full QP does. Every answer is the QP-only MHE's."""
    st = make_stream(60.0, seed=1, t_approach=0.5, t_roll=1.0, t_loss=1.0)
    cfg = MheConfig(noise_bound_sigma=noise_bound)
    a = ContactMhe(cfg, st.mass_nominal)
    b = ContactMhe(dataclasses.replace(cfg, fast_path=False), st.mass_nominal)
    rows = _lockstep(a, b, st)
    by = {p: [r for r in rows if r[3] == p] for p in ("window", "cone", "qp")}
    assert len(by["window"]) > 100 and len(by["cone"]) > 50 and b.fast_solves == 0
    assert (len(by["qp"]) > 5) == (noise_bound < 3.0)
    both = [(sa, sb) for _, sa, sb, _ in rows if sa.ok and sb.ok]
    assert len(both) >= len(rows) - 2  # qrqp fails now and then at the apex (warm-start path)
    assert sum(not r[1].ok for r in rows) <= sum(not r[2].ok for r in rows)
    for sa, sb in both:
        assert sa.status == sb.status
        np.testing.assert_allclose(sa.force_w, sb.force_w, rtol=0, atol=1e-9)
        np.testing.assert_allclose(sa.p_w, sb.p_w, rtol=0, atol=1e-9)
        np.testing.assert_allclose(sa.v_w, sb.v_w, rtol=0, atol=1e-9)
    # the cone binds after the loss (a tight noise box while rolling too); the window comes
    # back now and then
    assert all(st.t_ns[k] >= st.t_loss_ns for k, *_ in by["cone"])
    assert any(st.t_ns[k] >= st.t_loss_ns for k, *_ in by["window"])
    assert all(sa.iterations == 0 for _, sa, _, _ in by["window"] + by["cone"])
    assert all(sa.iterations > 0 for _, sa, _, _ in by["qp"])


def test_fast_path_waits_out_a_mass_change():
    """After set_mass the window's older steps had the filter's old mass but the QP's new one:
    the QP answers until the window holds only new steps (then the fast path again), and the
    answers stay the QP-only MHE's."""
    st = make_stream(30.0, seed=2, t_approach=0.5, t_roll=0.4)
    a = ContactMhe(MheConfig(), st.mass_nominal)
    b = ContactMhe(MheConfig(fast_path=False), st.mass_nominal)
    k_mass = 150

    def at(k):
        if k == k_mass:
            a.set_mass(st.mass_nominal * 1.05)
            b.set_mass(st.mass_nominal * 1.05)
    rows = _lockstep(a, b, st, every=1, at=at)
    assert all(sa.ok and sb.ok for _, sa, sb, _ in rows)
    for k, sa, sb, path in rows:
        np.testing.assert_allclose(sa.force_w, sb.force_w, rtol=0, atol=1e-9)
        if k_mass <= k < k_mass + a.n - 1:  # the window still holds an old-mass step
            assert path == "qp"
        elif k > 2 * a.n:
            assert path == "window"


def test_config_is_described_and_validated():
    rows = list(describe(MheConfig))
    assert rows and all(r["desc"] for r in rows)
    assert all(r["unit"] or r["type"] in ("int", "bool", "str") or r["name"] in {
        "thrust_std_frac", "noise_bound_sigma", "mu_cone", "cone_release_sigma", "mu_roll",
        "mu_roll_spread", "geom_reject_sigma", "thrust_bias_frac"} for r in rows)
    assert load(MheConfig, {"horizon": 50}).horizon == 50
    with pytest.raises(ValueError):
        load(MheConfig, {"horizon": 1})
    with pytest.raises(ValueError):
        load(MheConfig, {"solver": "osqp"})
    assert dataclasses.replace(MheConfig(), horizon=50).horizon == 50


@pytest.mark.slow
@pytest.mark.parametrize("gamma_deg", [30.0, 60.0, 90.0])
def test_ten_seeds_with_the_profile_disturbance(gamma_deg):
    """The worst of 10 seeds with everything above plus the profile's unmodelled 0.1 N
    Ornstein-Uhlenbeck force (1 s): no estimator can tell it from the contact force, so at
    F_n >= 8 N it costs ~0.7 deg per axis. Bounds: the worst seed's RMS from 0.5 s < 1.5 deg,
    its surface estimate after 4 s of contact < 1 deg, its error 0.5 s after contact < 2 deg."""
    worst_rms, worst_end, worst_05 = 0.0, 0.0, 0.0
    for seed in range(10):
        st = make_stream(gamma_deg, seed=seed)
        sols, idx = run(ContactMhe(MheConfig(), st.mass_nominal), st, every=2)
        t = (st.t_ns[idx] - st.t_contact_ns) * 1e-9
        err = np.degrees(np.array([s.inclination_rad for s in sols]) - st.gamma_rad)
        worst_rms = max(worst_rms, float(np.sqrt(np.mean(err[t >= 0.5] ** 2))))
        worst_end = max(worst_end, abs(float(err[-1])))
        worst_05 = max(worst_05, abs(float(err[np.searchsorted(t, 0.5)])))
    print(f"gamma {gamma_deg}: worst RMS {worst_rms:.2f}, final {worst_end:.2f}, "
          f"at 0.5 s {worst_05:.2f} deg")
    assert worst_rms < 1.5
    assert worst_end < 1.0
    assert worst_05 < 2.0
