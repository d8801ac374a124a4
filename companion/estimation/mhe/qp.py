"""The MHE of eq. 23 as a structured QP (u measured), and the paper's nonlinear form (u estimated).

Decision vector, interleaved per step as HPIPM-style solvers want it and as keeps the KKT matrix
banded: z = [x_0, (u_0,) e_0, x_1, (u_1,) e_1, ..., x_N]. Window data, the arrival prior and the
cone enter as parameters, so each form is built once per horizon and warm-started every solve.

Cost (eq. 23, whitened): sum_k ||(y_k - p_k)/s_p||^2 (+ velocity rows where a velocity was pushed)
+ sum_k ||e_k||^2 + ||x_0 - xbar||^2_{Pbar^-1} (+ the nlp form's input residuals).
Constraints (eq. 21's X and W): dynamics as equalities; on F (every `cone_stride`-th node and the
newest) a three-sided pyramid circumscribing the friction cone about the normal estimate n:
F.t_i <= mu F.n for three tangents 120 deg apart, which implies F.n >= 0 (never pulls); a box on
F; bounded whitened process noise |e| <= k. The measurement noise set V is left unbounded so
that every QP is feasible whatever the data (an outlier costs, it cannot make the problem empty).

Solver: casadi `qpsol` with `qrqp` (exact active set; 1 iteration per warm-started solve when
nothing changes), per shared/research/estim.md faster than hpipm at N = 20 and 50. Measured here:
with the pyramid on every 4th node qrqp often failed at a lost contact's apex (many nodes each
with 3 active rows); on the newest, middle and oldest node only (the default) it did not at
N = 20 on the test data, and at N = 50 about one solve per contact loss still failed (reported,
ok False).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from companion.estimation.mhe.model import M2MM, NE, NX

NU = 3  # nlp form inputs per step: U1 (N), tilt about x_b and y_b (rad)
NODE_P = 7  # per node: y_p (3, mm), y_v (3, mm/s), has_v
STEP_P_QP = 13  # per step: dt, b (3, mm/s^2), L_a (9)
STEP_P_NLP = 14  # per step: dt, b_known (3), U1 measured, R_wb measured (9)
GLOBAL_P = 9 + 81 + 9 + 1 + 1 + 1 + 1 + 1 + 1  # xbar, W, [n t1 t2], mu, rw, s_p, s_v, mass, s_a
N_CONE = 3


def _tilted_axis(r: ca.SX, a: ca.SX, b: ca.SX) -> ca.SX:
    """R_meas R_x(a) R_y(b) e3: the thrust axis with the estimated tilt error (no Euler
    singularity, unlike eq. 22's phi, theta, psi)."""
    return ca.mtimes(r, ca.vertcat(ca.sin(b), -ca.sin(a) * ca.cos(b), ca.cos(a) * ca.cos(b)))


class MheForm:
    """One horizon's optimisation problem and its solver; `kind` 'qp' (qrqp) or 'nlp' (ipopt)."""

    def __init__(self, horizon: int, kind: str = "qp", max_iter: int = 50,
                 tilt_std_rad: float = 0.0015, thrust_std_frac: float = 0.005,
                 cone_stride: int = 1):
        self.n = n = horizon
        self.kind = kind
        nu = NU if kind == "nlp" else 0
        self.stride = NX + nu + NE
        self.nz = n * self.stride + NX
        step_p = STEP_P_NLP if kind == "nlp" else STEP_P_QP
        self.np = (n + 1) * NODE_P + n * step_p + GLOBAL_P
        z = ca.SX.sym("z", self.nz)
        p = ca.SX.sym("p", self.np)
        node = ca.reshape(p[: (n + 1) * NODE_P], NODE_P, n + 1)
        o = (n + 1) * NODE_P
        step = ca.reshape(p[o: o + n * step_p], step_p, n)
        o += n * step_p
        xbar = p[o: o + 9]
        w_arr = ca.reshape(p[o + 9: o + 90], 9, 9)
        frame = p[o + 90: o + 99]
        mu, rw, s_p, s_v, mass, s_a = (p[o + 99 + i] for i in range(6))
        nvec, t1, t2 = frame[0:3], frame[3:6], frame[6:9]

        def xs(k):
            return z[k * self.stride: k * self.stride + NX]

        cost = 0
        g_dyn, g_cone = [], []
        for k in range(n + 1):
            x = xs(k)
            yp, yv, hv = node[0:3, k], node[3:6, k], node[6, k]
            cost += ca.sumsqr((yp - x[0:3]) / s_p) + hv * ca.sumsqr((yv - x[3:6]) / s_v)
            f = x[6:9]
            fn = ca.dot(nvec, f)
            if (n - k) % cone_stride == 0:  # counted from the newest node, which always has it
                # three facets mu F.n >= F.t_i, t_i at 120 deg: their sum gives F.n >= 0. Three
                # and not four: at the apex (a lost contact) four active rows on three unknowns
                # are degenerate and qrqp fails to find a direction
                for c, s_ in ((1.0, 0.0), (-0.5, 0.8660254037844386), (-0.5, -0.8660254037844386)):
                    g_cone.append(mu * fn - ca.dot(c * t1 + s_ * t2, f))
            if k == n:
                break
            base = k * self.stride + NX
            e = z[base + nu: base + nu + NE]
            cost += ca.sumsqr(e)
            st = step[:, k]
            dt = st[0]
            if kind == "nlp":
                u = z[base: base + nu]
                u1m, r = st[4], ca.reshape(st[5:14], 3, 3).T  # row-major in the buffer
                cost += ((u[0] - u1m) / (thrust_std_frac * ca.fabs(u1m) + 1e-3)) ** 2
                cost += ca.sumsqr(u[1:3]) / tilt_std_rad ** 2
                acc = st[1:4] + (M2MM / mass) * u[0] * _tilted_axis(r, u[1], u[2])
                la = M2MM * s_a * ca.SX.eye(3)
            else:
                acc = st[1:4]
                la = ca.reshape(st[4:13], 3, 3).T
            acc = acc + (M2MM / mass) * f
            wa = ca.mtimes(la, e[0:3])
            p_next = x[0:3] + dt * x[3:6] + 0.5 * dt * dt * (acc + wa)
            v_next = x[3:6] + dt * (acc + wa)
            f_next = f + rw * ca.sqrt(dt) * e[3:6]
            g_dyn.append(xs(k + 1) - ca.vertcat(p_next, v_next, f_next))
        dx0 = xs(0) - xbar
        cost += ca.dot(dx0, ca.mtimes(w_arr, dx0))
        g = ca.vertcat(*g_dyn, *g_cone)
        self.ng_dyn = NX * n
        self.cone_nodes = len(g_cone) // N_CONE
        self.ng = g.shape[0]
        prob = {"x": z, "p": p, "f": cost, "g": g}
        if kind == "nlp":
            opts = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                    "ipopt.max_iter": max_iter, "ipopt.tol": 1e-9,
                    "ipopt.warm_start_init_point": "yes"}
            self.solver = ca.nlpsol("mhe_nlp", "ipopt", prob, opts)
        else:
            opts = {"print_iter": False, "print_header": False, "print_info": False,
                    "error_on_fail": False, "max_iter": max_iter}
            self.solver = ca.qpsol("mhe_qp", "qrqp", prob, opts)
        self.lbg_dyn = np.zeros(self.ng_dyn)
        nc = self.ng - self.ng_dyn
        # zero-copy evaluation through casadi's buffer API: converting numpy arrays to DMs and
        # back cost ~0.3 ms a solve, as much as qrqp itself
        self._buf, self._trigger = self.solver.buffer()
        self._in = [np.zeros(self.nz), np.zeros(self.np), np.full(self.nz, -np.inf),
                    np.full(self.nz, np.inf), np.zeros(self.ng), np.zeros(self.ng),
                    np.zeros(self.nz), np.zeros(self.ng)]
        self._lbg = {on: np.concatenate((self.lbg_dyn, np.zeros(nc) if on
                                         else np.full(nc, -np.inf))) for on in (False, True)}
        self._in[5][self.ng_dyn:] = np.inf
        self._out = [np.zeros(self.solver.numel_out(i)) for i in range(self.solver.n_out())]
        for i, arr in enumerate(self._in):
            self._buf.set_arg(i, memoryview(arr))
        for i, arr in enumerate(self._out):
            self._buf.set_res(i, memoryview(arr))
        self._ix, self._ilx, self._ilg = (self.solver.index_out(k)
                                          for k in ("x", "lam_x", "lam_g"))

    def set_bounds(self, lbx: np.ndarray, ubx: np.ndarray) -> None:
        self._in[2][:] = lbx
        self._in[3][:] = ubx

    def solve(self, pvec, cone_on: bool, z0, lam_x0, lam_g0):
        """One solve; z0 (the primal guess) matters to ipopt only: qrqp is an active-set method
        started from the duals' active set. Returns copies (the buffers are reused)."""
        i = self._in
        if z0 is not None:
            i[0][:] = z0
        i[1][:] = pvec
        i[4][:] = self._lbg[bool(cone_on)]
        if lam_x0 is None:
            i[6].fill(0.0)
            i[7].fill(0.0)
        else:
            i[6][:] = lam_x0
            i[7][:] = lam_g0
        self._trigger()
        st = self._buf.stats()
        o = self._out
        return (o[self._ix].copy(), o[self._ilx].copy(), o[self._ilg].copy(),
                bool(st.get("success", False)), str(st.get("return_status", "")),
                int(st.get("iter_count", -1)))
