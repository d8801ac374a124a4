"""15-state error-state EKF (IMU prediction, mocap pose update), latency-compensated.

Nominal state: p_w, v_w, q_wb (w first), gyro bias b_g, accel bias b_a. The 15-dim error state
[δp, δv, δθ, δb_g, δb_a] has the attitude error in the body frame (q_true = q ⊗ Exp(δθ)); after
every update the error is injected into the nominal state and reset to zero (multiplicative
EKF). The algebra is filterpy's `ExtendedKalmanFilter`'s (`ErrorStateKF` below is that form,
which the tests hold against filterpy); the filter the pipeline runs (`Ekf`) is compiled
(ekf_core, on ekf_kernels' arithmetic).

Latency: a mocap sample is stamped when it was taken and arrives ~6 ms later, after one or two
newer IMU samples. Every IMU step stores a snapshot (nominal, P, the IMU sample that led to it);
a late sample rewinds to the snapshot at/just before its stamp, propagates the remaining fraction
of that IMU interval, fuses, then replays the newer IMU samples (their snapshots are rewritten).
An IMU gap longer than 0.2 s is a stall: one sample integrated across it would cost more than a
restart from the next mocap pose (0.2 s at 1 m/s^2 of unmodelled acceleration: 2 cm, 0.2 m/s),
so the state restarts at the next sample (`ekf_core._restart_after_stall`); shorter gaps (a
loaded host, a burst on the link) are integrated across as any sample is.

World z up, body FLU, accel is specific force (+g on z_b at rest, level). Pure and deterministic:
time comes only from message stamps, nothing is random, nothing global.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from companion.config.params import EkfConfig
from companion.estimation import ekf_core as core
from companion.estimation import ekf_kernels as kernels
from companion.msgs import Header, ImuSample, MocapPose, StateEstimate

_MEAS_IDX = kernels.MEAS_IDX  # error-state components the mocap pose observes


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
    imu_stalls: int = 0  # IMU silent for more than 0.2 s: prediction restarted

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


assert [f.name for f in fields(EkfCounters)] == [
    "accepted", "gated", "invalid", "too_old", "imu_gaps", "imu_rejected", "resets", "decimated",
    "imu_stalls"]  # ekf_core.C_*: the same order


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
    """The estimator the pipeline drives: IMU samples in, mocap poses in, estimates out.

    The filter itself runs compiled (ekf_core: one call per sample, per pose and per
    estimate), on the algebra of `ErrorStateKF` and ekf_kernels; this class checks what is
    cheap to check in Python, keeps the history's buffer large enough and builds the
    messages."""

    def __init__(self, cfg: EkfConfig, gravity_mps2: float, history_capacity: int = 512):
        """`history_capacity`: the rewind buffer's first size (it grows as needed)."""
        self.cfg = cfg
        self._body_id = cfg.mocap_body_id
        self._max_extrap_ns = round(cfg.max_extrapolation_s * 1e9)
        self._state(core.new_state(cfg, gravity_mps2, max(history_capacity, 2 * core.MARGIN)))

    def _state(self, st: dict[str, np.ndarray]) -> None:
        self._st = st
        self._I = st["I"]
        self._X = st["X"]
        self._P = st["P"]
        # the arguments of every call, in order
        self._args = tuple(st[k] for k in ("I", "X", "P", "W", "HI", "HN", "HP", "PI", "PF"))
        self._room = len(st["HI"]) - core.MARGIN

    def _grow(self) -> None:
        """Twice the history buffer, so that the next call cannot fill it (a long history or
        a fast IMU: `history_s` at 4 kHz is 4000 snapshots)."""
        self._state(core.grown(self._st))

    # ------------------------------------------------------------------ inputs
    def on_imu(self, msg: ImuSample) -> None:
        if self._I.item(core.I_LEN) > self._room:
            self._grow()
        g, a = msg.gyro_b, msg.accel_b
        core.on_imu(*self._args, msg.header.stamp_ns, g[0], g[1], g[2], a[0], a[1], a[2])

    def on_mocap(self, msg: MocapPose) -> bool:
        """Fuse a pose at its stamp. True if fused now; False if invalid, too old, gated, or held
        because it is newer than the newest IMU sample (then fused, or gated, when the IMU passes
        its stamp; the counters tell)."""
        q = msg.q_wb
        if not msg.valid or msg.body_id != self._body_id or len(q) != 4:
            self._I[core.C_INVALID] += 1
            return False
        if self._I.item(core.I_LEN) > self._room:
            self._grow()
        p = msg.p_w
        return core.on_mocap(*self._args, msg.header.stamp_ns, p[0], p[1], p[2], q[0], q[1],
                             q[2], q[3])

    # ------------------------------------------------------------------ outputs
    @property
    def counters(self) -> EkfCounters:
        """A copy of the counts so far."""
        c = self._I[core.I_COUNTERS:core.I_COUNTERS + len(fields(EkfCounters))].tolist()
        return EkfCounters(*c)

    @property
    def last_test_ratio(self) -> float:
        """The largest per-axis innovation test ratio of the last pose gated or fused."""
        return self._X.item(core.X_RATIO)

    @property
    def initialised(self) -> bool:
        return bool(self._I.item(core.I_INIT))

    @property
    def time_ns(self) -> int:
        """The time of the current state: the latest IMU sample's (or the initialising
        pose's)."""
        return self._I.item(core.I_T)

    @property
    def healthy(self) -> bool:
        return core.healthy_at(self._I, self._X, self._P, self._I.item(core.I_T))

    @property
    def covariance(self) -> np.ndarray:
        """A copy of the 15x15 error-state covariance at the latest IMU time."""
        return self._P.copy()

    def pos_std_m(self) -> float:
        return core.pos_std(self._P)

    def estimate(self, t_ns: int, stamp: Header) -> StateEstimate | None:
        """The state at t_ns, extrapolated from the latest IMU sample (at most
        `max_extrapolation_s`; beyond that the estimate is flagged unhealthy)."""
        if not self._I.item(core.I_INIT):
            return None
        p, v, q, w, bg, ba, std, healthy, age = core.estimate(self._I, self._X, self._P, t_ns)
        return StateEstimate.make(header=stamp, p_w=p, v_w=v, q_wb=q, omega_b=w,
                                  bias_gyro_b=bg, bias_accel_b=ba, pos_std_m=std,
                                  healthy=healthy, mocap_age_s=age)

    def imu_stale(self, t_ns: int) -> bool:
        """No IMU sample for longer than the estimate may extrapolate: an IMU stall (not
        before the first sample: an IMU that has not started is not a stall)."""
        I = self._I  # noqa: E741
        return I.item(core.I_PROP) != 0 and t_ns - I.item(core.I_T) > self._max_extrap_ns

