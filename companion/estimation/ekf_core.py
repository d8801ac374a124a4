"""The EKF's bookkeeping compiled by numba (`ekf.Ekf` is its Python face): one call per IMU
sample, per mocap pose and per estimate, the nominal state, covariance, rewind history and
counters held in arrays.

Why: with the arithmetic already compiled (ekf_kernels), the Python around it (snapshots, the
rewind search, the gate, the error injection, the extrapolated estimate) was ~3/4 of the EKF's
~30 us a tick. The algebra, the order of every float operation and the library calls (sqrt,
sin, cos, atan2 of the C library, as CPython's math uses) are those of the Python code it
replaces (frames.py's quaternion helpers are copied here as they are, on scalars), so the
estimates are the same to the last bit: the golden replay log checks it.

State arrays (`new_state`): `I` int64 (flags, times, the history's start and length, the
counters, the config's integers), `X` float64 (nominal state, the latest IMU sample, a held
pose, the config's floats), `P` the 15x15 covariance, `W` workspaces (F, Q, F P), the history
`HI` (stamp, IMU period), `HN` (nominal state, the IMU sample that led to it) and `HP` (its
covariance), and the IMU samples seen before the first pose (`PI`, `PF`). The history is a
linear buffer with a moving start, compacted in place when it reaches the end; `Ekf` grows it
before a call could fill it. Indexes are bounds-checked (`boundscheck`, ~0.4 us a tick): a
mistake raises IndexError instead of writing past a buffer.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from companion.estimation.ekf_kernels import propagate_into, qmul_exp, strapdown, update_pose

_jit = nb.njit(cache=True, nogil=True, error_model="numpy", boundscheck=True)

# I: state
I_INIT, I_T, I_PROP, I_HAS_IMU, I_IMU, I_PERIOD, I_HAS_FUSED, I_FUSED, I_HAS_ACC, I_ACC, \
    I_HAS_HELD, I_HELD, I_START, I_LEN, I_PRE_N = range(15)
I_COUNTERS = 15  # EkfCounters' fields, in their order
(C_ACCEPTED, C_GATED, C_INVALID, C_TOO_OLD, C_IMU_GAPS, C_IMU_REJECTED, C_RESETS, C_DECIMATED,
 C_IMU_STALLS) = range(I_COUNTERS, I_COUNTERS + 9)
# I: config
K_HIST, K_MIN_GAP, K_GAP, K_TIMEOUT, K_EXTRAP, K_LATENCY = range(24, 30)
N_I = 30
# X: state
X_NOM, X_GYRO, X_ACCEL, X_HELD_P, X_HELD_Q, X_RATIO = 0, 16, 19, 22, 25, 29
# X: config (Q's densities, the gate, R's diagonal, the initial and the post-stall P)
X_G, X_QA, X_QG, X_QBG, X_QBA, X_GATE2, X_R, X_MAX_STD, X_VEL0, X_ATT_STALL, X_P0 = (
    30, 31, 32, 33, 34, 35, 36, 42, 43, 44, 45)
N_X = 60
PRE_MAX = 64  # IMU samples kept before the first pose
STALL_NS = 200_000_000  # see ekf._STALL_NS
MARGIN = PRE_MAX + 4  # history entries one call may add at most
_MEAS = (0, 1, 2, 6, 7, 8)  # ekf_kernels.MEAS_IDX


def new_state(cfg, gravity_mps2: float, capacity: int = 128) -> dict[str, np.ndarray]:
    """The arrays of a fresh filter for an `EkfConfig` (the config's derived numbers computed
    as ekf.py computed them)."""
    I = np.zeros(N_I, dtype=np.int64)  # noqa: E741
    X = np.zeros(N_X)
    X[X_NOM + 6] = 1.0
    X[X_ACCEL + 2] = gravity_mps2
    I[K_HIST] = round(cfg.history_s * 1e9)
    # 0.9: a frame that arrives a little early (jitter) is still taken
    I[K_MIN_GAP] = round(0.9e9 / cfg.mocap_fuse_hz) if cfg.mocap_fuse_hz > 0 else 0
    I[K_GAP] = round(cfg.imu_gap_s * 1e9)
    I[K_TIMEOUT] = round(cfg.mocap_timeout_s * 1e9)
    I[K_EXTRAP] = round(cfg.max_extrapolation_s * 1e9)
    I[K_LATENCY] = bool(cfg.latency_compensation)
    X[X_G] = float(gravity_mps2)
    X[X_QA], X[X_QG] = cfg.accel_noise ** 2, cfg.gyro_noise ** 2
    X[X_QBG], X[X_QBA] = cfg.gyro_bias_rw ** 2, cfg.accel_bias_rw ** 2
    X[X_GATE2] = cfg.gate_sigma ** 2
    X[X_R:X_R + 6] = [cfg.mocap_pos_std_m ** 2] * 3 + [cfg.mocap_att_std_rad ** 2] * 3
    X[X_MAX_STD] = cfg.max_pos_std_m
    X[X_VEL0] = cfg.init_vel_std_mps ** 2
    X[X_ATT_STALL] = 0.1 ** 2  # PX4 kept it level; yaw may have moved
    X[X_P0:X_P0 + 15] = ([cfg.mocap_pos_std_m ** 2] * 3 + [cfg.init_vel_std_mps ** 2] * 3
                         + [cfg.mocap_att_std_rad ** 2] * 3
                         + [cfg.init_gyro_bias_std ** 2] * 3
                         + [cfg.init_accel_bias_std ** 2] * 3)
    W = np.zeros((3, 15, 15))
    W[0] = np.eye(15)  # F: the strapdown writes its pattern, the diagonal stays 1
    return {"I": I, "X": X, "P": np.zeros((15, 15)), "W": W,
            "HI": np.zeros((capacity, 2), dtype=np.int64), "HN": np.zeros((capacity, 22)),
            "HP": np.zeros((capacity, 15, 15)),
            "PI": np.zeros((PRE_MAX + 1, 2), dtype=np.int64), "PF": np.zeros((PRE_MAX + 1, 6))}


def grown(st: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The state with twice the history capacity (the entries moved to its front)."""
    I = st["I"]  # noqa: E741
    s, n = int(I[I_START]), int(I[I_LEN])
    cap = 2 * len(st["HI"])
    out = dict(st)
    for key in ("HI", "HN", "HP"):
        old = st[key]
        new = np.zeros((cap, *old.shape[1:]), dtype=old.dtype)
        new[:n] = old[s:s + n]
        out[key] = new
    I[I_START] = 0
    return out


