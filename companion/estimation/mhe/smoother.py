"""The unconstrained MHE window in closed form: a Rauch-Tung-Striebel pass over the arrival
filter's stored priors and posteriors; and the test that it satisfies the QP's constraints.

Why it is exact: with u measured the QP of eq. 23 (qp.py) is a linear-Gaussian smoothing problem
whose arrival cost is the filter's prior at the window's first node, so its unconstrained
minimiser is the filter's forward pass plus an RTS backward pass over the window. The QP is
strictly convex, so when that minimiser satisfies every constraint (the friction pyramid on the
cone nodes, the force box, the noise box) it IS the constrained optimum; only when it violates
one does the QP solver have to run.

The gains do not depend on the window, only on the filter's covariances, so they are computed
once per node at push time (`rts_gains`); a solve is then N matrix-vector steps:
    d_k = xs_{k+1} - xbar_{k+1},  xs_k = xhat_k + C_k d_k,  e_k = M_k d_k
with C_k = P_k A_k' Pbar_{k+1}^-1 (the RTS gain) and M_k = G_k' Pbar_{k+1}^-1 (the smoothed
whitened process noise; then xs_{k+1} = A_k xs_k + c_k + G_k e_k holds exactly).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from companion.estimation.mhe.model import NE, NX


def rts_gains(phat_prev: np.ndarray, a: np.ndarray, g: np.ndarray,
              pbar: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(C_k, M_k) of the step k -> k+1 from P_k (posterior), A_k, G_k and Pbar_{k+1} (prior)."""
    s = np.linalg.solve(pbar, np.hstack((a @ phat_prev, g)))  # Pbar symmetric: solve, transpose
    return s[:, 0:NX].T, s[:, NX:].T


class WindowFn:
    """The backward pass over one window and its constraint margins, as one casadi Function
    evaluated in place on the buffer's rows (a numpy loop cost 0.09 / 0.17 ms at N = 20 / 50,
    this 0.04 / 0.06 ms). Not for two threads at once (its buffers)."""

    def __init__(self, n: int, cone_nodes: np.ndarray):
        xhat, xbar = ca.SX.sym("xhat", (n + 1) * NX), ca.SX.sym("xbar", (n + 1) * NX)
        gain, gnoise = ca.SX.sym("gain", n * NX * NX), ca.SX.sym("gnoise", n * NE * NX)
        facets = ca.SX.sym("facets", 3 * 3)

        def rows(v, k, r, c):  # block k of v, row-major r x c as numpy stores it
            return ca.reshape(v[k * r * c: (k + 1) * r * c], c, r).T

        xs = [None] * (n + 1)
        xs[n] = xhat[n * NX: (n + 1) * NX]
        es = [None] * n
        for k in range(n - 1, -1, -1):
            d = xs[k + 1] - xbar[(k + 1) * NX: (k + 2) * NX]
            xs[k] = xhat[k * NX: (k + 1) * NX] + ca.mtimes(rows(gain, k, NX, NX), d)
            es[k] = ca.mtimes(rows(gnoise, k, NE, NX), d)
        f_all = ca.vertcat(*[x[6:9] for x in xs])
        e_all = ca.vertcat(*es) if n else ca.SX(0)
        fac = rows(facets, 0, 3, 3)
        cone = ca.vertcat(*[ca.mtimes(fac, xs[int(k)][6:9]) for k in cone_nodes])
        margins = ca.vertcat(ca.mmax(ca.fabs(f_all)), ca.mmax(ca.fabs(e_all)), ca.mmax(cone))
        self.fn = ca.Function("mhe_window", [xhat, xbar, gain, gnoise, facets],
                              [ca.vertcat(*xs), ca.vertcat(*es) if n else ca.SX(0, 1), margins])
        self._buf, self._trigger = self.fn.buffer()
        self.facets = np.zeros(9)
        self.xs, self.es, self.margins = np.zeros((n + 1, NX)), np.zeros((n, NE)), np.zeros(3)
        self.x_end = self.xs[n]  # a view: the newest state
        self._buf.set_arg(4, memoryview(self.facets))
        for i, a in enumerate((self.xs, self.es, self.margins)):
            self._buf.set_res(i, memoryview(a.reshape(-1)))

    def __call__(self, xhat, xbar, gain, gnoise) -> np.ndarray:
        """Rows i0..i0+n of the buffer's arrays (C-contiguous slices, not copied); returns the
        margins [max |F|, max |e|, max d_i.F on the cone nodes]; the window's states and noises
        are left in xs and es (overwritten by the next call)."""
        for i, a in enumerate((xhat, xbar, gain, gnoise)):
            self._buf.set_arg(i, memoryview(a.reshape(-1)))
        self._trigger()
        return self.margins
