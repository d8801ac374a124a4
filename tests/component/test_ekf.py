"""EKF on synthetic sensors with the realism profile's noise, biases, latency, loss and occlusion.

The generator below is independent of the filter: analytic trajectories (sums of sinusoids for
position and Euler angles, closed-form derivatives), an IMU sampled instantaneously at its stamp
(specific force in FLU, +g on z at rest), mocap stamped when taken and delivered 6 ± 1 ms later,
IMU delivered 2 ± 1 ms later (MAVLink), events handed to the filter in arrival order and the
estimate read at 250 Hz tick times against the truth at the tick.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter

from companion.config.params import EkfConfig
from companion.dynamics import frames as quat
from companion.estimation import ekf_core as core
from companion.estimation.ekf import Ekf, ErrorStateKF
from companion.msgs import Header, ImuSample, MocapPose

G = 9.80665
IMU_NS = 4_000_000  # 250 Hz
MOCAP_HZ = 240.0
GYRO_SIGMA = math.hypot(0.02, 2.4e-4 * math.sqrt(250.0))  # vibration + white density per sample
ACCEL_SIGMA = math.hypot(0.3, 2e-3 * math.sqrt(250.0))
GYRO_RW, ACCEL_RW = 1e-5, 1e-4
MOCAP_POS_SIGMA, MOCAP_ATT_SIGMA = 2e-4, math.radians(0.1)
WARMUP_S = 2.0  # initial velocity and biases unknown: skip their convergence in the RMSE


@dataclasses.dataclass
class Traj:
    """Per axis: constant + rate·t + Σ A·sin(ω t + φ); axes x, y, z then yaw, pitch, roll."""

    terms: list[tuple[float, float, list[tuple[float, float, float]]]]

    def eval(self, t: np.ndarray, axis: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c, rate, sines = self.terms[axis]
        x, xd, xdd = c + rate * t, np.full_like(t, rate), np.zeros_like(t)
        for a, w, ph in sines:
            x = x + a * np.sin(w * t + ph)
            xd = xd + a * w * np.cos(w * t + ph)
            xdd = xdd - a * w * w * np.sin(w * t + ph)
        return x, xd, xdd


HOVER = Traj([(0.1, 0.0, [(0.02, 1.3, 0.0), (0.005, 3.1, 1.0)]),
              (-0.2, 0.0, [(0.02, 1.1, 0.5)]),
              (1.0, 0.0, [(0.01, 0.9, 2.0)]),
              (0.3, 0.0, [(0.05, 0.7, 0.0)]),
              (0.0, 0.0, [(0.02, 1.7, 0.3)]),
              (0.0, 0.0, [(0.02, 1.9, 1.3)])])
# a circle of radius 1.8 m at 1/3 rad/s: 0.6 m/s, 0.2 m/s², yawing along, banked into the turn
OMEGA = 1.0 / 3.0
MOVING = Traj([(0.0, 0.0, [(1.8, OMEGA, math.pi / 2)]),
               (0.0, 0.0, [(1.8, OMEGA, 0.0)]),
               (1.0, 0.0, [(0.05, 0.8, 0.0)]),
               (0.0, OMEGA, [(0.03, 1.1, 0.0)]),
               (0.0, 0.0, [(0.01, 1.3, 0.0)]),
               (-0.2 / G, 0.0, [(0.01, 1.5, 0.0)])])


def truth(traj: Traj, t: np.ndarray):
    p, v, a = (np.stack(k, axis=1) for k in zip(*(traj.eval(t, i) for i in range(3)),
                                                 strict=True))
    (yaw, yd, _), (pit, pd, _), (rol, rd, _) = (traj.eval(t, i) for i in (3, 4, 5))
    q = np.array([quat.qfrom_euler_zyx(*e) for e in zip(yaw, pit, rol, strict=True)])
    # body rates of Z-Y-X Euler angles
    w = np.stack([rd - yd * np.sin(pit),
                  pd * np.cos(rol) + yd * np.cos(pit) * np.sin(rol),
                  -pd * np.sin(rol) + yd * np.cos(pit) * np.cos(rol)], axis=1)
    return p, v, a, q, w


@dataclasses.dataclass
class Sensors:
    traj: Traj = dataclasses.field(default_factory=lambda: HOVER)
    duration_s: float = 12.0
    seed: int = 0
    latency_ms: float = 6.0
    jitter_ms: float = 1.0
    loss: float = 0.005
    occlusions: tuple[tuple[float, float], ...] = ((8.0, 0.2),)  # (start s, length s)
    outliers_at: tuple[float, ...] = ()  # times of mocap samples replaced by gross errors
    invalid_at: tuple[float, ...] = ()  # times of samples flagged invalid


def make_events(s: Sensors):
    rng = np.random.default_rng(s.seed)
    t_imu = np.arange(1, int(s.duration_s * 1e9 / IMU_NS) + 1) * IMU_NS
    ts = t_imu * 1e-9
    _, _, a, q, w = truth(s.traj, ts)
    bg = rng.uniform(-1, 1, 3) * math.radians(0.5) + np.cumsum(
        rng.normal(0, GYRO_RW * math.sqrt(IMU_NS * 1e-9), (len(ts), 3)), axis=0)
    ba = rng.uniform(-1, 1, 3) * 0.05 + np.cumsum(
        rng.normal(0, ACCEL_RW * math.sqrt(IMU_NS * 1e-9), (len(ts), 3)), axis=0)
    events = []
    for k, tk in enumerate(t_imu):
        r = np.array(quat.rotmat(q[k]))
        f = r.T @ (a[k] + (0.0, 0.0, G)) + ba[k] + rng.normal(0, ACCEL_SIGMA, 3)
        g = w[k] + bg[k] + rng.normal(0, GYRO_SIGMA, 3)
        arrive = int(tk + 2e6 + rng.uniform(-1e6, 1e6))
        events.append((arrive, 0, ImuSample(
            header=Header(stamp_ns=int(tk), recv_ns=arrive, seq=k, source="px4.imu"),
            gyro_b=tuple(g.tolist()), accel_b=tuple(f.tolist()))))
    t_m = np.round(np.arange(1, int(s.duration_s * MOCAP_HZ)) * 1e9 / MOCAP_HZ).astype(np.int64)
    pm, _, _, qm, _ = truth(s.traj, t_m * 1e-9)
    for k, tk in enumerate(t_m):
        t = tk * 1e-9
        lost = rng.random() < s.loss
        if lost or any(a0 <= t < a0 + d for a0, d in s.occlusions):
            continue
        p = pm[k] + rng.normal(0, MOCAP_POS_SIGMA, 3)
        qk = quat.qmul(qm[k], quat.qexp(*rng.normal(0, MOCAP_ATT_SIGMA, 3)))
        if any(abs(t - to) < 0.5 / MOCAP_HZ for to in s.outliers_at):
            p = p + (0.05, -0.03, 0.02)
        if rng.random() < 0.5:  # mocap hands over either sign of the quaternion
            qk = tuple(-c for c in qk)
        valid = not any(abs(t - ti) < 0.5 / MOCAP_HZ for ti in s.invalid_at)
        arrive = int(tk + (s.latency_ms + rng.uniform(-s.jitter_ms, s.jitter_ms)) * 1e6)
        events.append((arrive, 1, MocapPose(
            header=Header(stamp_ns=int(tk), recv_ns=arrive, seq=k, source="mocap"),
            body_id=1, p_w=tuple(p.tolist()), q_wb=tuple(qk), valid=valid)))
    events.sort(key=lambda e: (e[0], e[1]))
    return events, (bg, ba)


@dataclasses.dataclass
class Run:
    t: np.ndarray
    err_p: np.ndarray
    err_v: np.ndarray
    err_att_deg: np.ndarray
    healthy: np.ndarray
    pos_std: np.ndarray
    bias_err: tuple[np.ndarray, np.ndarray]  # final (gyro, accel) estimate - truth
    P_samples: list[np.ndarray]
    estimates: list
    ekf: Ekf

    def rmse(self, what: str, t0: float = WARMUP_S, t1: float = math.inf) -> float:
        m = (self.t >= t0) & (self.t < t1)
        e = getattr(self, what)[m]
        return float(np.sqrt(np.mean(np.sum(np.atleast_2d(e.T).T ** 2, axis=1))))


def run(s: Sensors, cfg: EkfConfig | None = None) -> Run:
    events, (bg, ba) = make_events(s)
    ekf = Ekf(cfg or EkfConfig(), G)
    ticks = np.arange(1, int(s.duration_s * 250)) * IMU_NS + 1_000_000
    p, v, _, q, _ = truth(s.traj, ticks * 1e-9)
    out = dict(t=[], p=[], v=[], att=[], ok=[], std=[])
    P_samples, estimates = [], []
    i = 0
    for k, tk in enumerate(ticks):
        while i < len(events) and events[i][0] <= tk:
            msg = events[i][2]
            if isinstance(msg, ImuSample):
                ekf.on_imu(msg)
            else:
                ekf.on_mocap(msg)
            i += 1
        est = ekf.estimate(int(tk), Header(stamp_ns=int(tk), recv_ns=int(tk), seq=k,
                                           source="core"))
        estimates.append(est)
        if est is None:
            continue
        out["t"].append(tk * 1e-9)
        out["p"].append(np.subtract(est.p_w, p[k]))
        out["v"].append(np.subtract(est.v_w, v[k]))
        out["att"].append(math.degrees(quat.qangle(est.q_wb, q[k])))
        out["ok"].append(est.healthy)
        out["std"].append(est.pos_std_m)
        if k % 50 == 0:
            P_samples.append(ekf.covariance)
    last = estimates[-1]
    kb = ticks[-1] // IMU_NS - 1
    return Run(np.array(out["t"]), np.array(out["p"]), np.array(out["v"]), np.array(out["att"]),
               np.array(out["ok"]), np.array(out["std"]),
               (np.subtract(last.bias_gyro_b, bg[kb]), np.subtract(last.bias_accel_b, ba[kb])),
               P_samples, estimates, ekf)


# ------------------------------------------------------------------------------ fixtures
@pytest.fixture(scope="module")
def hover_runs():
    return [run(Sensors(seed=seed, duration_s=15.0)) for seed in (0, 1, 2)]


@pytest.fixture(scope="module")
def moving_runs():
    wide = EkfConfig(gate_sigma=100.0)  # so the ablation measures the latency, not the gate
    s = Sensors(traj=MOVING, duration_s=8.0, seed=3, occlusions=())
    return (run(s, wide), run(s, dataclasses.replace(wide, latency_compensation=False)),
            run(s))


# ------------------------------------------------------------------------------ accuracy
def test_hover_accuracy(hover_runs):
    for r in hover_runs:
        pos, vel, att = r.rmse("err_p"), r.rmse("err_v"), r.rmse("err_att_deg")
        print(f"hover: pos {pos * 1e3:.3f} mm, vel {vel * 1e2:.3f} cm/s, att {att:.4f} deg")
        assert pos < 1e-3
        assert vel < 1e-2
        assert att < 0.3
        assert r.ekf.counters.gated == 0
        assert r.ekf.counters.resets == 0
        assert r.healthy[r.t > 0.1].all()


def test_moving_with_and_without_latency_compensation(moving_runs):
    on, off, default_gate = moving_runs
    pos_on, pos_off = on.rmse("err_p"), off.rmse("err_p")
    vel_on, vel_off = on.rmse("err_v"), off.rmse("err_v")
    print(f"moving 0.6 m/s: pos on {pos_on * 1e3:.3f} mm off {pos_off * 1e3:.3f} mm; "
          f"vel on {vel_on * 1e2:.3f} off {vel_off * 1e2:.3f} cm/s; "
          f"att on {on.rmse('err_att_deg'):.4f} off {off.rmse('err_att_deg'):.4f} deg")
    assert pos_on < 1e-3
    assert vel_on < 1e-2
    assert on.rmse("err_att_deg") < 0.3
    # 6 ms at 0.6 m/s is 3.6 mm of lag when the stamp is ignored (the IMU pulls half of it back)
    assert pos_off > 1e-3
    assert pos_off > 4 * pos_on
    assert vel_off > vel_on
    # the default gate changes nothing when the latency is compensated
    assert default_gate.ekf.counters.gated == 0
    assert default_gate.rmse("err_p") == pytest.approx(pos_on, rel=1e-9)


def test_occlusion_drift_and_growing_covariance(hover_runs):
    for r in hover_runs:
        during = (r.t >= 8.0) & (r.t < 8.2 + 0.008)  # through the last replay after it
        drift = np.max(np.linalg.norm(r.err_p[during], axis=1))
        before = r.pos_std[np.searchsorted(r.t, 7.99)]
        at_end = r.pos_std[np.searchsorted(r.t, 8.2)]
        print(f"200 ms occlusion: drift {drift * 1e3:.2f} mm, pos std {before * 1e3:.3f} -> "
              f"{at_end * 1e3:.3f} mm")
        assert drift < 0.02
        assert at_end > 3 * before  # coasting on the IMU: the covariance grows
        assert r.healthy[during].all()  # 200 ms is within the timeout


def test_biases_converge(hover_runs):
    for r in hover_runs:
        eg, ea = r.bias_err
        print(f"bias error gyro {np.degrees(eg)} deg/s, accel {ea} m/s^2")
        # turn-on biases are up to 0.5 deg/s and 0.05 m/s^2 per axis
        assert np.max(np.abs(eg)) < math.radians(0.1)
        assert np.max(np.abs(ea)) < 0.01
        std = np.sqrt(np.diag(r.P_samples[-1]))
        assert np.all(np.abs(eg) < 4 * std[9:12])  # and the filter knows how well
        assert np.all(np.abs(ea) < 4 * std[12:15])


def test_covariance_symmetric_positive_definite(hover_runs):
    for r in hover_runs:
        assert len(r.P_samples) > 50
        for P in r.P_samples:
            assert np.array_equal(P, P.T)
            assert np.linalg.eigvalsh(P).min() > 0.0


def test_error_consistent_with_covariance(hover_runs):
    # the filter neither lies about its accuracy nor is uselessly pessimistic
    for r in hover_runs:
        # pos_std_m is one axis; the error is the 3-D norm
        std3 = math.sqrt(3.0) * float(np.sqrt(np.mean(r.pos_std[r.t > WARMUP_S] ** 2)))
        ratio = r.rmse("err_p") / std3
        print(f"pos rmse / reported 3-D std: {ratio:.2f}")
        assert 0.6 < ratio < 1.5


# ------------------------------------------------------------------------------ faults
def test_outliers_are_gated_and_counted():
    times = tuple(3.0 + 0.37 * k for k in range(10))
    r = run(Sensors(duration_s=8.0, seed=5, outliers_at=times, invalid_at=(2.5, 2.6)),
            EkfConfig(mocap_fuse_hz=0.0))  # every frame fused, so every outlier meets the gate
    c = r.ekf.counters
    assert c.gated == len(times)
    assert c.invalid == 2
    assert c.resets == 0
    assert r.rmse("err_p") < 1e-3
    assert np.max(np.linalg.norm(r.err_p[r.t > WARMUP_S], axis=1)) < 2e-3


def test_unhealthy_after_timeout_and_back_when_mocap_returns():
    gap = (5.0, 1.5)
    r = run(Sensors(duration_s=9.0, seed=6, occlusions=(gap,)))
    cfg = EkfConfig()
    end = gap[0] + gap[1]
    assert r.healthy[(r.t > 1.0) & (r.t < gap[0] + cfg.mocap_timeout_s - 0.01)].all()
    assert not r.healthy[(r.t > gap[0] + cfg.mocap_timeout_s + 0.01) & (r.t < end)].any()
    assert r.healthy[r.t > end + 0.03].all()
    assert r.ekf.counters.resets == 0  # the covariance grew enough to accept the return
    assert np.max(np.linalg.norm(r.err_p[r.t > end + 0.5], axis=1)) < 2e-3
    ages = [e.mocap_age_s for e, t in zip(r.estimates[1:], r.t, strict=False)
            if gap[0] + 1.0 < t < end]
    assert min(ages) > 0.9


def test_deterministic():
    s = Sensors(duration_s=2.0, seed=7)
    a, b = run(s), run(s)
    assert a.estimates == b.estimates


def test_the_rewind_buffer_grows_and_compacts_without_changing_the_estimates():
    """A history of 1 s (~370 snapshots) in a buffer started at its smallest (grown 2x, twice)
    and in one with room to spare (compacted to its front now and then): the same estimates
    and covariances, to the bit."""
    cfg = EkfConfig(history_s=1.0)
    events, _ = make_events(Sensors(duration_s=6.0, seed=4))
    small, big = Ekf(cfg, G, history_capacity=0), Ekf(cfg, G, history_capacity=600)
    first = len(small._st["HI"])
    compactions, start = 0, 0
    for i, (_, kind, msg) in enumerate(events):
        for ekf in (small, big):
            if kind == 0:
                ekf.on_imu(msg)
            else:
                ekf.on_mocap(msg)
        compactions += big._I[core.I_START] < start
        start = big._I[core.I_START]
        if i % 97 == 0:
            t = msg.header.recv_ns
            assert small.estimate(t, hdr(t)) == big.estimate(t, hdr(t))
            assert np.array_equal(small.covariance, big.covariance)
    assert len(small._st["HI"]) == 4 * first and len(big._st["HI"]) == 600
    assert compactions >= 5 and big._I[core.I_LEN] > 300
    assert small.counters == big.counters and small.counters.accepted > 600


# ------------------------------------------------------------------------------ interface
def hdr(t_ns: int, source: str = "mocap") -> Header:
    return Header(stamp_ns=t_ns, recv_ns=t_ns, seq=0, source=source)


def imu(t_ns: int, accel=(0.0, 0.0, G)) -> ImuSample:
    return ImuSample(header=hdr(t_ns, "px4.imu"), gyro_b=(0.0, 0.0, 0.0), accel_b=accel)


def pose(t_ns: int, p=(0.0, 0.0, 1.0), q=quat.Q_IDENTITY, valid=True, body=1) -> MocapPose:
    return MocapPose(header=hdr(t_ns), body_id=body, p_w=p, q_wb=q, valid=valid)


def test_not_initialised_until_first_valid_pose():
    ekf = Ekf(EkfConfig(), G)
    q0 = quat.qexp(*(0.1, -0.2, 0.3))
    at_rest = quat.qrotate(quat.qconj(q0), (0.0, 0.0, G))  # specific force of the tilted body
    for k in range(1, 4):
        ekf.on_imu(imu(k * IMU_NS, accel=at_rest))
    assert ekf.estimate(4 * IMU_NS, hdr(0)) is None
    assert not ekf.healthy
    assert not ekf.on_mocap(pose(int(4.5 * IMU_NS), valid=False))
    assert not ekf.on_mocap(pose(int(4.5 * IMU_NS), body=7))
    assert not ekf.on_mocap(pose(int(4.5 * IMU_NS), q=(0.5, 0.0, 0.0, 0.0)))
    assert ekf.counters.invalid == 3
    assert ekf.on_mocap(pose(int(1.5 * IMU_NS), p=(1.0, 2.0, 3.0), q=tuple(-c for c in q0)))
    est = ekf.estimate(3 * IMU_NS, hdr(0))
    assert ekf.healthy and est.healthy
    assert quat.qangle(est.q_wb, q0) < 1e-9
    assert est.q_wb[0] > 0.0
    assert est.v_w == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    assert est.p_w == pytest.approx((1.0, 2.0, 3.0), abs=1e-12)
    assert est.pos_std_m > 0.0


def test_not_healthy_before_the_first_imu_sample():
    """A pose first (the IMU stream not started yet, or held until TIMESYNC converged): the
    state has not been propagated, so the estimate is not healthy, and not an IMU stall,
    until a sample comes. It used to be healthy for max_extrapolation_s after the pose, then
    stale (imu_stale logged, READY -> WAIT_ESTIMATOR -> READY at every start)."""
    cfg = EkfConfig()
    ekf = Ekf(cfg, G)
    assert ekf.on_mocap(pose(0))
    extrap = round(cfg.max_extrapolation_s * 1e9)
    for t in (0, extrap // 2, 2 * extrap, 3 * extrap):
        assert not ekf.estimate(t, hdr(t)).healthy
        assert not ekf.imu_stale(t)
    t1 = 3 * extrap + IMU_NS  # (a gap under 0.2 s: integrated, not a restart)
    ekf.on_imu(imu(t1))
    ekf.on_mocap(pose(t1 - IMU_NS // 2))  # still within the rewind window
    assert ekf.estimate(t1, hdr(t1)).healthy
    assert not ekf.imu_stale(t1 + extrap)
    assert ekf.imu_stale(t1 + extrap + 1)  # a stall once it had started


def test_too_old_and_out_of_order():
    cfg = EkfConfig()
    ekf = Ekf(cfg, G)
    ekf.on_mocap(pose(0))
    for k in range(1, 60):
        ekf.on_imu(imu(k * IMU_NS))
    assert ekf.on_mocap(pose(50 * IMU_NS + 1000))
    assert not ekf.on_mocap(pose(50 * IMU_NS + 1000))  # the same sample again
    assert not ekf.on_mocap(pose(49 * IMU_NS))  # older than the last fused
    assert ekf.counters.too_old == 2
    # a pose newer than the newest IMU sample waits for it
    assert not ekf.on_mocap(pose(60 * IMU_NS - 1000))
    assert ekf.counters.accepted == 2
    ekf.on_imu(imu(60 * IMU_NS))
    assert ekf.counters.accepted == 3
    hist = round(cfg.history_s * 1e9)
    ekf2 = Ekf(cfg, G)
    ekf2.on_mocap(pose(0))
    for k in range(1, 60):
        ekf2.on_imu(imu(k * IMU_NS))
    assert not ekf2.on_mocap(pose(59 * IMU_NS - hist - 2 * IMU_NS))  # beyond the buffer
    assert ekf2.counters.too_old == 1
    assert ekf2.on_mocap(pose(59 * IMU_NS - hist + IMU_NS))  # just inside it
    ekf2.on_imu(imu(58 * IMU_NS))  # out of order
    ekf2.on_imu(imu(70 * IMU_NS))  # a 44 ms gap
    assert ekf2.counters.imu_rejected == 1
    assert ekf2.counters.imu_gaps == 1


def test_rest_is_rest_and_extrapolation():
    ekf = Ekf(EkfConfig(mocap_fuse_hz=0.0), G)
    ekf.on_mocap(pose(0))
    for k in range(1, 100):
        ekf.on_imu(imu(k * IMU_NS))
        if k % 2 == 0:
            assert ekf.on_mocap(pose(k * IMU_NS - 6_000_000))
    est = ekf.estimate(99 * IMU_NS + 3_000_000, hdr(0))
    assert est.p_w == pytest.approx((0.0, 0.0, 1.0), abs=1e-9)
    assert est.v_w == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    # a constant upward specific force of 1 m/s² above g, extrapolated 10 ms past the last sample
    ekf.on_imu(imu(100 * IMU_NS, accel=(0.0, 0.0, G + 1.0)))
    v0 = ekf.estimate(100 * IMU_NS, hdr(0)).v_w[2]
    e = ekf.estimate(100 * IMU_NS + 10_000_000, hdr(0))
    assert e.v_w[2] - v0 == pytest.approx(0.01, rel=1e-6)
    assert e.healthy
    stale = ekf.estimate(100 * IMU_NS + 1_000_000_000, hdr(0))
    assert not stale.healthy  # the IMU stopped: no extrapolation for ever
    assert stale.v_w[2] - v0 == pytest.approx(0.05, rel=1e-6)


def test_update_is_filterpys_update():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(15, 15))
    P = a @ a.T * 1e-4 + np.eye(15) * 1e-6
    z = rng.normal(size=(6, 1)) * 1e-3
    kf, ref = ErrorStateKF(EkfConfig(), G), ErrorStateKF(EkfConfig(), G)
    kf.P, ref.P = P.copy(), P.copy()
    kf.update(z, kf.hjacobian, kf.hx)
    ExtendedKalmanFilter.update(ref, z, ref.hjacobian, ref.hx)
    assert np.allclose(kf.x, ref.x, rtol=0, atol=1e-12)
    assert np.allclose(kf.P, ref.P, rtol=1e-12, atol=1e-18)
    assert np.allclose(kf.K, ref.K, rtol=1e-10, atol=1e-15)


def test_update_pose_is_filterpys_update():
    """The pose update with H and R as selections gives filterpy's Joseph-form update."""
    rng = np.random.default_rng(1)
    a = rng.normal(size=(15, 15))
    P = a @ a.T * 1e-4 + np.eye(15) * 1e-6
    y = (rng.normal(size=6) * 1e-3).tolist()
    kf, ref = ErrorStateKF(EkfConfig(), G), ErrorStateKF(EkfConfig(), G)
    kf.P, ref.P = P.copy(), P.copy()
    dx = kf.update_pose(y)
    ExtendedKalmanFilter.update(ref, np.array(y).reshape(6, 1), ref.hjacobian, ref.hx)
    assert np.allclose(dx, ref.x[:, 0], rtol=0, atol=1e-12)
    assert np.allclose(kf.P, (ref.P + ref.P.T) / 2, rtol=1e-12, atol=1e-18)
    assert np.array_equal(kf.P, kf.P.T)
    assert not kf.x.any()  # the error state stays at zero: the correction is returned