# ---------------------------------------------------------------- frames.py on scalars
@_jit
def _qcanonical(w, x, y, z):
    if w < 0.0 or (w == 0.0 and (x < 0.0 or (x == 0.0 and (y < 0.0 or (y == 0.0 and z < 0.0))))):
        return -w, -x, -y, -z
    return w, x, y, z


@_jit
def _qnormalize(w, x, y, z):
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return w / n, x / n, y / n, z / n


@_jit
def _qmul(aw, ax, ay, az, bw, bx, by, bz):
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


@_jit
def _qlog(qw, qx, qy, qz):
    w, x, y, z = _qcanonical(qw, qx, qy, qz)
    n = math.sqrt(x * x + y * y + z * z)
    if n < 1e-12:
        return 2.0 * x, 2.0 * y, 2.0 * z
    k = 2.0 * math.atan2(n, w) / n
    return x * k, y * k, z * k


@_jit
def _qrotate(w, x, y, z, vx, vy, vz):
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (vx + w * tx + y * tz - z * ty,
            vy + w * ty + z * tx - x * tz,
            vz + w * tz + x * ty - y * tx)


# ---------------------------------------------------------------- the filter
@_jit
def _nom(X):
    return (X[0], X[1], X[2], X[3], X[4], X[5], X[6], X[7], X[8], X[9], X[10], X[11], X[12],
            X[13], X[14], X[15])


@_jit
def _predict(I, X, P, W, gx, gy, gz, ax, ay, az, dt_ns, period_ns):
    """ErrorStateKF.predict for Ekf._predict's (gyro, accel, dt, max(period, dt))."""
    dt = dt_ns * 1e-9
    period = max(period_ns, dt_ns) * 1e-9
    # ErrorStateKF._build_q: the same products in the same order
    qa = X[X_QA] * period * dt
    qg = X[X_QG] * period * dt
    qbg = X[X_QBG] * dt
    qba = X[X_QBA] * dt
    qp = 0.25 * qa * dt * dt
    qpv = 0.5 * qa * dt
    Q = W[1]
    for i in range(3):
        Q[i, i] = qp
        Q[3 + i, 3 + i] = qa
        Q[6 + i, 6 + i] = qg
        Q[9 + i, 9 + i] = qbg
        Q[12 + i, 12 + i] = qba
        Q[i, i + 3] = qpv
        Q[i + 3, i] = qpv
    n = strapdown(_nom(X), (gx, gy, gz), (ax, ay, az), dt, X[X_G], W[0])
    for i in range(16):
        X[i] = n[i]
    propagate_into(W[0], P, Q, W[2], P)


