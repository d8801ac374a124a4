"""`ContactMhe`: push samples, solve the receding window, read the contact force and the surface.

    mhe = ContactMhe(MheConfig(), mass_kg=2.22, g=9.80665)
    mhe.push(t_ns, p_w, q_wb, thrust_n, arm_force_w)      # one node per sample (e.g. each mocap)
    sol = mhe.solve()                                     # MheSolution at the newest node

Arrival cost (eq. 23's third term): xbar and Pbar are the prior at the window's first node of a
Joseph-form Kalman filter run alongside on the same linear model without constraints (the paper's
"EKF without considering the constraints"); the prior, not the posterior, so that node's
measurement is not counted twice. Hence with no active constraint the MHE's newest state is that
filter's posterior exactly (tests/unit/test_mhe.py). The filter also supplies the force covariance
behind the confidence, the fallback answer of a failed solve, and the cone's release test.

Deterministic: the force at a node depends only on what was pushed (warm starts change the
work, not the optimum: the QP is strictly convex; tests/unit/test_mhe.py solves at two cadences);
the averaged normal and the converged latch depend on which nodes were solved too, so in sim and
replay solve at a fixed cadence. `solve_ms` is wall clock, the one field not reproducible.

Solve paths (qp form; cfg.fast_path): the unconstrained window, exact from the filter's stored
gains (smoother.py), answers when it meets every constraint; when only the cone binds, the cone
nodes' QP (reduced.py); else qrqp. Each is the QP's optimum (it is strictly convex), so the
path changes the work, not the answer (tests/unit/test_mhe.py, test_mhe_props.py). qrqp's own
answers are checked on every cone node (it reported success with the pyramid violated).

Garbage collection: `solve` disables the collector for its duration (cfg.gc_guard) and restores
it; the switch is process-wide, so the tick thread also runs without it for those ~0.5 ms.
"""

from __future__ import annotations

import gc
import math
import time
from dataclasses import dataclass

import numpy as np

from companion.estimation.mhe.config import MheConfig
from companion.estimation.mhe.geometry import ContactPlane, fuse
from companion.estimation.mhe.geometry import inclination_std as fused_std
from companion.estimation.mhe.inclination import (
    cone_frame,
    cross3,
    inclination_of,
    inclination_std,
    normal_from_force,
    wheel_normal,
)
from companion.estimation.mhe.model import (
    C_B,
    C_HV,
    C_L,
    C_R,
    C_T,
    C_U1,
    C_Y,
    C_YP,
    C_YV,
    C_Z,
    M2MM,
    NE,
    NX,
    NodeBuffer,
    accel_noise_chol,
    rotmat_np,
    step_matrices,
    step_offset,
)
from companion.estimation.mhe.qp import N_CONE, NU, MheForm
from companion.estimation.mhe.reduced import MarginalFn, correction, solve_cone
from companion.estimation.mhe.smoother import WindowFn, rts_gains

Vec3 = tuple[float, float, float]

_FORMS: dict[tuple, MheForm] = {}
_WINDOWS: dict[tuple, tuple[WindowFn, MarginalFn]] = {}


