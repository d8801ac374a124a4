"""15-state error-state EKF (IMU prediction, mocap pose update) on filterpy, latency-compensated.

Nominal state (plain floats, see `_NOM`): p_w, v_w, q_wb (w first), gyro bias b_g, accel bias b_a.
filterpy's `ExtendedKalmanFilter` holds the 15-dim error state [δp, δv, δθ, δb_g, δb_a] with the
attitude error in the body frame (q_true = q ⊗ Exp(δθ)); after every update the error is injected
into the nominal state and reset to zero (multiplicative EKF).

Latency: a mocap sample is stamped when it was taken and arrives ~6 ms later, after one or two
newer IMU samples. Every IMU step stores a snapshot (nominal, P, the IMU sample that led to it);
a late sample rewinds to the snapshot at/just before its stamp, propagates the remaining fraction
of that IMU interval, fuses, then replays the newer IMU samples (their snapshots are rewritten).

World z up, body FLU, accel is specific force (+g on z_b at rest, level). Pure and deterministic:
time comes only from message stamps, nothing is random, nothing global.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from companion.config.params import EkfConfig
from companion.dynamics.frames import (
    qcanonical,
    qconj,
    qlog,
    qmul,
    qmul_exp,
    qnorm,
    qnormalize,
    qrotate,
)
from companion.estimation import ekf_kernels as kernels
from companion.msgs import Header, ImuSample, MocapPose, StateEstimate

# error-state layout
_P, _V, _TH, _BG, _BA = 0, 3, 6, 9, 12
# nominal layout: p 0:3, v 3:6, q 6:10, b_g 10:13, b_a 13:16
_NOM = 16
_MEAS_IDX = kernels.MEAS_IDX  # error-state components the mocap pose observes
_MEAS_ENUM = tuple(enumerate(_MEAS_IDX))

# An IMU gap this long is a stall: one sample integrated across it would cost more than a restart
# from the next mocap pose (0.2 s at 1 m/s^2 of unmodelled acceleration: 2 cm, 0.2 m/s). Shorter
# gaps (a loaded host, a burst on the link) are integrated across as any sample is.
_STALL_NS = 200_000_000


def _flat(rows_cols: list[tuple[int, int]]) -> np.ndarray:
    return np.array([r * 15 + c for r, c in rows_cols], dtype=np.intp)


# Entries of Q (diagonal blocks plus the p-v cross term of the accel noise).
_Q_IDX = _flat([(i, i) for i in range(15)] + [(i, i + 3) for i in range(3)]
               + [(i + 3, i) for i in range(3)])


@dataclass
class EkfCounters:
    accepted: int = 0  # mocap samples fused
    gated: int = 0  # rejected by the innovation gate
    invalid: int = 0  # flagged invalid, wrong body, non-finite or not a rotation
    too_old: int = 0  # older than the rewind buffer or than the last fused sample
    imu_gaps: int = 0  # IMU intervals longer than `imu_gap_s`
    imu_rejected: int = 0  # IMU samples non-finite or not newer than the previous one
    resets: int = 0  # pose reset to the measurement after gating for `mocap_timeout_s`
    decimated: int = 0  # skipped: closer to the previous fused sample than 1/mocap_fuse_hz
    imu_stalls: int = 0  # IMU silent for more than 0.2 s: prediction restarted (`_STALL_NS`)

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


class _Snap:
    """State right after `stamp_ns`, and the IMU sample used over the interval ending there."""

    __slots__ = ("stamp_ns", "nom", "P", "gyro", "accel", "period_ns")

    def __init__(self, stamp_ns: int, nom: tuple, P: np.ndarray, gyro: tuple, accel: tuple,
                 period_ns: int):
        self.stamp_ns = stamp_ns
        self.nom = nom
        self.P = P  # never mutated in place: filterpy and this module always build a new P
        self.gyro = gyro
        self.accel = accel
        self.period_ns = period_ns  # length of the whole IMU interval the sample covers


class ErrorStateKF(ExtendedKalmanFilter):
    """filterpy EKF whose `predict_x` runs the nonlinear strapdown and sets the Jacobian F.

    `u` of `predict` is (gyro_b, accel_b, dt_s, period_s): the sample, the step and the length of
    the IMU interval the sample stands for (a step can be a fraction of it during a rewind).
    """

    def __init__(self, cfg: EkfConfig, gravity_mps2: float):
        super().__init__(dim_x=15, dim_z=6)
        # a tuple of floats, replaced by every step (snapshots keep it without a copy)
        self.nom: tuple[float, ...] = (0.0,) * 6 + (1.0,) + (0.0,) * 9
        self.g = float(gravity_mps2)
        self._qa = cfg.accel_noise ** 2
        self._qg = cfg.gyro_noise ** 2
        self._qbg = cfg.gyro_bias_rw ** 2
        self._qba = cfg.accel_bias_rw ** 2
        self.Q[:] = 0.0
        # Q depends only on (dt, period), which take a handful of values (the IMU period and
        # the fractions a rewind cuts it into), so each is built once; never mutated after.
        self._Q_cache: dict[tuple[float, float], np.ndarray] = {}
        self.R = np.diag([cfg.mocap_pos_std_m ** 2] * 3 + [cfg.mocap_att_std_rad ** 2] * 3)
        self._R_diag = self.R.diagonal().copy()
        self.H = np.zeros((6, 15))
        for row, col in enumerate(_MEAS_IDX):
            self.H[row, col] = 1.0

    def predict_x(self, u=0) -> None:
        """filterpy's hook: the nominal strapdown step, and F (`ekf_kernels.strapdown`)."""
        gyro, accel, dt, period = u
        self.nom = kernels.strapdown(self.nom, gyro, accel, dt, self.g, self.F)
        self.Q = self._q(dt, period)

    def _q(self, dt: float, period: float) -> np.ndarray:
        Q = self._Q_cache.get((dt, period))
        return self._build_q(dt, period) if Q is None else Q

    def _build_q(self, dt: float, period: float) -> np.ndarray:
        # The per-sample noise σ of one IMU sample is spread over its interval as a density
        # σ²·period, so a rewound interval split in two pieces adds up to the same variance.
        qa = self._qa * period * dt
        qg = self._qg * period * dt
        qbg = self._qbg * dt
        qba = self._qba * dt
        qp = 0.25 * qa * dt * dt
        qpv = 0.5 * qa * dt
        Q = np.zeros((15, 15))
        Q.reshape(-1)[_Q_IDX] = (qp, qp, qp, qa, qa, qa, qg, qg, qg, qbg, qbg, qbg,
                                 qba, qba, qba, qpv, qpv, qpv, qpv, qpv, qpv)
        cache = self._Q_cache
        if len(cache) >= 64:  # irregular live IMU timing: keep the cache bounded
            cache.clear()
        cache[(dt, period)] = Q
        return Q

    def predict(self, u=0) -> None:
        """filterpy's `predict` (`predict_x`, then P = F P Fᵀ + Q) in one compiled call, P
        symmetric (see ekf_kernels), without its two defensive copies of x and P per call: P
        is never mutated in place here, so the prior is the new P itself."""
        gyro, accel, dt, period = u
        Q = self.Q = self._q(dt, period)
        self.nom, self.P = kernels.predict(self.nom, self.P, Q, self.F, gyro, accel, dt,
                                           self.g)
        self.x_prior = self.x
        self.P_prior = self.P

    def update(self, z, HJacobian, Hx, R=None, args=(), hx_args=(), residual=np.subtract):
        """filterpy's `update` (same algebra, Joseph form, same attributes), with one change: the
        6x6 innovation inverse uses numpy instead of `scipy.linalg.inv`, which measured ~1 ms
        per call on this shared 2-core box (OpenBLAS threads contending) against ~5 µs.
        `tests/component/test_ekf.py` checks it against the base class to 1e-12."""
        R = self.R if R is None else R
        H = HJacobian(self.x, *args)
        PHT = self.P @ H.T
        self.S = H @ PHT + R
        self.SI = np.linalg.inv(self.S)
        self.K = PHT @ self.SI
        self.y = residual(z, Hx(self.x, *hx_args))
        self.x = self.x + self.K @ self.y
        I_KH = self._I - self.K @ H
        self.P = I_KH @ self.P @ I_KH.T + self.K @ R @ self.K.T
        self._log_likelihood = self._likelihood = self._mahalanobis = None
        self.z = z.copy()
        self.x_post = self.x.copy()
        self.P_post = self.P.copy()

    def update_pose(self, y) -> list[float]:
        """`update` for the pose measurement (H selects `_MEAS_IDX`, R diagonal) with the
        error state at zero, as the multiplicative EKF keeps it between updates: the same
        algebra and Joseph form, compiled (`ekf_kernels.update_pose`), P symmetric, no
        bookkeeping copies. Returns the error-state correction K y as a list; x stays zero."""
        dx, self.P = kernels.update_pose(self.P, self._R_diag, tuple(y))
        return dx.tolist()

    def symmetrize(self) -> None:
        P = self.P
        self.P = (P + P.T) * 0.5  # a new array: snapshots may hold the old one

    def hjacobian(self, _x) -> np.ndarray:
        return self.H

    def hx(self, x) -> np.ndarray:
        return self.H @ x