# (explicit loops, not slice assignments: the same code, a fraction of the compile time)
@_jit
def _save(I, X, P, HN, HP, k):
    """The current nominal state and P into history entry k (physical index)."""
    for i in range(16):
        HN[k, i] = X[i]
    for i in range(15):
        for j in range(15):
            HP[k, i, j] = P[i, j]


@_jit
def _load(I, X, P, HN, HP, k):
    for i in range(16):
        X[i] = HN[k, i]
    for i in range(15):
        for j in range(15):
            P[i, j] = HP[k, i, j]


@_jit
def _move(HI, HN, HP, dst, src):
    """History entry src copied to dst (physical indices)."""
    HI[dst, 0], HI[dst, 1] = HI[src, 0], HI[src, 1]
    for i in range(22):
        HN[dst, i] = HN[src, i]
    for i in range(15):
        for j in range(15):
            HP[dst, i, j] = HP[src, i, j]


@_jit
def _zero_row_col(P, i):
    for j in range(15):
        P[i, j] = 0.0
        P[j, i] = 0.0


@_jit
def _room(I, HI, HN, HP):
    """Compact the history to the front of its buffer when its end is within MARGIN."""
    s, n = I[I_START], I[I_LEN]
    if s + n + MARGIN <= HI.shape[0] or s == 0:
        return
    for k in range(n):
        _move(HI, HN, HP, k, s + k)
    I[I_START] = 0


@_jit
def _step(I, X, P, W, HI, HN, HP, t, gx, gy, gz, ax, ay, az, period):
    """Ekf._step: predict to t, keep the snapshot, forget what is older than the history."""
    _predict(I, X, P, W, gx, gy, gz, ax, ay, az, t - I[I_T], period)
    I[I_T] = t
    I[I_PROP] = 1
    _room(I, HI, HN, HP)
    k = I[I_START] + I[I_LEN]
    HI[k, 0], HI[k, 1] = t, period
    _save(I, X, P, HN, HP, k)
    HN[k, 16], HN[k, 17], HN[k, 18] = gx, gy, gz
    HN[k, 19], HN[k, 20], HN[k, 21] = ax, ay, az
    I[I_LEN] += 1
    horizon = t - I[K_HIST]
    while I[I_LEN] > 2 and HI[I[I_START] + 1, 0] <= horizon:
        I[I_START] += 1
        I[I_LEN] -= 1


@_jit
def _single(I, X, P, HI, HN, HP, t, gx, gy, gz, ax, ay, az, period):
    """The history as the one snapshot of the current state at t."""
    I[I_START] = 0
    I[I_LEN] = 1
    HI[0, 0], HI[0, 1] = t, period
    _save(I, X, P, HN, HP, 0)
    HN[0, 16], HN[0, 17], HN[0, 18] = gx, gy, gz
    HN[0, 19], HN[0, 20], HN[0, 21] = ax, ay, az


@_jit
def _initialise(I, X, P, W, HI, HN, HP, PI, PF, t_m, px, py, pz, qw, qx, qy, qz):
    for i in range(16):
        X[i] = 0.0
    X[0], X[1], X[2] = px, py, pz
    X[6], X[7], X[8], X[9] = qw, qx, qy, qz
    for i in range(15):
        _zero_row_col(P, i)
        P[i, i] = X[X_P0 + i]
    I[I_INIT] = 1
    I[I_T] = t_m
    I[I_PROP] = 0
    I[I_HAS_FUSED] = I[I_HAS_ACC] = 1
    I[I_FUSED] = I[I_ACC] = t_m
    I[C_ACCEPTED] += 1
    _single(I, X, P, HI, HN, HP, t_m, X[X_GYRO], X[X_GYRO + 1], X[X_GYRO + 2], X[X_ACCEL],
            X[X_ACCEL + 1], X[X_ACCEL + 2], I[I_PERIOD])
    for j in range(I[I_PRE_N]):  # IMU samples taken after the pose
        t = PI[j, 0]
        if t > t_m:
            _step(I, X, P, W, HI, HN, HP, t, PF[j, 0], PF[j, 1], PF[j, 2], PF[j, 3], PF[j, 4],
                  PF[j, 5], PI[j, 1])
    I[I_PRE_N] = 0


