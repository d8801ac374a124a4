"""The EKF's arithmetic, compiled by numba: the strapdown step with its Jacobian F, the covariance
propagation F P Fᵀ + Q, and the Joseph-form pose update.

Why compiled: for 15x15 matrices numpy's per-call overhead, not the arithmetic, was the cost
(one prediction was seven numpy calls, ~19 us inside a tick; one pose update ~35 us), and the
EKF runs several predictions a tick (the latency compensation replays the IMU samples newer
than each fused pose). Each kernel here is one call of ~1-2 us. The algebra is filterpy's
(`ErrorStateKF` in ekf.py still subclasses its ExtendedKalmanFilter and keeps its attributes);
what changes is that the products skip F's and H's known zeros, and that P comes out symmetric
by construction (the upper triangle computed, mirrored) instead of by (P + Pᵀ) / 2 after the
products: the same P up to float rounding (tests/component/test_ekf.py compares both with
filterpy's own predict and update).

Compiled once and cached on disk (numba's `cache=True`, in __pycache__): an import loads the
machine code, and `warm_up` runs every kernel once so no tick pays a compilation.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

_jit = nb.njit(cache=True, nogil=True, error_model="numpy")

# error-state layout: δp 0:3, δv 3:6, δθ 6:9, δb_g 9:12, δb_a 12:15
MEAS_IDX = (0, 1, 2, 6, 7, 8)  # components the mocap pose observes (H selects them)
_MEAS = np.array(MEAS_IDX, dtype=np.int64)


def _pattern() -> tuple[np.ndarray, np.ndarray]:
    """The columns where F = I + Fc dt may be non-zero, row by row (CSR: row i's columns are
    COL[START[i]:START[i + 1]]): dp/dv; dv/dθ and dv/db_a; dθ/dθ and dθ/db_g; the diagonal."""
    rows = []
    for i in range(15):
        cols = {i}
        if i < 3:
            cols.add(i + 3)
        elif i < 6:
            cols.update((6, 7, 8, 12, 13, 14))
        elif i < 9:
            cols.update((6, 7, 8, i + 3))
        rows.append(sorted(cols))
    start = np.cumsum([0] + [len(r) for r in rows]).astype(np.int64)
    return start, np.array([c for r in rows for c in r], dtype=np.int64)


F_START, F_COL = _pattern()


@_jit
def qmul_exp(qw, qx, qy, qz, rx, ry, rz):
    """frames.qmul_exp: q ⊗ Exp(r), normalised (the same arithmetic, on scalars)."""
    a = math.sqrt(rx * rx + ry * ry + rz * rz)
    if a < 1e-12:
        ew, ex, ey, ez = 1.0, 0.5 * rx, 0.5 * ry, 0.5 * rz
        n = math.sqrt(ew * ew + ex * ex + ey * ey + ez * ez)
        ew, ex, ey, ez = ew / n, ex / n, ey / n, ez / n
    else:
        s = math.sin(0.5 * a) / a
        ew, ex, ey, ez = math.cos(0.5 * a), rx * s, ry * s, rz * s
    rw = qw * ew - qx * ex - qy * ey - qz * ez
    rx_ = qw * ex + qx * ew + qy * ez - qz * ey
    ry_ = qw * ey - qx * ez + qy * ew + qz * ex
    rz_ = qw * ez + qx * ey - qy * ex + qz * ew
    n = math.sqrt(rw * rw + rx_ * rx_ + ry_ * ry_ + rz_ * rz_)
    return rw / n, rx_ / n, ry_ / n, rz_ / n


@_jit
def strapdown(nom, gyro, accel, dt, g, F):
    """One IMU step of the nominal state (a 16-tuple: p, v, q w-first, b_g, b_a), and F = I + Fc
    dt written into F's pattern entries: dv/dθ = -R[a]x dt, dv/db_a = -R dt, dθ/dθ = I - [ω dt]x,
    dθ/db_g = -I dt, dp/dv = I dt (the attitude error in the body frame)."""
    px, py, pz, vx, vy, vz, qw, qx, qy, qz, bgx, bgy, bgz, bax, bay, baz = nom
    wx, wy, wz = (gyro[0] - bgx) * dt, (gyro[1] - bgy) * dt, (gyro[2] - bgz) * dt
    ax, ay, az = accel[0] - bax, accel[1] - bay, accel[2] - baz
    r00 = 1 - 2 * (qy * qy + qz * qz)
    r01 = 2 * (qx * qy - qw * qz)
    r02 = 2 * (qx * qz + qw * qy)
    r10 = 2 * (qx * qy + qw * qz)
    r11 = 1 - 2 * (qx * qx + qz * qz)
    r12 = 2 * (qy * qz - qw * qx)
    r20 = 2 * (qx * qz - qw * qy)
    r21 = 2 * (qy * qz + qw * qx)
    r22 = 1 - 2 * (qx * qx + qy * qy)
    awx = r00 * ax + r01 * ay + r02 * az
    awy = r10 * ax + r11 * ay + r12 * az
    awz = r20 * ax + r21 * ay + r22 * az - g
    h = 0.5 * dt * dt
    nqw, nqx, nqy, nqz = qmul_exp(qw, qx, qy, qz, wx, wy, wz)
    for i in range(3):
        F[i, i + 3] = dt
        F[6 + i, 9 + i] = -dt
    F[3, 6] = (r02 * ay - r01 * az) * dt
    F[3, 7] = (r00 * az - r02 * ax) * dt
    F[3, 8] = (r01 * ax - r00 * ay) * dt
    F[4, 6] = (r12 * ay - r11 * az) * dt
    F[4, 7] = (r10 * az - r12 * ax) * dt
    F[4, 8] = (r11 * ax - r10 * ay) * dt
    F[5, 6] = (r22 * ay - r21 * az) * dt
    F[5, 7] = (r20 * az - r22 * ax) * dt
    F[5, 8] = (r21 * ax - r20 * ay) * dt
    F[3, 12], F[3, 13], F[3, 14] = -r00 * dt, -r01 * dt, -r02 * dt
    F[4, 12], F[4, 13], F[4, 14] = -r10 * dt, -r11 * dt, -r12 * dt
    F[5, 12], F[5, 13], F[5, 14] = -r20 * dt, -r21 * dt, -r22 * dt
    F[6, 7], F[6, 8] = wz, -wy
    F[7, 6], F[7, 8] = -wz, wx
    F[8, 6], F[8, 7] = wy, -wx
    return (px + vx * dt + awx * h, py + vy * dt + awy * h, pz + vz * dt + awz * h,
            vx + awx * dt, vy + awy * dt, vz + awz * dt, nqw, nqx, nqy, nqz,
            bgx, bgy, bgz, bax, bay, baz)


@_jit
def propagate(F, P, Q):
    """F P Fᵀ + Q, symmetric by construction, for F with non-zeros only in its pattern."""
    out = np.empty((15, 15))
    propagate_into(F, P, Q, np.empty((15, 15)), out)
    return out


@_jit
def propagate_into(F, P, Q, M, out):
    """`propagate` into `out`, which may be P itself (P is read only into M = F P, the
    workspace, before anything is written to `out`)."""
    start, col = F_START, F_COL
    for i in range(15):
        for j in range(15):
            s = 0.0
            for k in range(start[i], start[i + 1]):
                c = col[k]
                s += F[i, c] * P[c, j]
            M[i, j] = s
    for i in range(15):
        for j in range(i, 15):
            s = 0.0
            for k in range(start[j], start[j + 1]):
                c = col[k]
                s += M[i, c] * F[j, c]
            s += Q[i, j]
            out[i, j] = s
            out[j, i] = s


@_jit
def predict(nom, P, Q, F, gyro, accel, dt, g):
    """`strapdown` then `propagate`: (the new nominal 16-tuple, the new P)."""
    n = strapdown(nom, gyro, accel, dt, g, F)
    return n, propagate(F, P, Q)


@_jit
def update_pose(P, R_diag, y):
    """The Joseph-form update for the pose (H selects MEAS_IDX, R = diag(R_diag)) with the error
    state at zero: K = P Hᵀ S⁻¹, S = H P Hᵀ + R, P' = (I - K H) P (I - K H)ᵀ + K R Kᵀ, the
    products by H written as row and column selections. Returns (K y, P')."""
    idx = _MEAS
    # S = L Lᵀ (Cholesky: S is positive definite, R is), then each row of K = P Hᵀ S⁻¹ solves
    # S k = (P Hᵀ)ᵢ by forward and back substitution (S symmetric)
    L = np.zeros((6, 6))
    for j in range(6):
        s = P[idx[j], idx[j]] + R_diag[j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, 6):
            s = P[idx[i], idx[j]]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / d
    K = np.empty((15, 6))
    z = np.empty(6)
    for i in range(15):
        for a in range(6):
            s = P[i, idx[a]]
            for k in range(a):
                s -= L[a, k] * z[k]
            z[a] = s / L[a, a]
        for a in range(5, -1, -1):
            s = z[a]
            for k in range(a + 1, 6):
                s -= L[k, a] * K[i, k]
            K[i, a] = s / L[a, a]
    X = np.empty((15, 15))  # (I - K H) P = P - K (H P)
    for i in range(15):
        for j in range(15):
            s = P[i, j]
            for a in range(6):
                s -= K[i, a] * P[idx[a], j]
            X[i, j] = s
    out = np.empty((15, 15))  # X (I - K H)ᵀ + K R Kᵀ = X - (X Hᵀ) Kᵀ + K R Kᵀ
    for i in range(15):
        for j in range(i, 15):
            s = X[i, j]
            for a in range(6):
                s += (K[i, a] * R_diag[a] - X[i, idx[a]]) * K[j, a]
            out[i, j] = s
            out[j, i] = s
    dx = np.empty(15)
    for i in range(15):
        s = 0.0
        for a in range(6):
            s += K[i, a] * y[a]
        dx[i] = s
    return dx, out


def warm_up() -> None:
    """Run the tick's kernels once (loads the cached machine code, or compiles it on a new
    machine) so that the first tick does not."""
    F = np.eye(15)
    P = np.eye(15) * 1e-3
    nom = (0.0,) * 6 + (1.0, 0.0, 0.0, 0.0) + (0.0,) * 6
    predict(nom, P, np.zeros((15, 15)), F, (0.0, 0.0, 0.0), (0.0, 0.0, 9.81), 0.004, 9.81)
    update_pose(P, np.full(6, 1e-6), (0.0,) * 6)


warm_up()
