"""The surface normal from the contact's geometry, fused with the MHE's force reading.

Not in the paper: an addition to its inclination estimate (IV-C, after eq. 23), which reads the
normal from the contact force alone. That reading is biased by what the force model does not
know: the tangential friction (rolling, the pen's drag, the wheels' lateral friction) and the
thrust model's error (a 2 % thrust bias is ~3 deg). The geometry is measured far better: while
both wheels touch a plane, the tracked body origin (on the wheel axle: sim profile
axle_offset_b = 0, the prototype likewise) stays at the wheel radius from it, so the mocap
positions of the contact (0.2 mm) lie in a plane parallel to the surface, and the axle y_b lies
in it too. With whitened residuals the normal n minimises

    n^T M n,  M = sum_i (p_i - pbar)(p_i - pbar)^T / s_p^2 + Ybar / s_y^2,  |n| = 1,

Ybar = mean_i(y_i y_i^T): the axle's error is the EKF's attitude error, slow, so all the axle
readings together count as one of std s_y. n is M's eigenvector of the least eigenvalue l0;
n^T M n is -2 log of the likelihood, and along the other eigenvectors e_k it grows as
(l_k - l0) x tilt^2, so the tilt towards e_k has variance 1 / (l_k - l0) (+ a floor for what is
not modelled: flatness, an axle offset). For a line of N points and length L that is the line
fit's slope variance 12 s_p^2 / (N L^2): 3 cm at 240 Hz for 1 s gives 0.15 deg. A straight path
with the axle across it is enough (the axle spans the other direction).

Degenerate fits fall back to the force: fewer than `geom_min_points` points or a path shorter
than `geom_min_span_m` give no fit at all; a path along the axle (sideways slip) leaves the
rotation about it to the force, whose reading is informative exactly there (`fuse`).

Points are taken along the path, not in time: one per `min_step` of motion (1 mm), so standing
still adds nothing (the settle's cluster would otherwise outweigh the path, and its height
differs by the wheels' compression between the settle's few N and the rolling's tens of N).

O(1) per point: the fit keeps the points' moments, not the points (a refit over thousands of
points cost ~0.5 ms a solve). So points off the plane (a wheel lifting) are gated on arrival:
a point farther from the current estimate's plane than `reject` x the residual std plus 3 x the
std of that plane at the point (from its tilt covariance) is left out (loose while the force
alone carries the estimate, tight once the geometry does); a long run of rejections (the plane
was wrong, or it is another one) starts the fit afresh. Points are taken only while the force
estimate presses `geom_min_force_n` (on the sim's wall at 5 N a wheel was still ~1 mm off it
for the first cm of path: those points tilted a 2 cm fit by 3 deg).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.estimation.mhe.inclination import cross3


@dataclass(frozen=True, slots=True)
class PlaneFit:
    normal: np.ndarray  # unit; sign arbitrary (the caller aligns it)
    info: np.ndarray  # (3, 3): the tilt information (M less l0, floored), zero along `normal`
    span_m: float  # the path's length: a line's of the same spread (all directions counted)
    points: int  # points in the fit
    resid_m: float  # RMS distance of the kept points from the plane

    @property
    def var(self) -> np.ndarray:
        """Variances of the tilt towards the other two eigenvectors (ascending info)."""
        lam = np.linalg.eigvalsh(self.info)[1:]
        return 1.0 / np.maximum(lam, 1e-300)


class ContactPlane:
    """The moments of the body origin's positions and axle directions during one contact."""

    def __init__(self, pos_std_m: float, axle_std_rad: float, floor_rad: float,
                 min_points: int, min_span_m: float, reject_sigma: float,
                 min_step_m: float = 0.0, restart_after: int = 50):
        self.s_p = pos_std_m
        self.s_y = axle_std_rad
        self.floor = floor_rad
        self.min_points = max(3, min_points)
        self.min_span = min_span_m
        self.reject = reject_sigma
        self.min_step = min_step_m
        self.restart_after = restart_after
        self.reset()

    def reset(self) -> None:
        self.k = 0  # points in the moments
        self.ref: np.ndarray | None = None  # positions are kept relative to the first
        self.s1 = np.zeros(3)
        self.s2 = np.zeros((3, 3))
        self.yy = np.zeros((3, 3))
        self.ny = 0
        self.sig = self.s_p  # residual std of the last fit
        self.rejected = 0  # points left out
        self._run = 0  # consecutive rejections
        self._last: np.ndarray | None = None  # the last point taken (for min_step)
        self._fit: PlaneFit | None = None
        self._fit_k = -1  # points behind the cached fit

    def add(self, p_w: np.ndarray, y_b: np.ndarray, n_ref: np.ndarray | None = None,
            tilt_cov: np.ndarray | None = None) -> int:
        """Nodes in contact (rows of p_w, y_b), gated against the plane through the centroid
        normal to `n_ref` (the current estimate; `tilt_cov`: its tangent covariance, 3 x 3 in
        the world frame, rad^2) once the fit has its points. Returns how many were taken."""
        p_w = np.atleast_2d(p_w)
        y_b = np.atleast_2d(y_b)
        if self.min_step > 0.0:  # along the path, not in time
            moved = []
            step2 = self.min_step ** 2
            for j, p in enumerate(p_w):
                if self._last is not None:
                    dp = p - self._last
                    if n_ref is not None:  # in the plane: a wheel lifting is no path
                        dp = dp - float(dp @ n_ref) * n_ref
                    if float(dp @ dp) < step2:
                        continue
                moved.append(j)
                self._last = p
            if not moved:
                return 0
            p_w, y_b = p_w[moved], y_b[moved]
        if self.ref is None:
            self.ref = p_w[0].copy()
        d = p_w - self.ref
        if self.k >= self.min_points and n_ref is not None and tilt_cov is not None:
            c = d - self.s1 / self.k
            r = c @ n_ref
            # the estimate's own uncertainty at this distance from the centroid: 3 sigma
            ct = c - np.outer(r, n_ref)
            q = np.maximum(np.einsum("ij,jk,ik->i", ct, tilt_cov, ct), 0.0)
            ok = np.abs(r) <= self.reject * self.sig + 3.0 * np.sqrt(q)
            if not ok.all():
                bad = int(np.count_nonzero(~ok))
                self.rejected += bad
                # the run of rejections ending this batch (all of it when none passed)
                tail = len(ok) - 1 - int(np.flatnonzero(ok)[-1]) if ok.any() else len(ok)
                self._run = tail if ok.any() else self._run + tail
                if self._run >= self.restart_after:
                    self.reset()  # the plane was wrong (or it is another): afresh from here
                    return self.add(p_w[len(ok) - tail:], y_b[len(ok) - tail:])
                d, y_b = d[ok], y_b[ok]
            else:
                self._run = 0
        self.s1 += d.sum(axis=0)
        self.s2 += d.T @ d
        self.k += len(d)
        self.yy += y_b.T @ y_b
        self.ny += len(y_b)
        return len(d)

    def fit(self) -> PlaneFit | None:
        """The plane of the points (None while degenerate: too few, too short a path). Cached
        until points are added; one 3 x 3 eigen-decomposition (whitened by the residual std of
        the previous fit, never less than the sensor's noise)."""
        if self._fit_k == self.k:
            return self._fit
        self._fit_k = k = self.k
        self._fit = None
        if k < self.min_points or self.ny == 0:
            return None
        mean = self.s1 / k
        s = self.s2 - k * (mean[:, None] * mean[None, :])
        span = math.sqrt(12.0 * max(float(np.trace(s)), 0.0) / k)  # >= the main direction's
        if span < self.min_span:
            return None
        lam, v = np.linalg.eigh(s / self.sig ** 2 + self.yy / (self.ny * self.s_y ** 2))
        n = v[:, 0]
        resid2 = max(float(n @ s @ n) / k, 0.0)
        self.sig = max(self.s_p, math.sqrt(resid2))
        # a gap within the eigenvalue spread of a pure-noise scatter (Marchenko-Pastur: ~4
        # sqrt(3 k) for 3 axes) tells nothing: standing still or sliding along the axle leaves
        # the free directions to the force instead of to the noise's accidents
        gap = np.maximum(lam[1:] - lam[0] - 4.0 * math.sqrt(3.0 * k), 0.0)
        gap = gap / (1.0 + gap * self.floor ** 2)  # the floor caps what the fit can tell
        t = v[:, 1:]
        self._fit = PlaneFit(normal=n.copy(), info=(t * gap) @ t.T, span_m=span, points=k,
                             resid_m=math.sqrt(resid2))
        return self._fit