@_jit
def _inject(X, dx):
    """Ekf._inject: the error-state correction into the nominal state."""
    qw, qx, qy, qz = qmul_exp(X[6], X[7], X[8], X[9], dx[6], dx[7], dx[8])
    for i in range(6):
        X[i] = X[i] + dx[i]
    X[6], X[7], X[8], X[9] = qw, qx, qy, qz
    for i in range(10, 16):
        X[i] = X[i] + dx[i - 1]


@_jit
def _fuse(I, X, P, px, py, pz, qw, qx, qy, qz):
    """Ekf._fuse: gate and fuse a pose into the current state; False if gated."""
    cw, cx, cy, cz = X[6], -X[7], -X[8], -X[9]
    r0, r1, r2 = _qlog(*_qmul(cw, cx, cy, cz, qw, qx, qy, qz))
    y = (px - X[0], py - X[1], pz - X[2], r0, r1, r2)
    g2 = X[X_GATE2]
    # PX4-style test ratio per axis; max() as Python's: the first, then each larger one
    ratio = y[0] * y[0] / (g2 * (P[0, 0] + X[X_R]))
    for k in range(1, 6):
        i = _MEAS[k]
        v = y[k] * y[k] / (g2 * (P[i, i] + X[X_R + k]))
        if v > ratio:
            ratio = v
    X[X_RATIO] = ratio
    if ratio > 1.0:
        I[C_GATED] += 1
        return False
    R = (X[X_R], X[X_R + 1], X[X_R + 2], X[X_R + 3], X[X_R + 4], X[X_R + 5])
    dx, Pn = update_pose(P, R, y)  # Joseph form inside
    for i in range(15):
        for j in range(15):
            P[i, j] = Pn[i, j]
    _inject(X, dx)
    I[C_ACCEPTED] += 1
    return True


@_jit
def _reset_pose(X, P, px, py, pz, qw, qx, qy, qz):
    X[0], X[1], X[2] = px, py, pz
    X[6], X[7], X[8], X[9] = qw, qx, qy, qz
    for i in _MEAS:
        _zero_row_col(P, i)
        P[i, i] = X[X_P0 + i]


@_jit
def _fuse_at(I, X, P, W, HI, HN, HP, stamp, px, py, pz, qw, qx, qy, qz):
    """Ekf._fuse_at: rewind to the snapshot at or before the stamp, fuse, replay the rest."""
    t_m = stamp if I[K_LATENCY] else I[I_T]
    s, n = I[I_START], I[I_LEN]
    i = n - 1
    while i >= 0 and HI[s + i, 0] > t_m:
        i -= 1
    if i < 0:
        I[C_TOO_OLD] += 1
        return False
    b = s + i
    _load(I, X, P, HN, HP, b)
    if t_m > HI[b, 0]:
        if i + 1 >= n:
            raise IndexError("no IMU interval after the snapshot")  # as the Python list would
        nx = b + 1  # the fraction of the next IMU interval up to the pose's stamp
        _predict(I, X, P, W, HN[nx, 16], HN[nx, 17], HN[nx, 18], HN[nx, 19], HN[nx, 20],
                 HN[nx, 21], t_m - HI[b, 0], HI[nx, 1])
    accepted = _fuse(I, X, P, px, py, pz, qw, qx, qy, qz)
    if not accepted and I[I_HAS_ACC] and stamp - I[I_ACC] > I[K_TIMEOUT]:
        # gated for longer than the timeout: the filter, not the mocap, is likely wrong
        _reset_pose(X, P, px, py, pz, qw, qx, qy, qz)
        I[C_RESETS] += 1
        accepted = True
    if not accepted:
        _load(I, X, P, HN, HP, s + n - 1)
        return False
    I[I_HAS_FUSED] = I[I_HAS_ACC] = 1
    I[I_FUSED] = I[I_ACC] = stamp
    if t_m == HI[b, 0]:
        j = i
        _save(I, X, P, HN, HP, b)
    else:
        j = i + 1
        _room(I, HI, HN, HP)
        s = I[I_START]
        for k in range(s + n, s + j, -1):  # make room at j
            _move(HI, HN, HP, k, k - 1)
        n += 1
        I[I_LEN] = n
        k = s + j  # the pose's snapshot, in the interval of the next IMU sample
        HI[k, 0] = t_m
        _save(I, X, P, HN, HP, k)
    s = I[I_START]
    for k in range(s + j + 1, s + n):  # replay the newer IMU samples
        _predict(I, X, P, W, HN[k, 16], HN[k, 17], HN[k, 18], HN[k, 19], HN[k, 20],
                 HN[k, 21], HI[k, 0] - HI[k - 1, 0], HI[k, 1])
        _save(I, X, P, HN, HP, k)
    return True


