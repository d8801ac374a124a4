"""Surface normal and inclination from the estimated contact force (paper IV-C, after eq. 23).

The paper reads the inclination gamma as the angle between the contact force and the vertical
(floor 0, wall 90 deg). On wheels that is biased: the contact force is F_n n + lateral friction
along the axle (it carries gravity's component across the heading: the rotors have no y_r force,
so on a 60 deg slope heading along the contour the wheels hold ~m g sin(gamma) sideways) + rolling
friction along the heading. `wheels` therefore removes the axle component (y_b lies in the
surface, paper: y_r parallel to y_b) and adds back the nominal rolling friction
mu_r |F_n| s_hat (s_hat: the rolling direction, the sign smoothed over `speed_eps`); `force` is
the paper's reading. gamma = acos(n_z).
"""

from __future__ import annotations

import math

import numpy as np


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
    d = np.cross(y_b, n)  # the normal can only turn about the axle
    return n, mag, d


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
    return np.concatenate((n, t1, np.cross(n, t1)))
