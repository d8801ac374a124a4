"""Surface normal and inclination from the estimated contact force (paper IV-C, after eq. 23).

The paper reads the inclination gamma as the angle between the contact force and the vertical
(floor 0, wall 90 deg). On wheels that is biased: the contact force is F_n n + lateral friction
along the axle (it carries gravity's component across the heading: the rotors have no y_r force,
so on a 60 deg slope heading along the contour the wheels hold ~m g sin(gamma) sideways) + rolling
friction along the heading. `wheels` therefore removes the axle component (y_b lies in the
surface, paper: y_r parallel to y_b) and adds back the nominal rolling friction
mu_r |F_n| s_hat (s_hat: the rolling direction, the sign smoothed over `speed_eps`); `force` is
the paper's reading. gamma = acos(n_z).

With wheels the normal can only turn about the axle, and two independent readings of that one
angle exist: the force's (error: its noise, the rolling friction's +-30 % spread, and near a
reversal the friction's unknown sign: +-mu_r rad) and the rolling direction's (the velocity lies in
the surface: n = y_b x s_hat; error: the velocity's noise across the surface over the speed).
`wheel_normal` fuses the two angles by their variances; a reversal leaves the force's reading
alone, fast rolling leans on the kinematic one. It assumes the axle passes through the tracked
body origin (sim profile: axle_offset_b = 0). Off by default (kinematic_floor_rad = 10 rad): on
the synthetic data at 0.1 m/s the MHE velocity's component across the surface scattered by
4.7 mm/s, a 3.9 deg RMS reading, worse than the force's; worth it at higher rolling speeds.
"""

from __future__ import annotations

import math

import numpy as np


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # np.cross costs ~15 us per call on 3-vectors (axis handling); this ~1 us
    return np.array((a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]))


def normal_from_force(f_w: np.ndarray, y_b: np.ndarray | None, v_w: np.ndarray | None,
                      mu_roll: float, speed_eps: float) -> tuple[np.ndarray, float, np.ndarray]:
    """(n_hat, |F_n| estimate, the direction about which the angle is uncertain (unit) or a 3x3
    projector for `force`). y_b None: the paper's force direction."""
    if y_b is None:
        mag = float(np.linalg.norm(f_w))
        n = f_w / mag if mag > 1e-12 else np.array((0.0, 0.0, 1.0))
        return n, mag, np.eye(3) - np.outer(n, n)
    fp = f_w - np.dot(f_w, y_b) * y_b
    raw = fp.copy()
    if v_w is not None and mu_roll > 0.0:
        s = v_w - np.dot(v_w, y_b) * y_b
        sp = float(np.linalg.norm(s))
        if sp > 1e-9:
            raw += (mu_roll * math.tanh(sp / speed_eps) * float(np.linalg.norm(fp)) / sp) * s
    mag = float(np.linalg.norm(raw))
    n = raw / mag if mag > 1e-12 else np.array((0.0, 0.0, 1.0))
    d = cross3(y_b, n)  # the normal can only turn about the axle
    return n, mag, d


def wheel_normal(f_w: np.ndarray, cov_f: np.ndarray, v_w: np.ndarray, cov_v: np.ndarray,
                 y_b: np.ndarray, mu_roll: float, speed_eps: float, mu_spread: float,
                 kin_floor: float) -> tuple[np.ndarray, float, float]:
    """(n_hat, |F_n| estimate, std of the normal's angle about the axle, rad)."""
    n_f, mag, d = normal_from_force(f_w, y_b, v_w, mu_roll, speed_eps)
    if mag <= 1e-12:
        return n_f, mag, math.inf
    s = v_w - np.dot(v_w, y_b) * y_b
    sp = float(np.linalg.norm(s))
    th = math.tanh(sp / speed_eps)
    var_f = (float(d @ cov_f @ d) / (mag * mag) + (mu_spread * mu_roll * th) ** 2
             + (mu_roll * (1.0 - th)) ** 2)
    if sp < 1e-6:
        return n_f, mag, math.sqrt(var_f)
    n_k = cross3(y_b, s / sp)
    if np.dot(n_k, n_f) < 0.0:
        n_k = -n_k
    var_k = float(n_f @ cov_v @ n_f) / (sp * sp) + kin_floor * kin_floor
    phi = math.atan2(float(np.dot(cross3(n_f, n_k), y_b)), float(np.dot(n_f, n_k)))
    w = var_f / (var_f + var_k)
    n = math.cos(w * phi) * n_f + math.sin(w * phi) * cross3(y_b, n_f)
    return n, mag, math.sqrt(var_f * var_k / (var_f + var_k))


def inclination_std(cov_f: np.ndarray, fn_mag: float, spread) -> float:
    """Std of the normal's direction (rad): the force's covariance across the normal over |F_n|."""
    if fn_mag <= 1e-12:
        return math.inf
    if spread.ndim == 1:
        var = float(spread @ cov_f @ spread)
    else:
        var = float(np.trace(spread @ cov_f @ spread)) / 2.0
    return math.sqrt(max(var, 0.0)) / fn_mag


def inclination_of(n: np.ndarray) -> float:
    return math.acos(max(-1.0, min(1.0, float(n[2]))))


def cone_frame(n: np.ndarray, y_b: np.ndarray | None) -> np.ndarray:
    """[n, t1, t2] for the pyramid: t1 the axle (the lateral friction's direction) made normal to
    n, or any tangent."""
    ref = y_b if y_b is not None else np.array((1.0, 0.0, 0.0))
    t1 = ref - np.dot(ref, n) * n
    if np.linalg.norm(t1) < 1e-6:
        ref = np.array((0.0, 1.0, 0.0))
        t1 = ref - np.dot(ref, n) * n
    t1 /= np.linalg.norm(t1)
    return np.concatenate((n, t1, cross3(n, t1)))