@_jit
def _restart_after_stall(I, X, P, HI, HN, HP, t, gx, gy, gz, ax, ay, az, period):
    """Ekf._restart_after_stall."""
    I[C_IMU_STALLS] += 1
    X[3] = X[4] = X[5] = 0.0
    for i in range(9):  # position, velocity, attitude: decorrelated and wide
        _zero_row_col(P, i)
    for i in range(3):
        P[i, i] = 1.0  # (1 m)^2: wherever the stall let it drift
        P[3 + i, 3 + i] = X[X_VEL0]
        P[6 + i, 6 + i] = X[X_ATT_STALL]
    I[I_T] = t
    I[I_HAS_HELD] = 0
    _single(I, X, P, HI, HN, HP, t, gx, gy, gz, ax, ay, az, period)


@_jit
def on_imu(I, X, P, W, HI, HN, HP, PI, PF, t, gx, gy, gz, ax, ay, az):
    """Ekf.on_imu."""
    fin = math.isfinite
    if not (fin(gx) and fin(gy) and fin(gz) and fin(ax) and fin(ay) and fin(az)) \
            or (I[I_HAS_IMU] and t <= I[I_IMU]):
        I[C_IMU_REJECTED] += 1
        return
    period = t - I[I_IMU] if I[I_HAS_IMU] else 0
    if period > I[K_GAP]:
        I[C_IMU_GAPS] += 1
    I[I_IMU], I[I_HAS_IMU], I[I_PERIOD] = t, 1, period
    X[X_GYRO], X[X_GYRO + 1], X[X_GYRO + 2] = gx, gy, gz
    X[X_ACCEL], X[X_ACCEL + 1], X[X_ACCEL + 2] = ax, ay, az
    if not I[I_INIT]:
        j = I[I_PRE_N]
        PI[j, 0], PI[j, 1] = t, period
        PF[j, 0], PF[j, 1], PF[j, 2], PF[j, 3], PF[j, 4], PF[j, 5] = gx, gy, gz, ax, ay, az
        if j + 1 > PRE_MAX:
            for k in range(j):
                PI[k, 0], PI[k, 1] = PI[k + 1, 0], PI[k + 1, 1]
                for i in range(6):
                    PF[k, i] = PF[k + 1, i]
        else:
            I[I_PRE_N] = j + 1
        return
    if t <= I[I_T]:  # only right after initialising from a pose newer than the IMU
        return
    if t - I[I_T] > STALL_NS:
        _restart_after_stall(I, X, P, HI, HN, HP, t, gx, gy, gz, ax, ay, az, period)
        return
    _step(I, X, P, W, HI, HN, HP, t, gx, gy, gz, ax, ay, az, period)
    if I[I_HAS_HELD] and I[I_HELD] <= t:
        I[I_HAS_HELD] = 0
        _fuse_at(I, X, P, W, HI, HN, HP, I[I_HELD], X[X_HELD_P], X[X_HELD_P + 1],
                 X[X_HELD_P + 2], X[X_HELD_Q], X[X_HELD_Q + 1], X[X_HELD_Q + 2],
                 X[X_HELD_Q + 3])