def cone_stride(cfg: MheConfig) -> int:
    return cfg.cone_stride or max(1, cfg.horizon // 2)


def _form(cfg: MheConfig, private: bool) -> MheForm:
    """Shared per process and shape unless `private` (a casadi Function and its buffers are not
    for two threads at once)."""
    args = (cfg.horizon, cfg.solver, cfg.max_iter, cfg.tilt_std_rad, cfg.thrust_std_frac,
            cone_stride(cfg))
    if private:
        return MheForm(*args)
    key = (*args, cfg.noise_bound_sigma, cfg.force_bound_n)  # the bounds live in the form
    if key not in _FORMS:
        _FORMS[key] = MheForm(*args)
    return _FORMS[key]


def _window_fns(cfg: MheConfig, private: bool) -> tuple[WindowFn, MarginalFn]:
    """The unconstrained window's Function (smoother.py) and the cone nodes' marginal's
    (reduced.py), shared like the form."""
    key = (cfg.horizon, cone_stride(cfg))
    if private or key not in _WINDOWS:
        nodes = np.arange(cfg.horizon, -1, -key[1])[::-1]  # qp.py's cone nodes, oldest first
        fns = (WindowFn(cfg.horizon, nodes), MarginalFn(cfg.horizon, nodes))
        if private:
            return fns
        _WINDOWS[key] = fns
    return _WINDOWS[key]


@dataclass(frozen=True, slots=True)
class MheSolution:
    """The estimate at the newest node of the window (`stamp_ns`).

    force_w: contact force on the vehicle, world, N (the arm's known force excluded).
    normal_w: surface normal estimate (unit, world, from the surface to the vehicle): the
      force's normal (normal_force_w) fused with the plane of the contact's positions when
      cfg.geometry and the path spans enough (geometry.py: an addition to the paper).
    normal_force_w: the force's reading (the paper's): the instantaneous normals of this contact
      averaged over cfg.surface_avg_s (a plane does not move; the averaging starts afresh with
      each contact).
    inclination_rad: angle of normal_w to the vertical (floor 0, wall pi/2); nan without contact.
    inclination_std_rad: std of inclination_rad: the force's (its covariance, plus
      cfg.force_floor_rad with geometry) fused with the plane fit's (inf without contact).
    force_std_rad: std of the instantaneous force normal from the force covariance alone (the
      average's is smaller but its errors, disturbance and friction, are correlated).
    plane_span_m: the contact path's length behind the plane fit (nan: no fit, force only).
    normal_inst_w: this solve's force normal alone.
    confidence: 0..1, 1 - inclination_std_rad / cfg.confidence_std_rad in contact, else 0.
    converged: in contact with force_std_rad <= cfg.converged_std_rad for cfg.converged_hold_s,
      then held until the contact ends (or the cone is released: another surface).
    contact: the normal force exceeds cfg.contact_force_min_n.
    ok: the solver succeeded (else the fields hold the unconstrained filter's estimate).
    status: 'ok', 'warmup' (window not full: the filter's estimate), 'failed: <solver status>'
    (or 'late' when the worker's deadline passed). solve_ms: wall clock of the whole solve()
    call, packing and post-processing included. iterations: the QP solver's (0: answered without
    it, by the unconstrained window or the cone nodes' QP).
    """

    stamp_ns: int
    force_w: Vec3
    normal_w: Vec3
    normal_force_w: Vec3
    normal_inst_w: Vec3
    inclination_rad: float
    inclination_std_rad: float
    force_std_rad: float
    plane_span_m: float
    confidence: float
    converged: bool
    contact: bool
    ok: bool
    status: str
    solve_ms: float
    iterations: int
    p_w: Vec3
    v_w: Vec3
    cone_active: bool


def _into_cone(f: np.ndarray, frame: np.ndarray, mu: float) -> tuple[np.ndarray, float]:
    """f moved onto the QP's pyramid if it lies outside by more than round-off: qrqp reports
    success with ~1e-4 N violations at the degenerate apex of a lost contact. Returns the force
    and how far it moved (N)."""
    n, t1, t2 = frame[0:3], frame[3:6], frame[6:9]
    p = f.copy()
    for _ in range(6):  # a few half-space projections (an edge may need two)
        worst, dw = 0.0, None
        for c, s_ in _FACETS:
            d = c * t1 + s_ * t2 - mu * n
            v = float(d @ p)
            if v > worst:
                worst, dw = v, d
        if dw is None or worst <= 1e-12 * (1.0 + float(np.linalg.norm(p))):
            break
        p = p - (worst / float(dw @ dw)) * dw
    return p, float(np.linalg.norm(p - f))


_FACETS = ((1.0, 0.0), (-0.5, 0.8660254037844386), (-0.5, -0.8660254037844386))


def _facets(frame: np.ndarray, mu: float) -> np.ndarray:
    """The pyramid's rows d_i (d_i.F <= 0) as qp.py builds them."""
    n, t1, t2 = frame[0:3], frame[3:6], frame[6:9]
    return np.array([c * t1 + s_ * t2 - mu * n for c, s_ in _FACETS])


class ContactMhe:
    def __init__(self, cfg: MheConfig, mass_kg: float, g: float = 9.80665,
                 private_form: bool = False):
        """`mass_kg`: the mass the thrust accelerates apart from what `arm_force_w` accounts for
        (the chassis mass when the arm's reaction force incl. its weight is pushed; all-up mass
        when it is not)."""
        self.cfg = cfg
        self.mass = float(mass_kg)
        self.g = float(g)
        self.n = cfg.horizon
        self.form = _form(cfg, private_form)
        self.nlp = cfg.solver == "nlp"
        self.buf = NodeBuffer(self.n + 1)
        self.s_p = cfg.mocap_pos_std_m * M2MM
        self.s_v = cfg.vel_std_mps * M2MM
        k = cfg.noise_bound_sigma
        lbx = np.full(self.form.nz, -np.inf)
        ubx = np.full(self.form.nz, np.inf)
        nu = NU if self.nlp else 0
        for i in range(self.n + 1):
            o = i * self.form.stride
            lbx[o + 6: o + 9], ubx[o + 6: o + 9] = -cfg.force_bound_n, cfg.force_bound_n
            if i < self.n:
                if self.nlp:
                    lbx[o + NX], ubx[o + NX] = 0.0, np.inf
                    lbx[o + NX + 1: o + NX + 3], ubx[o + NX + 1: o + NX + 3] = -0.5, 0.5
                if k > 0:
                    lbx[o + NX + nu: o + NX + nu + NE] = -k
                    ubx[o + NX + nu: o + NX + nu + NE] = k
        self.lbx, self.ubx = lbx, ubx
        self.retries = 0  # warm-started solves that failed and were repeated cold
        self.fast_solves = 0  # solves answered by the unconstrained window (smoother.py)
        self.qp_solves = 0  # solves that needed the QP (a constraint active, or the nlp form)
        self._mass_total = -self.n  # nodes pushed when the mass last changed
        self.window, self.marginal = _window_fns(cfg, private_form) if (
            cfg.fast_path and not self.nlp) else (None, None)
        self._cone_nodes = np.arange(self.n, -1, -cone_stride(cfg))[::-1]  # qp.py's, oldest 1st
        self.cone_solves = 0  # solves answered by the cone nodes' QP (reduced.py)
        self.projected = 0  # solves whose newest force was moved into the cone (round-off)
        self.form.set_bounds(lbx, ubx)
        self.plane = ContactPlane(cfg.mocap_pos_std_m, cfg.axle_std_rad, cfg.geom_floor_rad,
                                  cfg.geom_min_points, cfg.geom_min_span_m,
                                  cfg.geom_reject_sigma, cfg.geom_min_step_m) if cfg.geometry \
            else None
        self.reset()

    # ------------------------------------------------------------------------------ input
    def reset(self) -> None:
        """Forget everything (new flight, or the data stream broke)."""
        self.buf.clear()
        self.t0_ns: int | None = None
        self.last_ns: int | None = None
        self._warm = None  # (total nodes at the solve, z, lam_x, lam_g)
        self._cone: np.ndarray | None = None  # [n, t1, t2] of the constraint, or None
        self._out_since: int | None = None  # the filter's force outside the cone since
        self._conv_since: int | None = None
        self._converged = False
        self._surf: np.ndarray | None = None  # averaged normal of the current contact
        self._surf_ns = 0
        self._plane_total = 0  # nodes pushed when the plane last took the new ones
        self._plane_ns = 0  # the last solve in contact that fed the plane
        self._gate: tuple = (None, None)  # the plane's gate: the last normal, its tilt cov
        if self.plane is not None:
            self.plane.reset()

    def set_mass(self, mass_kg: float) -> None:
        """From the next node on (a payload grasped); the window's older steps then use the new
        mass in the force's coefficient for at most N steps (so for those the filter is not the
        QP's model: no unconstrained shortcut until the window holds only new steps)."""
        if float(mass_kg) != self.mass:
            self._mass_total = self.buf.total
        self.mass = float(mass_kg)

    def set_cone_normal(self, normal_w: Vec3 | None) -> None:
        """Impose (or drop, None) the friction cone's normal, e.g. a surface the planner knows."""
        if normal_w is None:
            self._cone = None
            return
        n = np.asarray(normal_w, dtype=float)
        self._cone = cone_frame(n / np.linalg.norm(n), None)

    def push(self, t_ns: int, p_w: Vec3, q_wb, thrust_n: float,
             arm_force_w: Vec3 | None = None, v_w: Vec3 | None = None) -> bool:
        """Add one node: position measurement p_w (m, mocap or EKF) at t_ns, the attitude q_wb
        (w-first, EKF) and thrust (N, through the thrust model with its online scale and the
        motor lag) held until the next node, the arm's force on the vehicle (world, N), and
        optionally a velocity measurement (m/s; the paper's h also measures V). False (and
        ignored) when t_ns does not advance."""
        if self.last_ns is not None and t_ns <= self.last_ns:
            return False
        if self.t0_ns is None:
            self.t0_ns = t_ns
        r = rotmat_np(q_wb)
        z_b = r[:, 2]
        acc = (float(thrust_n) * z_b) / self.mass
        if arm_force_w is not None:
            acc = acc + np.asarray(arm_force_w, dtype=float) / self.mass
        acc[2] -= self.g
        # the input noise linearised at u: the QP's process noise and, for both forms, the
        # arrival filter's (data before the window had noisy inputs too)
        la = accel_noise_chol(self.cfg, self.mass, float(thrust_n), z_b)
        i = self.buf.next_index()
        row = self.buf.rows[i]
        row[C_T] = (t_ns - self.t0_ns) * 1e-9
        row[C_B: C_B + 3] = M2MM * acc
        row[C_L: C_L + 9] = (M2MM * la).ravel()
        row[C_YP: C_YP + 3] = np.asarray(p_w, dtype=float) * M2MM
        row[C_YV: C_YV + 3] = 0.0 if v_w is None else np.asarray(v_w, dtype=float) * M2MM
        row[C_HV] = 0.0 if v_w is None else 1.0
        row[C_U1] = float(thrust_n)
        row[C_Z: C_Z + 3] = z_b
        row[C_Y: C_Y + 3] = r[:, 1]
        row[C_R: C_R + 9] = r.ravel()
        self._filter(i)
        self.buf.commit()
        self.last_ns = t_ns
        return True

    def _filter(self, i: int) -> None:
        """Joseph-form KF step to node i: the prior for the arrival cost, then the update."""
        b = self.buf
        row = b.rows[i]
        if b.n == 0:
            xb = np.zeros(NX)
            xb[0:3] = row[C_YP: C_YP + 3]
            pb = np.diag([1e6] * 3 + [(self.cfg.init_vel_std_mps * M2MM) ** 2] * 3
                         + [self.cfg.init_force_std_n ** 2] * 3)
        else:
            prev = b.rows[i - 1]
            dt = row[C_T] - prev[C_T]
            a, g = step_matrices(dt, self.mass, self._la(prev), self.cfg.force_rw_n_per_sqrt_s)
            xb = a @ b.xhat[i - 1] + step_offset(dt, prev[C_B: C_B + 3])
            pb = a @ b.phat[i - 1] @ a.T + g @ g.T
            b.gain[i - 1], b.gnoise[i - 1] = rts_gains(b.phat[i - 1], a, g, pb)
        b.xbar[i], b.pbar[i] = xb, pb
        hv = row[C_HV] > 0.5
        m = 6 if hv else 3
        h = np.zeros((m, NX))
        h[0:3, 0:3] = np.eye(3)
        y = row[C_YP: C_YP + 3]
        rdiag = [self.s_p ** 2] * 3
        if hv:
            h[3:6, 3:6] = np.eye(3)
            y = np.concatenate((y, row[C_YV: C_YV + 3]))
            rdiag += [self.s_v ** 2] * 3
        rm = np.diag(rdiag)
        s = h @ pb @ h.T + rm
        k = np.linalg.solve(s, h @ pb).T
        ikh = np.eye(NX) - k @ h
        b.xhat[i] = xb + k @ (y - h @ xb)
        b.phat[i] = ikh @ pb @ ikh.T + k @ rm @ k.T

    @staticmethod
    def _la(row: np.ndarray) -> np.ndarray:
        return row[C_L: C_L + 9].reshape(3, 3)

    # ------------------------------------------------------------------------------ solve
    def filter_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The arrival filter's posterior at the newest node in SI: x = [p m, v m/s, F N], P."""
        i = self.buf.n - 1
        sc = np.array([1e-3] * 6 + [1.0] * 3)
        return self.buf.xhat[i] * sc, self.buf.phat[i] * np.outer(sc, sc)

    def solve(self) -> MheSolution:
        if self.buf.n == 0:
            raise RuntimeError("ContactMhe.solve before any push")
        guard = self.cfg.gc_guard and gc.isenabled()
        if guard:
            gc.disable()
        try:
            t0 = time.perf_counter_ns()
            return self._finish(*self._solve(), t0)
        finally:
            if guard:
                gc.enable()

    def _solve(self):
        n, b, form = self.n, self.buf, self.form
        i_end = b.n - 1
        if b.n < n + 1:
            return b.xhat[i_end], True, "warmup", 0, False
        w = b.rows[b.n - n - 1: b.n]
        i0 = b.n - n - 1
        cone = self._cone
        cone_on = self.cfg.friction_cone and cone is not None
        if self.window is not None and b.total - self._mass_total >= n:  # else not the QP's
            x = self._shortcut(i0, cone if cone_on else None)
            if x is not None:  # the QP's warm start stays its last solve's: reset, qrqp
                return x, True, "ok", 0, True  # started cold after a loss ran out of iterations
        self.qp_solves += 1
        dts = np.diff(w[:, C_T])
        if self.nlp:
            bk = w[:-1, C_B: C_B + 3] - (M2MM / self.mass) * w[:-1, C_U1: C_U1 + 1] * w[:-1,
                                                                                    C_Z: C_Z + 3]
            steps = np.column_stack((dts, bk, w[:-1, C_U1], w[:-1, C_R: C_R + 9]))
        else:
            steps = np.column_stack((dts, w[:-1, C_B: C_B + 12]))
        frame = cone if cone is not None else np.array([0, 0, 1, 1, 0, 0, 0, 1, 0.0])
        glob = np.concatenate((b.xbar[i0], np.linalg.inv(b.pbar[i0]).ravel(), frame,
                               (self.cfg.mu_cone, self.cfg.force_rw_n_per_sqrt_s, self.s_p,
                                self.s_v, self.mass, self.cfg.accel_std_mps2)))
        pvec = np.concatenate((w[:, C_YP: C_HV + 1].ravel(), steps.ravel(), glob))
        z0, lx0, lg0 = self._warm_start(w, i0)
        facets = _facets(cone, self.cfg.mu_cone) if cone_on else None
        z, lx, lg, ok, status, iters = form.solve(pvec, cone_on, z0, lx0, lg0)
        if ok and self._cone_broken(z, facets):
            ok, status = False, "cone violated"
        if not ok and lx0 is not None:  # qrqp can stall from a stale active set: once cold
            self.retries += 1
            z, lx, lg, ok, status, it2 = form.solve(pvec, cone_on, z0, None, None)
            iters += it2
            if ok and self._cone_broken(z, facets):
                ok, status = False, "cone violated"
        if ok and np.all(np.isfinite(z)):
            self._warm = (b.total, z, lx, lg)
            x = z[n * form.stride: n * form.stride + NX].copy()
            if cone is not None and self.cfg.friction_cone:
                x[6:9], moved = _into_cone(x[6:9], cone, self.cfg.mu_cone)
                if moved > 1e-2:  # not round-off: do not trust this solve
                    return self._fallback(i_end, cone), False, "failed: cone violated", iters, True
                self.projected += moved > 0.0
            return x, True, "ok", iters, True
        # the warm start stays the last good solve's (cold after each failure, qrqp at N = 50
        # after a contact loss failed again and again)
        return self._fallback(i_end, cone), False, f"failed: {status}", iters, True

    def _cone_broken(self, z: np.ndarray, facets: np.ndarray | None) -> bool:
        """qrqp can report success with the pyramid violated by tenths of a N on an older cone
        node (found by tests/unit/test_mhe_props.py; ipopt and the cone nodes' QP agreed on the
        feasible optimum): more than the newest node's round-off allowance is a failed solve."""
        if facets is None:
            return False
        st = self.form.stride
        f = np.array([z[k * st + 6: k * st + 9] for k in self._cone_nodes])
        return float((f @ facets.T).max()) > 1e-2

    def _shortcut(self, i0: int, cone: np.ndarray | None) -> np.ndarray | None:
        """The optimum without the QP solver, or None: the unconstrained window when it meets
        every constraint (smoother.py), else when only the cone binds the cone nodes' QP
        (reduced.py). Both are the QP's optimum exactly (it is convex); None whenever that
        cannot be shown (the QP decides)."""
        b, win, cfg = self.buf, self.window, self.cfg
        if cone is not None:
            facets = _facets(cone, cfg.mu_cone)
            win.facets[:] = facets.ravel()
        big_f, big_e, cone_out = win(b.xhat[i0: b.n], b.xbar[i0: b.n], b.gain[i0: b.n - 1],
                                     b.gnoise[i0: b.n - 1])
        k = cfg.noise_bound_sigma
        if big_f > cfg.force_bound_n or (k > 0.0 and big_e > k):
            return None
        if cone is None or cone_out <= 0.0:  # no tolerance: on a tie, the reduced QP
            self.fast_solves += 1
            return win.x_end.copy()
        mg = self.marginal
        mg(b.phat[i0: b.n], b.pbar[i0: b.n], b.gain[i0: b.n - 1])
        res = solve_cone(win.xs[self._cone_nodes, 6:9].ravel(), mg.s, facets)
        if res is None:
            return None
        w, rho, _ = res
        # the boxes: each quantity moves by <= its posterior std x rho (reduced.py); if that
        # bound does not clear them, the exact change of the whole window
        f_std = math.sqrt(float(np.max(b.phat[i0: b.n, 6:9, 6:9].diagonal(0, 1, 2))))
        if big_f + rho * f_std > cfg.force_bound_n or (k > 0.0 and big_e + rho > k):
            rows = b.rows[i0: b.n]
            dx, de = correction(mg.ps, b.gain[i0: b.n - 1], self._cone_nodes, w,
                                np.diff(rows[:, C_T]),
                                rows[:-1, C_L: C_L + 9].reshape(-1, 3, 3), M2MM / self.mass,
                                cfg.force_rw_n_per_sqrt_s)
            if (np.abs(win.xs[:, 6:9] + dx[:, 6:9]).max() > cfg.force_bound_n
                    or (k > 0.0 and np.abs(win.es + de).max() > k)):
                return None
        self.cone_solves += 1
        x = win.x_end - mg.c_end @ w
        x[6:9] = _into_cone(x[6:9], cone, cfg.mu_cone)[0]  # round-off only
        return x

    def _fallback(self, i: int, cone) -> np.ndarray:
        """The filter's state, its force moved into the cone: even a failed solve (ok False, not
        to be used) does not report a pulling force."""
        x = self.buf.xhat[i].copy()
        if cone is not None and self.cfg.friction_cone:
            x[6:9] = _into_cone(x[6:9], cone, self.cfg.mu_cone)[0]
        return x

    def _warm_start(self, w: np.ndarray, i0: int):
        """Shift the previous solution by the nodes pushed since; new nodes from the filter."""
        n, form, b = self.n, self.form, self.buf
        st = form.stride
        z0 = np.zeros(form.nz)
        if self.nlp:  # qrqp does not use a primal guess
            xs = b.xhat[i0: i0 + n + 1]
            for k in range(n + 1):
                z0[k * st: k * st + NX] = xs[k]
                if k < n:
                    z0[k * st + NX] = w[k, C_U1]
        if self._warm is None:
            return z0, None, None
        total, zp, lxp, lgp = self._warm
        s = b.total - total
        if s > n:
            return z0, None, None
        z0[: form.nz - s * st] = zp[s * st:]
        lx0 = np.zeros(form.nz)
        lx0[: form.nz - s * st] = lxp[s * st:]
        lg0 = np.zeros(form.ng)
        nd = form.ng_dyn
        lg0[: nd - s * NX] = lgp[s * NX: nd]
        cs = cone_stride(self.cfg)
        if s % cs == 0:  # cone rows sit on every cs-th node: shift their duals with them
            sc = (s // cs) * N_CONE
            lg0[nd: form.ng - sc] = lgp[nd + sc:]
        return z0, lx0, lg0

    def _finish(self, x, ok: bool, status: str, iters: int, solved: bool,
                t0_ns: int) -> MheSolution:
        cfg, b = self.cfg, self.buf
        i = b.n - 1
        row = b.rows[i]
        stamp = self.t0_ns + round(row[C_T] * 1e9)
        f = np.array(x[6:9], dtype=float)
        v = np.array(x[3:6], dtype=float) * 1e-3
        cov_f = b.phat[i][6:9, 6:9]
        if cfg.normal_model == "wheels":
            y_b = row[C_Y: C_Y + 3]
            cov_v = b.phat[i][3:6, 3:6] * 1e-6
            nrm, fn, std = wheel_normal(f, cov_f, v, cov_v, y_b, cfg.mu_roll,
                                        cfg.roll_speed_eps_mps, cfg.mu_roll_spread,
                                        cfg.kinematic_floor_rad)
        else:
            y_b = None
            nrm, fn, spread = normal_from_force(f, None, v, 0.0, 1.0)
            std = inclination_std(cov_f, fn, spread)
        contact = fn >= cfg.contact_force_min_n and float(np.dot(f, nrm)) > 0.0
        std = std if contact else math.inf
        # converged latches for the contact: the std dips at each rolling reversal (friction of
        # unknown sign), the surface does not change
        good = ok and contact and std <= cfg.converged_std_rad
        if not contact:
            self._conv_since, self._converged = None, False
        elif good and self._conv_since is None:
            self._conv_since = stamp
        elif not good and not self._converged:
            self._conv_since = None
        if good and (stamp - self._conv_since) * 1e-9 >= cfg.converged_hold_s:
            self._converged = True
        converged = self._converged and contact
        surf_f = self._average(nrm, std, contact and ok, stamp)
        surf, std_n, span = self._with_geometry(surf_f, std, y_b,
                                                contact and ok and status == "ok", fn)
        conf = max(0.0, min(1.0, 1.0 - std_n / cfg.confidence_std_rad)) if contact else 0.0
        if ok and solved:  # the cone follows the contact's normal, not one solve's
            self._update_cone(surf, conf, y_b, i)
        ms = (time.perf_counter_ns() - t0_ns) * 1e-6  # all but building the result
        return MheSolution(
            stamp_ns=stamp, force_w=tuple(f.tolist()), normal_w=tuple(surf.tolist()),
            normal_force_w=tuple(surf_f.tolist()), normal_inst_w=tuple(nrm.tolist()),
            inclination_rad=inclination_of(surf) if contact else math.nan,
            inclination_std_rad=std_n if contact else math.inf, force_std_rad=std,
            plane_span_m=span, confidence=conf, converged=converged, contact=contact,
            ok=ok, status=status, solve_ms=ms, iterations=iters,
            p_w=tuple((np.asarray(x[0:3]) * 1e-3).tolist()), v_w=tuple(v.tolist()),
            cone_active=self._cone is not None and cfg.friction_cone)

    def _force_bias_var(self, n_f: np.ndarray, d_f, fn: float) -> float:
        """What the force's covariance leaves out, as a variance of its normal: the thrust
        model's error (a scale error ds moves F by ds T z_b: its part across the normal over
        |F_n| tilts it, ~3 deg for 2 % at 10 N, far more at a wall's first few N) and a floor
        for the friction not modelled (the pen's drag)."""
        row = self.buf.rows[self.buf.n - 1]
        tz = float(row[C_U1]) * row[C_Z: C_Z + 3]
        across = abs(float(tz @ d_f)) if d_f is not None else float(
            np.linalg.norm(tz - float(tz @ n_f) * n_f))
        tilt = self.cfg.thrust_bias_frac * across / max(fn, 1e-6)
        return tilt * tilt + self.cfg.force_floor_rad ** 2

    def _with_geometry(self, n_f: np.ndarray, std_f: float, y_b, contact: bool, fn: float):
        """(normal, its inclination's std, the plane fit's span or nan): the force's normal
        fused with the plane of this contact's positions (geometry.py; not in the paper). The
        nodes pushed since the last solve join the plane while the force says contact."""
        plane, b = self.plane, self.buf
        if plane is None or not contact:
            self._plane_total = b.total
            return n_f, std_f, math.nan
        stamp = self.t0_ns + round(b.rows[b.n - 1][C_T] * 1e9)
        if (stamp - self._plane_ns) * 1e-9 > self.cfg.geom_gap_s:
            plane.reset()  # a new contact: the positions of the last one are elsewhere
            self._gate = (None, None)
        self._plane_ns = stamp
        new = min(b.total - self._plane_total, b.n)
        if new > 0 and fn >= self.cfg.geom_min_force_n:  # both wheels pressed on
            rows = b.rows[b.n - new: b.n]
            plane.add(rows[:, C_YP: C_YP + 3] * 1e-3, rows[:, C_Y: C_Y + 3], *self._gate)
        self._plane_total = b.total
        fit = plane.fit()
        d_f = None if y_b is None else cross3(y_b, n_f)
        if d_f is not None:
            d_f /= max(math.sqrt(float(d_f @ d_f)), 1e-12)
        var_f = std_f * std_f + self._force_bias_var(n_f, d_f, fn)
        n, basis, cov = fuse(n_f, var_f, d_f, fit)
        self._gate = (n, basis.T @ np.minimum(cov, 1.0) @ basis)
        return n, fused_std(n, basis, cov), math.nan if fit is None else fit.span_m

    def _average(self, nrm: np.ndarray, std: float, contact: bool, stamp: int) -> np.ndarray:
        """Information-weighted (1/std^2) mean of the normals of the current contact, forgetting
        with time constant surface_avg_s; restarted when the contact ends."""
        tau = self.cfg.surface_avg_s
        if not contact or tau <= 0.0 or not math.isfinite(std):
            self._surf = None
            return nrm
        w = 1.0 / max(std, 1e-6) ** 2
        if self._surf is None:
            self._surf = w * nrm
        else:
            decay = math.exp(-(stamp - self._surf_ns) * 1e-9 / tau)
            self._surf = decay * self._surf + w * nrm
        self._surf_ns = stamp
        return self._surf / np.linalg.norm(self._surf)

    def _update_cone(self, nrm: np.ndarray, conf: float, y_b, i: int) -> None:
        """Follow a confident normal; hold it through a contact loss (so the force shrinks to the
        apex instead of pulling); drop it when the unconstrained filter's force has lain well
        outside for cfg.cone_release_s (a contact on another surface; a shorter excursion is
        the filter's overshoot at a contact loss)."""
        if not self.cfg.friction_cone:
            return
        if conf >= 0.5:
            self._cone = cone_frame(nrm, y_b)
            self._out_since = None
            return
        if self._cone is None:
            return
        f = self.buf.xhat[i][6:9]
        cov = self.buf.phat[i][6:9, 6:9]
        n, t1, t2 = self._cone[0:3], self._cone[3:6], self._cone[6:9]
        mu, k = self.cfg.mu_cone, self.cfg.cone_release_sigma
        out = False
        for c, s_ in _FACETS:
            d = c * t1 + s_ * t2 - mu * n  # facet: d.F <= 0
            out |= float(d @ f) > k * math.sqrt(float(d @ cov @ d))
        stamp = self.t0_ns + round(self.buf.rows[i][C_T] * 1e9)
        if not out:
            self._out_since = None
            return
        if self._out_since is None:
            self._out_since = stamp
        if (stamp - self._out_since) * 1e-9 >= self.cfg.cone_release_s:
            self._cone, self._out_since = None, None
            self._converged, self._conv_since, self._surf = False, None, None
            if self.plane is not None:  # another surface: its plane starts afresh
                self.plane.reset()