def fuse(n_f: np.ndarray, var_f: float, d_f: np.ndarray | None,
         fit: PlaneFit | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The force's normal n_f fused with the plane fit: both are quadratic forms in n (-2 log
    likelihood: the fit's n^T info n, the force's sum_t (n . t)^2 / var_f over the tangents t it
    informs), so the fused normal is the least eigenvector of their sum and its tilt variances
    the inverse eigen-gaps. `d_f`: the one tangent the force reading informs (the wheels'
    model: y_b x n, its normal lies across the axle by construction), None: both (the paper's
    force direction). A degenerate fit (a path along the axle) leaves its free rotation to the
    force. Returns (n aligned with n_f, the tangent basis (2, 3), the tangent covariance
    (2, 2)); without a fit the force's normal and an isotropic var_f."""
    if fit is None:
        t1 = cross3(n_f, np.array((1.0, 0.0, 0.0) if abs(n_f[0]) < 0.9 else (0.0, 1.0, 0.0)))
        t1 /= math.sqrt(float(t1 @ t1))
        return n_f, np.stack((t1, cross3(n_f, t1))), _EYE2 * var_f
    q_f = (_EYE3 - n_f[:, None] * n_f[None, :] if d_f is None
           else d_f[:, None] * d_f[None, :]) / var_f
    lam, v = np.linalg.eigh(fit.info + q_f)
    n = v[:, 0] if float(v[:, 0] @ n_f) >= 0.0 else -v[:, 0]
    gap = np.maximum(lam[1:] - lam[0], 1e-300)
    return n, v[:, 1:].T.copy(), np.diag(1.0 / gap)


_EYE2, _EYE3 = np.eye(2), np.eye(3)


def inclination_std(n: np.ndarray, basis: np.ndarray, cov: np.ndarray) -> float:
    """Std of acos(n_z) from the tangent covariance: along d n / d gamma (on a floor, where the
    inclination's direction is undefined, the largest)."""
    s = math.hypot(float(n[0]), float(n[1]))
    if s < 1e-3:
        return math.sqrt(float(np.linalg.eigvalsh(cov)[-1]))
    dg = (float(n[2]) * n - np.array((0.0, 0.0, 1.0))) / s  # unit: d n / d gamma
    g = basis @ dg
    return math.sqrt(max(float(g @ cov @ g), 0.0))