class Ekf:
    """The estimator the pipeline drives: IMU samples in, mocap poses in, estimates out."""

    def __init__(self, cfg: EkfConfig, gravity_mps2: float):
        self.cfg = cfg
        self.kf = ErrorStateKF(cfg, gravity_mps2)
        self.counters = EkfCounters()
        self._gate2 = cfg.gate_sigma ** 2
        self._R_diag = (cfg.mocap_pos_std_m ** 2,) * 3 + (cfg.mocap_att_std_rad ** 2,) * 3
        self._hist_ns = round(cfg.history_s * 1e9)
        # 0.9: a frame that arrives a little early (jitter) is still taken
        self._min_gap_ns = round(0.9e9 / cfg.mocap_fuse_hz) if cfg.mocap_fuse_hz > 0 else 0
        self._gap_ns = round(cfg.imu_gap_s * 1e9)
        self._timeout_ns = round(cfg.mocap_timeout_s * 1e9)
        self._max_extrap_ns = round(cfg.max_extrapolation_s * 1e9)
        self._P0 = np.diag([cfg.mocap_pos_std_m ** 2] * 3 + [cfg.init_vel_std_mps ** 2] * 3
                           + [cfg.mocap_att_std_rad ** 2] * 3
                           + [cfg.init_gyro_bias_std ** 2] * 3
                           + [cfg.init_accel_bias_std ** 2] * 3)
        self._hist: list[_Snap] = []
        self._pre_init: list[tuple[int, tuple, tuple, int]] = []  # IMU seen before the first pose
        self._initialised = False
        self._t_ns = 0  # time of the current state
        # the state has been propagated by an IMU sample since it was initialised: before that
        # its time is a pose's, and a `t_ns - _t_ns` within max_extrapolation_s says nothing
        # about the IMU (healthy for 50 ms on the first pose, then stale until the IMU came)
        self._propagated = False
        self._imu_ns: int | None = None  # stamp of the latest IMU sample
        self._gyro: tuple = (0.0, 0.0, 0.0)
        self._accel: tuple = (0.0, 0.0, gravity_mps2)
        self._period_ns = 0
        self._last_fused_ns: int | None = None  # stamp of the latest fused (or reset) pose
        self._last_accept_ns: int | None = None
        self._held: tuple | None = None  # a pose newer than the newest IMU sample
        self.last_test_ratio = 0.0  # largest per-axis innovation test ratio of the last pose

    # ------------------------------------------------------------------ inputs
    def on_imu(self, msg: ImuSample) -> None:
        t = msg.header.stamp_ns
        g, a = msg.gyro_b, msg.accel_b
        fin = math.isfinite
        if not (fin(g[0]) and fin(g[1]) and fin(g[2]) and fin(a[0]) and fin(a[1]) and fin(a[2])) \
                or (self._imu_ns is not None and t <= self._imu_ns):
            self.counters.imu_rejected += 1
            return
        period = t - self._imu_ns if self._imu_ns is not None else 0
        if period > self._gap_ns:
            self.counters.imu_gaps += 1
        self._imu_ns, self._gyro, self._accel, self._period_ns = t, g, a, period
        if not self._initialised:
            self._pre_init.append((t, g, a, period))
            if len(self._pre_init) > 64:
                del self._pre_init[0]
            return
        if t <= self._t_ns:  # only right after initialising from a pose newer than the IMU
            return
        if t - self._t_ns > _STALL_NS:
            self._restart_after_stall(t, g, a, period)
            return
        self._step(t, g, a, period)
        held = self._held
        if held is not None and held[0] <= t:
            self._held = None
            self._fuse_at(*held)

    def on_mocap(self, msg: MocapPose) -> bool:
        """Fuse a pose at its stamp. True if fused now; False if invalid, too old, gated, or held
        because it is newer than the newest IMU sample (then fused, or gated, when the IMU passes
        its stamp; the counters tell)."""
        if not self._valid(msg):
            self.counters.invalid += 1
            return False
        p_m = msg.p_w
        stamp = msg.header.stamp_ns
        if not self._initialised:
            self._initialise(stamp, p_m, qcanonical(qnormalize(msg.q_wb)))
            return True
        last = self._last_fused_ns
        if last is not None and stamp <= last:
            self.counters.too_old += 1
            return False
        if last is not None and stamp - last < self._min_gap_ns:
            self.counters.decimated += 1  # see EkfConfig.mocap_fuse_hz
            return False
        q_m = qcanonical(qnormalize(msg.q_wb))  # only for the half of the poses fused
        if self.cfg.latency_compensation and stamp > self._t_ns:
            # newer than every IMU sample (mocap faster than the IMU link): hold it until the
            # IMU passes its stamp rather than extrapolating on stale rates
            if self._held is not None:
                self.counters.too_old += 1  # superseded before it could be fused
            self._held = (stamp, p_m, q_m)
            return False
        return self._fuse_at(stamp, p_m, q_m)

    def _fuse_at(self, stamp: int, p_m, q_m) -> bool:
        # ablation switch: without compensation the pose is fused as if it were taken now
        t_m = stamp if self.cfg.latency_compensation else self._t_ns
        hist = self._hist
        i = len(hist) - 1
        while i >= 0 and hist[i].stamp_ns > t_m:
            i -= 1
        if i < 0:
            self.counters.too_old += 1
            return False
        kf = self.kf
        base = hist[i]
        kf.nom = base.nom
        kf.P = base.P
        if t_m > base.stamp_ns:
            # the fraction of the next IMU interval up to the pose's stamp
            nxt = hist[i + 1]
            self._predict(nxt.gyro, nxt.accel, t_m - base.stamp_ns, nxt.period_ns)
        accepted = self._fuse(p_m, q_m)
        if not accepted and self._last_accept_ns is not None \
                and stamp - self._last_accept_ns > self._timeout_ns:
            # gated for longer than the timeout: the filter, not the mocap, is likely wrong
            self._reset_pose(p_m, q_m)
            self.counters.resets += 1
            accepted = True
        if not accepted:
            last = hist[-1]
            kf.nom, kf.P = last.nom, last.P
            return False
        self._last_fused_ns = self._last_accept_ns = stamp
        if t_m == base.stamp_ns:
            j = i
            base.nom, base.P = kf.nom, kf.P
        else:
            j = i + 1
            nxt = hist[j]
            hist.insert(j, _Snap(t_m, kf.nom, kf.P, nxt.gyro, nxt.accel, nxt.period_ns))
        for k in range(j + 1, len(hist)):  # replay the newer IMU samples
            s = hist[k]
            self._predict(s.gyro, s.accel, s.stamp_ns - hist[k - 1].stamp_ns, s.period_ns)
            s.nom, s.P = kf.nom, kf.P
        return True

    # ------------------------------------------------------------------ outputs
    @property
    def initialised(self) -> bool:
        return self._initialised

    @property
    def healthy(self) -> bool:
        return self._healthy_at(self._t_ns)

    @property
    def covariance(self) -> np.ndarray:
        """A copy of the 15x15 error-state covariance at the latest IMU time."""
        return self.kf.P.copy()

    def pos_std_m(self) -> float:
        item = self.kf.P.item  # P[0,0], P[1,1], P[2,2] as floats, no view or list
        return math.sqrt(max(item(0), item(16), item(32)))

    def estimate(self, t_ns: int, stamp: Header) -> StateEstimate | None:
        """The state at t_ns, extrapolated from the latest IMU sample (at most
        `max_extrapolation_s`; beyond that the estimate is flagged unhealthy)."""
        if not self._initialised:
            return None
        dt_ns = min(max(t_ns - self._t_ns, 0), self._max_extrap_ns)
        dt = dt_ns * 1e-9
        px, py, pz, vx, vy, vz, qw, qx, qy, qz, bgx, bgy, bgz, bax, bay, baz = self.kf.nom
        g, f = self._gyro, self._accel
        w = (wx, wy, wz) = (g[0] - bgx, g[1] - bgy, g[2] - bgz)
        q = (qw, qx, qy, qz)
        awx, awy, awz = qrotate(q, (f[0] - bax, f[1] - bay, f[2] - baz))
        awz -= self.kf.g
        h = 0.5 * dt * dt
        p = (px + vx * dt + awx * h, py + vy * dt + awy * h, pz + vz * dt + awz * h)
        v = (vx + awx * dt, vy + awy * dt, vz + awz * dt)
        if dt > 0.0:
            q = qmul_exp(q, wx * dt, wy * dt, wz * dt)
        imu_fresh = self._propagated and t_ns - self._t_ns <= self._max_extrap_ns
        age = (t_ns - self._last_accept_ns) * 1e-9 if self._last_accept_ns is not None else math.inf
        pos_std = self.pos_std_m()
        return StateEstimate.make(
            header=stamp, p_w=p, v_w=v, q_wb=qcanonical(q), omega_b=w,
            bias_gyro_b=(bgx, bgy, bgz), bias_accel_b=(bax, bay, baz), pos_std_m=pos_std,
            healthy=imu_fresh and self._healthy_at(t_ns, pos_std), mocap_age_s=age)

    # ------------------------------------------------------------------ internals
    def _healthy_at(self, t_ns: int, pos_std: float | None = None) -> bool:
        """`pos_std`: `pos_std_m()` when the caller already has it."""
        if not (self._initialised and self._last_accept_ns is not None
                and t_ns - self._last_accept_ns <= self._timeout_ns):
            return False
        return (self.pos_std_m() if pos_std is None else pos_std) <= self.cfg.max_pos_std_m

    def _valid(self, msg: MocapPose) -> bool:
        if not msg.valid or msg.body_id != self.cfg.mocap_body_id:
            return False
        q = msg.q_wb
        if not (_finite3(msg.p_w) and len(q) == 4 and _finite3(q) and math.isfinite(q[3])):
            return False
        return abs(qnorm(msg.q_wb) - 1.0) < 0.01  # a corrupt pose, not a rotation

    def _initialise(self, t_m: int, p_m, q_m) -> None:
        kf = self.kf
        kf.nom = (*p_m, 0.0, 0.0, 0.0, *q_m, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        kf.P = self._P0.copy()
        kf.x[:] = 0.0
        self._initialised = True
        self._t_ns = t_m
        self._propagated = False
        self._last_fused_ns = self._last_accept_ns = t_m
        self.counters.accepted += 1
        g, a, period = self._gyro, self._accel, self._period_ns
        self._hist = [_Snap(t_m, kf.nom, kf.P, g, a, period)]
        for t, g, a, period in self._pre_init:  # IMU samples taken after the pose
            if t > t_m:
                self._step(t, g, a, period)
        self._pre_init.clear()

    def _predict(self, gyro, accel, dt_ns: int, period_ns: int) -> None:
        dt = dt_ns * 1e-9
        self.kf.predict(u=(gyro, accel, dt, max(period_ns, dt_ns) * 1e-9))  # P symmetrised

    def _step(self, t: int, g, a, period: int) -> None:
        self._predict(g, a, t - self._t_ns, period)
        self._t_ns = t
        self._propagated = True
        hist = self._hist
        kf = self.kf
        hist.append(_Snap(t, kf.nom, kf.P, g, a, period))
        horizon = t - self._hist_ns
        while len(hist) > 2 and hist[1].stamp_ns <= horizon:
            del hist[0]

    def _fuse(self, p_m, q_m) -> bool:
        """Gate and fuse a pose into the filter's current state; False if gated."""
        kf = self.kf
        n = kf.nom
        q = (n[6], n[7], n[8], n[9])
        r = qlog(qmul(qconj(q), q_m))  # antipodal-safe: the shortest rotation
        y = (p_m[0] - n[0], p_m[1] - n[1], p_m[2] - n[2], r[0], r[1], r[2])
        d = kf.P.item  # P[i, i] is d(16 i)
        # PX4-style test ratio per axis: innov² / (gate² · innov_var); any > 1 rejects
        g2, rd = self._gate2, self._R_diag
        ratio = max([y[k] * y[k] / (g2 * (d(16 * i) + rd[k])) for k, i in _MEAS_ENUM])
        self.last_test_ratio = ratio
        if ratio > 1.0:
            self.counters.gated += 1
            return False
        self._inject(kf.update_pose(y))  # Joseph form inside
        self.counters.accepted += 1
        return True

    def _inject(self, dx: list[float]) -> None:
        """Move the error-state correction into the nominal state (the error stays zero)."""
        n = self.kf.nom
        self.kf.nom = (n[0] + dx[0], n[1] + dx[1], n[2] + dx[2], n[3] + dx[3], n[4] + dx[4],
                       n[5] + dx[5], *qmul_exp((n[6], n[7], n[8], n[9]), dx[6], dx[7], dx[8]),
                       n[10] + dx[9], n[11] + dx[10], n[12] + dx[11], n[13] + dx[12],
                       n[14] + dx[13], n[15] + dx[14])
        # The reset Jacobian I - [δθ/2]x is skipped: δθ is ~1e-3 rad, its effect ~1e-6 relative.

    def imu_stale(self, t_ns: int) -> bool:
        """No IMU sample for longer than the estimate may extrapolate: an IMU stall (not
        before the first sample: an IMU that has not started is not a stall)."""
        return self._propagated and t_ns - self._t_ns > self._max_extrap_ns

    def _restart_after_stall(self, t: int, g, a, period: int) -> None:
        """The IMU was silent for longer than `_STALL_NS`. Integrating one
        sample across the gap would throw position and velocity off by v*gap + a*gap^2/2, so
        nothing is integrated across it: the state restarts at `t` with the pose it had, no
        velocity, the biases kept, and position, velocity and attitude uncertain enough that
        the next mocap pose is taken, not gated. The estimate is unhealthy (pos_std) until
        mocap has pulled it back in."""
        self.counters.imu_stalls += 1
        kf = self.kf
        kf.nom = kf.nom[:3] + (0.0, 0.0, 0.0) + kf.nom[6:]
        P = kf.P.copy()
        for i in range(9):  # position, velocity, attitude: decorrelated and wide
            P[i, :] = 0.0
            P[:, i] = 0.0
        for i in range(3):
            P[_P + i, _P + i] = 1.0  # (1 m)^2: wherever the stall let it drift
            P[_V + i, _V + i] = self.cfg.init_vel_std_mps ** 2
            P[_TH + i, _TH + i] = 0.1 ** 2  # PX4 kept it level; yaw may have moved
        kf.P = P
        self._t_ns = t
        self._held = None
        self._hist = [_Snap(t, kf.nom, kf.P, g, a, period)]

    def _reset_pose(self, p_m, q_m) -> None:
        """Take position and attitude from the pose; decorrelate them from the rest."""
        kf = self.kf
        kf.nom = (*p_m, *kf.nom[3:6], *q_m, *kf.nom[10:])
        P = kf.P.copy()
        for i in _MEAS_IDX:
            P[i, :] = 0.0
            P[:, i] = 0.0
            P[i, i] = self._P0[i, i]
        kf.P = P


def _finite3(v) -> bool:
    return math.isfinite(v[0]) and math.isfinite(v[1]) and math.isfinite(v[2])