def test_predict_is_filterpys_predict():
    """One step with cached Q and folded symmetrisation against filterpy's predict, for the
    IMU period and for a rewind's fraction of it (two different Q)."""
    rng = np.random.default_rng(2)
    a = rng.normal(size=(15, 15))
    P = a @ a.T * 1e-4
    kf, ref = ErrorStateKF(EkfConfig(), G), ErrorStateKF(EkfConfig(), G)
    kf.P, ref.P = P.copy(), P.copy()
    for dt in (0.004, 0.0013, 0.004):
        u = ((0.01, -0.02, 0.03), (0.2, -0.1, G + 0.3), dt, 0.004)
        kf.predict(u)
        ExtendedKalmanFilter.predict(ref, u)
        ref.P = (ref.P + ref.P.T) * 0.5
        assert np.allclose(kf.P, ref.P, rtol=1e-12, atol=1e-18)
        assert np.array_equal(kf.Q, ref.Q)
        assert kf.nom == ref.nom


def test_mocap_decimated_to_the_fusion_rate():
    """240 Hz frames, 120 Hz fusion: every other frame is fused, the rest counted."""
    ekf = Ekf(EkfConfig(mocap_fuse_hz=120.0), G)
    ekf.on_mocap(pose(0))
    period = 1e9 / 240
    k = 0
    fused = 0
    for j in range(1, 240):
        stamp = round(j * period)
        while k * IMU_NS < stamp + 6_000_000:  # the frame arrives 6 ms after it was taken
            k += 1
            ekf.on_imu(imu(k * IMU_NS))
        fused += ekf.on_mocap(pose(stamp))
    assert ekf.counters.accepted == fused + 1  # + the initialising pose
    assert ekf.counters.decimated == 239 - fused
    assert 115 <= fused <= 121