@_jit
def on_mocap(I, X, P, W, HI, HN, HP, PI, PF, stamp, px, py, pz, qw, qx, qy, qz):
    """Ekf.on_mocap past its checks of the flag, the body and the length of q."""
    fin = math.isfinite
    if not (fin(px) and fin(py) and fin(pz) and fin(qw) and fin(qx) and fin(qy) and fin(qz)) \
            or not abs(math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz) - 1.0) < 0.01:
        I[C_INVALID] += 1  # non-finite, or a corrupt pose, not a rotation
        return False
    if not I[I_INIT]:
        mw, mx, my, mz = _qcanonical(*_qnormalize(qw, qx, qy, qz))
        _initialise(I, X, P, W, HI, HN, HP, PI, PF, stamp, px, py, pz, mw, mx, my, mz)
        return True
    if I[I_HAS_FUSED] and stamp <= I[I_FUSED]:
        I[C_TOO_OLD] += 1
        return False
    if I[I_HAS_FUSED] and stamp - I[I_FUSED] < I[K_MIN_GAP]:
        I[C_DECIMATED] += 1  # see EkfConfig.mocap_fuse_hz
        return False
    mw, mx, my, mz = _qcanonical(*_qnormalize(qw, qx, qy, qz))
    if I[K_LATENCY] and stamp > I[I_T]:
        # newer than every IMU sample: held until the IMU passes its stamp
        if I[I_HAS_HELD]:
            I[C_TOO_OLD] += 1  # superseded before it could be fused
        I[I_HAS_HELD], I[I_HELD] = 1, stamp
        X[X_HELD_P], X[X_HELD_P + 1], X[X_HELD_P + 2] = px, py, pz
        X[X_HELD_Q], X[X_HELD_Q + 1], X[X_HELD_Q + 2], X[X_HELD_Q + 3] = mw, mx, my, mz
        return False
    return _fuse_at(I, X, P, W, HI, HN, HP, stamp, px, py, pz, mw, mx, my, mz)


@_jit
def pos_std(P):
    """sqrt of the largest position variance (max() as Python's)."""
    m = P[0, 0]
    if P[1, 1] > m:
        m = P[1, 1]
    if P[2, 2] > m:
        m = P[2, 2]
    return math.sqrt(m)


@_jit
def healthy_at(I, X, P, t):
    if not (I[I_INIT] and I[I_HAS_ACC] and t - I[I_ACC] <= I[K_TIMEOUT]):
        return False
    return pos_std(P) <= X[X_MAX_STD]


@_jit
def estimate(I, X, P, t_ns):
    """Ekf.estimate's numbers: (p_w, v_w, q_wb, omega_b, bias_gyro_b, bias_accel_b, pos_std,
    healthy, mocap_age_s), the state at t_ns extrapolated from the latest IMU sample."""
    dt_ns = min(max(t_ns - I[I_T], 0), I[K_EXTRAP])
    dt = dt_ns * 1e-9
    px, py, pz, vx, vy, vz, qw, qx, qy, qz, bgx, bgy, bgz, bax, bay, baz = _nom(X)
    wx, wy, wz = X[X_GYRO] - bgx, X[X_GYRO + 1] - bgy, X[X_GYRO + 2] - bgz
    awx, awy, awz = _qrotate(qw, qx, qy, qz, X[X_ACCEL] - bax, X[X_ACCEL + 1] - bay,
                             X[X_ACCEL + 2] - baz)
    awz -= X[X_G]
    h = 0.5 * dt * dt
    p = (px + vx * dt + awx * h, py + vy * dt + awy * h, pz + vz * dt + awz * h)
    v = (vx + awx * dt, vy + awy * dt, vz + awz * dt)
    q = (qw, qx, qy, qz)
    if dt > 0.0:
        q = qmul_exp(qw, qx, qy, qz, wx * dt, wy * dt, wz * dt)
    imu_fresh = I[I_PROP] != 0 and t_ns - I[I_T] <= I[K_EXTRAP]
    age = (t_ns - I[I_ACC]) * 1e-9 if I[I_HAS_ACC] else math.inf
    std = pos_std(P)
    healthy = imu_fresh and (I[I_INIT] != 0 and I[I_HAS_ACC] != 0
                             and t_ns - I[I_ACC] <= I[K_TIMEOUT]) and std <= X[X_MAX_STD]
    return (p, v, _qcanonical(q[0], q[1], q[2], q[3]), (wx, wy, wz), (bgx, bgy, bgz),
            (bax, bay, baz), std, healthy, age)


def warm_up() -> None:
    """Every entry once (loads the cached machine code, or compiles it on a new machine), so
    that no tick does."""
    from companion.config.params import EkfConfig

    st = new_state(EkfConfig(), 9.81)
    a = tuple(st[k] for k in ("I", "X", "P", "W", "HI", "HN", "HP", "PI", "PF"))
    on_imu(*a, 1_000_000, 0.0, 0.0, 0.0, 0.0, 0.0, 9.81)
    on_mocap(*a, 2_000_000, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0)
    for k in range(2, 5):
        on_imu(*a, k * 4_000_000, 0.0, 0.0, 0.0, 0.0, 0.0, 9.81)
    on_mocap(*a, 9_000_000, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0)
    estimate(a[0], a[1], a[2], 17_000_000)
    healthy_at(a[0], a[1], a[2], 17_000_000)


warm_up()
