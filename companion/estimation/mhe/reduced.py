"""The MHE's QP when only the friction cone binds: solved exactly on the cone nodes' forces.

With the boxes inactive the QP of eq. 23 (qp.py) has constraints on the forces f = [F_j] of
the cone nodes alone, so minimising over everything else first leaves the Gaussian marginal of
f: min (f - f_u)' S^-1 (f - f_u) s.t. D_j F_j <= 0, S = Cov(f | window), f_u the unconstrained
window's (smoother.py). Its dual, min_{l >= 0} l'Q l / 2 - r'l with Q = D S D', r = D f_u, has
at most 9 unknowns: a primal-dual active-set loop solves it, and the result is accepted only
if it meets the KKT conditions (then it is the optimum: the problem is convex). The other
variables follow by conditioning: x = x_u - Cov(x, f) D' l.

The boxes are checked without computing the whole corrected window: each corrected quantity
moves by at most its posterior std times rho = |S^-1/2 (f* - f_u)| (Cauchy-Schwarz), the
whitened noise's posterior std is <= 1 and a force's <= its filtered std. Whenever a box might
bind, or the loop does not settle, the caller runs the full QP.

Cost: a backward pass of the window's smoothed covariances (P^s_k = P_k + C_k (P^s_k+1 -
Pbar_k+1) C_k', RTS) and the gain chains between the cone nodes (MarginalFn), ~0.1 ms at
N = 20, and the tiny dual QP.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from companion.estimation.mhe.model import NX

F = slice(6, 9)


class MarginalFn:
    """The cone nodes' marginal from the window's filter posteriors phat, priors pbar and RTS
    gains, as one casadi MX Function evaluated in place on the buffer's rows (9 x 9 products as
    MX nodes: ~4x faster than the same loop in numpy). Outputs, read after a call: s (Cov of
    [F_j] over the cone nodes, oldest first), c_end (Cov(x_newest, [F_j]), 9 x 3m) and ps (the
    smoothed covariance of every node, for `correction`). Not for two threads at once."""

    def __init__(self, n: int, cone_nodes: np.ndarray):
        nodes = [int(j) for j in cone_nodes]
        phat, pbar = ca.MX.sym("phat", (n + 1) * NX * NX), ca.MX.sym("pbar", (n + 1) * NX * NX)
        gain = ca.MX.sym("gain", n * NX * NX)

        def blk(v, k):  # a row-major 9 x 9 block read column-major: its transpose
            return ca.reshape(v[k * NX * NX: (k + 1) * NX * NX], NX, NX)

        ps = [None] * (n + 1)
        ps[n] = blk(phat, n)  # covariances are symmetric: no transpose
        chain = {n: ca.MX.eye(NX)}  # C_k ... C_j-1 from the current k to each cone node j > k
        cross = {}  # (i, j): Cov(F_i, x_j) for cone nodes i < j
        for k in range(n - 1, -1, -1):
            c = blk(gain, k).T
            ps[k] = blk(phat, k) + ca.mtimes([c, ps[k + 1] - blk(pbar, k + 1), c.T])
            if k < nodes[0]:
                continue  # the chains are done; P^s goes on for the correction
            for j in chain:
                chain[j] = ca.mtimes(c, chain[j])
            if k in nodes:
                for j in chain:
                    cross[(k, j)] = ca.mtimes(chain[j][6:9, :], ps[j])
                chain[k] = ca.MX.eye(NX)

        def cov(i, j):  # Cov(F_i, F_j)
            return ps[i][6:9, 6:9] if i == j else (cross[(i, j)][:, 6:9] if i < j
                                                   else cross[(j, i)][:, 6:9].T)
        s = ca.vertcat(*[ca.horzcat(*[cov(i, j) for j in nodes]) for i in nodes])
        c_end = ca.horzcat(*[(cross[(i, n)] if i < n else ps[n][6:9, :]).T for i in nodes])
        self.fn = ca.Function("mhe_cone_marginal", [phat, pbar, gain],
                              [s, c_end, ca.vertcat(*[ca.vec(p) for p in ps])])
        self._buf, self._trigger = self.fn.buffer()
        m3 = 3 * len(nodes)
        self.s = np.zeros((m3, m3))  # symmetric: column-major is the same
        self._c_end_t = np.zeros((m3, NX))  # column-major 9 x 3m
        self.c_end = self._c_end_t.T
        self.ps = np.zeros((n + 1, NX, NX))  # each symmetric up to round-off
        for i, arr in enumerate((self.s, self._c_end_t, self.ps)):
            self._buf.set_res(i, memoryview(arr.reshape(-1)))

    def __call__(self, phat, pbar, gain) -> None:
        for i, arr in enumerate((phat, pbar, gain)):
            self._buf.set_arg(i, memoryview(arr.reshape(-1)))
        self._trigger()


def correction(ps, gain, cone_nodes, w, dt, l_a, f_coef, rw):
    """The whole window's change x* - x_u = -Cov(x, f) w (w = D' l, per cone node), as the two
    sweeps of Cov(x_k, x_j): C_k ... C_j-1 P^s_j for j >= k, P^s_k C_k-1' ... C_j' for j < k;
    and the whitened noises' change from the dynamics (G has full column rank): the force
    rows give e_F, the velocity rows e_a (f_coef = M2MM / mass; l_a (n, 3, 3) per step)."""
    n = ps.shape[0] - 1
    u = np.zeros((n + 1, NX))
    u[np.asarray(cone_nodes, dtype=int), 6:9] = w.reshape(-1, 3)
    a = np.empty((n + 1, NX))
    a[n] = ps[n] @ u[n]
    for k in range(n - 1, -1, -1):
        a[k] = ps[k] @ u[k] + gain[k] @ a[k + 1]
    dx = -a
    b = np.zeros(NX)
    for k in range(n):
        b = gain[k].T @ (b + u[k])
        dx[k + 1] -= ps[k + 1] @ b
    dv, df = dx[:, 3:6], dx[:, 6:9]
    acc = (dv[1:] - dv[:-1]) / dt[:, None] - f_coef * df[:-1]
    de_a = np.linalg.solve(l_a, acc[:, :, None])[:, :, 0]
    de_f = (df[1:] - df[:-1]) / (rw * np.sqrt(dt))[:, None]
    return dx, np.hstack((de_a, de_f))


def solve_cone(f_u: np.ndarray, s: np.ndarray, facets: np.ndarray, max_iter: int = 25):
    """The dual of min (f - f_u)' S^-1 (f - f_u) s.t. facets F_j <= 0 on every cone node, by
    primal-dual active sets from the facets f_u violates. Returns (D' l: the correction's
    weight, rho, iterations), or None when it did not settle. Settled means l > 0 on the active
    facets and D f* <= 0 on the others (complementary by construction): the KKT conditions."""
    d = np.kron(np.eye(f_u.size // 3), facets)
    r = d @ f_u
    q = d @ s @ d.T
    act = r > 0.0
    lam = np.zeros(r.size)
    for it in range(1, max_iter + 1):
        lam[:] = 0.0
        if act.any():
            lam[act] = np.linalg.solve(q[act][:, act], r[act])
        g = q @ lam - r  # = -D f*
        new = (act & (lam > 0.0)) | (~act & (g < 0.0))
        if np.array_equal(new, act):
            return d.T @ lam, math.sqrt(max(float(lam @ q @ lam), 0.0)), it
        act = new
    return None