def test_propagation_skips_only_zeros_of_f():
    """The compiled F P Fᵀ + Q multiplies only F's pattern entries: the strapdown writes no
    entry outside it (else the product would silently drop it), and on an F filled in its
    pattern the product is the dense one."""
    from companion.estimation import ekf_kernels as k

    F = np.zeros((15, 15))
    nom = (0.1, 0.2, 1.0, 0.3, -0.2, 0.1) + (0.9, 0.1, -0.3, 0.2) + (0.01, -0.02, 0.03) * 2
    k.strapdown(nom, (0.3, -0.2, 0.5), (0.4, 0.1, G + 0.7), 0.004, G, F)
    inside = np.zeros((15, 15), dtype=bool)
    for i in range(15):
        inside[i, k.F_COL[k.F_START[i]:k.F_START[i + 1]]] = True
    assert not F[~inside].any()
    rng = np.random.default_rng(7)
    a = rng.normal(size=(15, 15))
    P = a @ a.T
    Q = np.diag(rng.uniform(0, 1, 15))
    F = np.where(inside, rng.normal(size=(15, 15)), 0.0)
    out = k.propagate(F, P, Q)
    assert np.allclose(out, F @ P @ F.T + Q, rtol=1e-12, atol=1e-12)
    assert np.array_equal(out, out.T)

