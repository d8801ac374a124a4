"""The estimation model of eqs. 21-22 in the optimiser's units, and the window's node buffer.

State (eq. 22) x = [p, v, F]: position and velocity of the body in world, and the contact force F
on the vehicle in world, 9 numbers. Inside the optimiser p is in mm and v in mm/s (F stays in N):
with metres the weights span ~1e3..1e10 and the QP is badly conditioned; in mm they span ~1e-2..1e4.

Translational dynamics (eq. 1) with u = [U1, attitude] taken as measured, held over each step:

    m a = U1 z_b(q) + F + f_arm - m g e3,     F constant over the step (eq. 22's assumption)

Exact ZOH over dt: p+ = p + dt v + dt^2/2 a, v+ = v + dt a, F+ = F + w_F. Linear in x and noise:
x+ = A x + c + G e, e ~ N(0, I) (whitened). What is changed from the paper's eq. 23:
- The process noise is a decision variable e per step entering through G (e_a: the acceleration
  error, e_F: the force random walk) instead of the residual ||x+ - f||_Q^-1: the acceleration
  error moves p and v together (rank-deficient Q, whose inverse eq. 23 needs does not exist).
- The acceleration error's covariance is the paper's input noise linearised at the measured u:
  thrust magnitude error along z_b, thrust-axis tilt error across it (U1 * tilt), plus an isotropic
  floor; so the QP is the Gauss-Newton step of the paper's nonlinear form at the measured u
  (companion/estimation/mhe/nlp.py solves that form exactly).
"""

from __future__ import annotations

import math

import numpy as np

from companion.estimation.mhe.config import MheConfig

NX = 9  # [p mm, v mm/s, F N]
NE = 6  # whitened noise: acceleration (3), force random walk (3)
M2MM = 1000.0
# one row of the node buffer: t_s, b (3, mm/s^2: the known acceleration), L_a (9, mm/s^2 per
# whitened unit, row-major), y_p (3, mm), y_v (3, mm/s), has_v, thrust_n, z_b (3), y_b (3),
# R_wb (9, row-major; the nlp form perturbs it)
COLS = 1 + 3 + 9 + 3 + 3 + 1 + 1 + 3 + 3 + 9
C_T, C_B, C_L, C_YP, C_YV, C_HV, C_U1, C_Z, C_Y, C_R = 0, 1, 4, 13, 16, 19, 20, 21, 24, 27


def rotmat_np(q) -> np.ndarray:
    w, x, y, z = q
    return np.array(((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
                     (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
                     (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y))))


def accel_noise_chol(cfg: MheConfig, mass: float, thrust_n: float, z_b: np.ndarray) -> np.ndarray:
    """Cholesky factor (m/s^2 per whitened unit) of the acceleration error covariance at one node:
    (s_T^2 z z' + (U1 s_tilt)^2 (I - z z')) / m^2 + s_a^2 I."""
    zz = np.outer(z_b, z_b)
    s_t = cfg.thrust_std_frac * abs(thrust_n)
    s_tilt = abs(thrust_n) * cfg.tilt_std_rad
    cov = (s_t * s_t * zz + s_tilt * s_tilt * (np.eye(3) - zz)) / (mass * mass)
    cov += cfg.accel_std_mps2 ** 2 * np.eye(3)
    return np.linalg.cholesky(cov)


def step_matrices(dt: float, mass: float, l_a: np.ndarray, force_rw: float):
    """A, G of one step in optimiser units (l_a in mm/s^2 per whitened unit)."""
    a = np.eye(NX)
    a[0:3, 3:6] = dt * np.eye(3)
    a[0:3, 6:9] = (M2MM * 0.5 * dt * dt / mass) * np.eye(3)
    a[3:6, 6:9] = (M2MM * dt / mass) * np.eye(3)
    g = np.zeros((NX, NE))
    g[0:3, 0:3] = 0.5 * dt * dt * l_a
    g[3:6, 0:3] = dt * l_a
    g[6:9, 3:6] = force_rw * math.sqrt(dt) * np.eye(3)
    return a, g


def step_offset(dt: float, b: np.ndarray) -> np.ndarray:
    """c of one step: the known acceleration b (mm/s^2) integrated over dt."""
    c = np.zeros(NX)
    c[0:3] = 0.5 * dt * dt * b
    c[3:6] = dt * b
    return c


class NodeBuffer:
    """The last nodes as rows of contiguous arrays (node data and the arrival-cost filter's prior
    and posterior): the window is a slice, no copy per push except a compaction every
    `cap - keep` pushes."""

    def __init__(self, keep: int, cap: int = 2048):
        self.keep = keep
        self.cap = max(cap, 2 * keep + 2)
        self.rows = np.zeros((self.cap, COLS))
        self.xbar = np.zeros((self.cap, NX))  # filter prior at the node (before its measurement)
        self.pbar = np.zeros((self.cap, NX, NX))
        self.xhat = np.zeros((self.cap, NX))  # filter posterior
        self.phat = np.zeros((self.cap, NX, NX))
        # RTS gains of the step from the node to the next (smoother.py), set when the next is
        # pushed: C (state) and M (whitened process noise)
        self.gain = np.zeros((self.cap, NX, NX))
        self.gnoise = np.zeros((self.cap, NE, NX))
        self.n = 0  # rows in use
        self.total = 0  # nodes ever pushed (for warm-start shifts)

    def next_index(self) -> int:
        """Index of the row the next node goes to (compacting first when full)."""
        if self.n == self.cap:
            k, n = self.keep, self.n
            for arr in (self.rows, self.xbar, self.pbar, self.xhat, self.phat, self.gain,
                        self.gnoise):
                arr[:k] = arr[n - k: n]
            self.n = k
        return self.n

    def commit(self) -> None:
        self.n += 1
        self.total += 1

    def clear(self) -> None:
        self.n = 0
