"""The contact plane fit and its fusion with the force's normal (geometry.py, an addition to the
paper's MHE): exact on an exact plane, its std the closed form of a line fit, degenerate paths
fall back to the force, points off the plane are dropped, and in the MHE the fused estimate beats
the force's under a thrust bias."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.estimation.mhe import ContactMhe, MheConfig
from companion.estimation.mhe.geometry import ContactPlane, fuse, inclination_std
from companion.estimation.mhe.synthetic import make_stream, run


def _plane_axes(gamma_deg: float, az_deg: float = 30.0):
    g, a = math.radians(gamma_deg), math.radians(az_deg)
    n = np.array((math.cos(a) * math.sin(g), math.sin(a) * math.sin(g), math.cos(g)))
    u = np.array((math.cos(a) * math.cos(g), math.sin(a) * math.cos(g), -math.sin(g)))
    return n, u, np.cross(n, u)


def _plane(s_p=2e-4, s_y=0.005, floor=0.0, min_points=10, min_span=0.01):
    return ContactPlane(s_p, s_y, floor, min_points, min_span, reject_sigma=4.0)


def _var_along(fit, e) -> float:
    """The fit's tilt variance towards the tangent e (exact for an eigenvector of its info)."""
    return 1.0 / float(e @ fit.info @ e)


def _angle(a, b) -> float:
    return math.atan2(float(np.linalg.norm(np.cross(a, b))), abs(float(np.dot(a, b))))


@pytest.mark.parametrize("gamma_deg", [0.0, 30.0, 60.0, 90.0, 135.0])
def test_exact_plane_gives_the_exact_normal(gamma_deg):
    """Noise-free points of a curved path on the plane (offset by the wheel radius) and axles in
    it: the normal to round-off."""
    n, u, v = _plane_axes(gamma_deg)
    pl = _plane()
    for k in range(200):
        s = k / 199
        p = 0.17 * n + (0.1 * s) * u + 0.03 * math.sin(3 * s) * v + (1.0, -2.0, 0.5)
        pl.add(p, math.cos(0.3 * s) * v - math.sin(0.3 * s) * u)
    fit = pl.fit()
    assert fit is not None and fit.points == 200
    assert _angle(fit.normal, n) < 1e-9
    assert fit.resid_m < 1e-9


def test_line_fit_std_is_the_closed_form_and_holds_on_noise():
    """A straight path of length L, N points with noise s_p across the plane, the axle across
    the path: the tilt along the path has std s_p / sqrt(sum x_i^2) = s_p sqrt(12 / N) / L (a
    line fit's slope); the tilt about the path is the axle's, s_y. Over 200 noise draws the
    errors' spread matches the prediction within 15 %."""
    n, u, v = _plane_axes(60.0)
    s_p, s_y, big_n, length = 2e-4, 0.004, 240, 0.03
    rng = np.random.default_rng(1)
    tilt_u, tilt_v, pred = [], [], None
    for _ in range(200):
        pl = _plane(s_p=s_p, s_y=s_y)
        for k in range(big_n):
            x = length * (k / (big_n - 1) - 0.5)
            pl.add(x * u + rng.normal(0.0, s_p, 3), v)
        fit = pl.fit()
        nn = fit.normal * np.sign(fit.normal @ n)
        tilt_u.append(float(nn @ u))
        tilt_v.append(float(nn @ v))
        pred = (math.sqrt(_var_along(fit, u)), math.sqrt(_var_along(fit, v)))
    xs = length * (np.arange(big_n) / (big_n - 1) - 0.5)
    closed = s_p / math.sqrt(float(np.sum((xs - xs.mean()) ** 2)))
    assert pred[0] == pytest.approx(closed, rel=0.05)
    assert pred[1] == pytest.approx(s_y, rel=0.05)
    assert float(np.std(tilt_u)) == pytest.approx(closed, rel=0.15)
    # the axles here are exact, so the spread about the path is far below its bound s_y
    assert float(np.std(tilt_v)) < s_y
    assert math.degrees(closed) < 0.5  # 3 cm of path: the goal's "a few cm give < 0.5 deg"


def test_degenerate_paths_give_no_fit_or_leave_it_to_the_force():
    n, u, v = _plane_axes(30.0)
    rng = np.random.default_rng(2)
    # standing still: the points are noise only
    pl = _plane()
    for _ in range(500):
        pl.add(rng.normal(0.0, 2e-4, 3), v)
    assert pl.fit() is None
    # too few points
    pl = _plane(min_points=50)
    for k in range(20):
        pl.add(0.002 * k * u, v)
    assert pl.fit() is None
    # sliding along the axle: the path and the axle span one direction, so the rotation about
    # it is the force's to tell: the fused normal follows the force there, the fit elsewhere
    pl = _plane()
    for k in range(300):
        pl.add(0.0002 * k * v + rng.normal(0.0, 2e-4, 3), v)
    fit = pl.fit()
    assert fit is not None
    tilt = math.radians(3.0)
    n_f = math.cos(tilt) * n + math.sin(tilt) * u  # the force, turned about the axle
    d_f = np.cross(v, n_f)
    nn, basis, cov = fuse(n_f, math.radians(1.0) ** 2, d_f, fit)
    assert _angle(nn, n_f) < math.radians(0.05)
    # with no fit the force's reading comes back unchanged
    nn, basis, cov = fuse(n_f, 1e-4, d_f, None)
    assert np.array_equal(nn, n_f)
    assert inclination_std(nn, basis, cov) == pytest.approx(0.01)


def test_fusion_weighs_by_the_variances():
    """A fit of tilt variance var_g and a force reading off by phi along the same direction with
    variance var_f: the fused normal lies var_g / (var_g + var_f) of the way to the force, with
    the combined variance."""
    n, u, v = _plane_axes(45.0)
    pl = _plane(s_y=0.002)
    rng = np.random.default_rng(3)
    for k in range(400):
        pl.add(0.0001 * k * u + 0.02 * math.sin(k / 60) * v + rng.normal(0.0, 2e-4, 3), v)
    fit = pl.fit()
    nn0 = fit.normal * np.sign(fit.normal @ n)
    lam, vec = np.linalg.eigh(fit.info)
    e = vec[:, 1] * np.sign(vec[:, 1] @ u)  # the less certain tangent
    var_g = 1.0 / lam[1]
    var_f, phi = var_g * 3.0, 0.01
    n_f = nn0 + math.tan(phi) * e
    n_f /= np.linalg.norm(n_f)
    nn, basis, cov = fuse(n_f, var_f, None, fit)
    moved = math.atan2(float(nn @ e), float(nn @ nn0))
    assert moved == pytest.approx(phi * var_g / (var_g + var_f), rel=1e-3)
    ie = int(np.argmax(np.abs(basis @ e)))
    assert cov[ie, ie] == pytest.approx(var_g * var_f / (var_g + var_f), rel=1e-3)
    assert inclination_std(nn, basis, cov) < math.sqrt(var_g)


def _feed(pl, pts, y, batch=5):
    """Add in batches gated as the estimator does: against the last fit's normal and tilt."""
    for i in range(0, len(pts), batch):
        fit = pl.fit()
        gate = (None, None) if fit is None else (fit.normal, np.linalg.pinv(fit.info))
        pl.add(pts[i: i + batch], np.tile(y, (len(pts[i: i + batch]), 1)), *gate)


def test_points_off_the_plane_are_dropped():
    """A wheel lifting 1.5 mm (7 sigma) for 40 of 600 points (fewer than `restart_after` in a
    row), once the fit has its points: the lifted points are left out, the fit keeps to the
    plane."""
    n, u, v = _plane_axes(90.0)
    rng = np.random.default_rng(4)
    ks = np.arange(600)
    lift = np.where((ks >= 300) & (ks < 340), 1.5e-3, 0.0)
    pts = (1e-4 * ks)[:, None] * u + (lift + rng.normal(0.0, 2e-4, 600))[:, None] * n
    pl = _plane()
    _feed(pl, pts, v)
    fit = pl.fit()
    assert 35 <= pl.rejected <= 45
    assert math.degrees(_angle(fit.normal, n)) < 0.05
    plain = _plane()
    plain.add(pts, np.tile(v, (600, 1)))  # ungated: the lift is in the residual
    assert fit.resid_m < 2.2e-4 < 1.5 * 2.2e-4 < plain.fit().resid_m


def test_a_long_run_of_rejections_starts_afresh():
    """The points move onto another plane (5 mm off, 20 deg apart): after `restart_after`
    rejections in a row the fit starts again from them, and finds the new plane."""
    n, u, v = _plane_axes(60.0)
    n2, u2, _ = _plane_axes(80.0)
    rng = np.random.default_rng(5)
    a = (1e-4 * np.arange(400))[:, None] * u + rng.normal(0.0, 2e-4, (400, 3))
    b = a[-1] + 5e-3 * n2 + (1e-4 * np.arange(1, 401))[:, None] * u2 + rng.normal(
        0.0, 2e-4, (400, 3))
    pl = _plane()
    pl.restart_after = 60
    _feed(pl, a, v)
    assert _angle(pl.fit().normal, n) < math.radians(0.5)  # about the path: the axle only
    _feed(pl, b, v)
    assert pl.k < 400  # restarted: only the new plane's points
    assert _angle(pl.fit().normal, n2) < math.radians(0.5)


@pytest.mark.parametrize("gamma_deg", [30.0, 60.0, 90.0])
def test_mhe_with_geometry_beats_the_force_under_a_thrust_bias(gamma_deg):
    """The synthetic stream with the profile's noise and a further 3 % thrust bias (what the
    online scale would leave if the battery sagged unseen): the force's normal is degrees off,
    the fused one within 0.3 deg once the path spans a few cm (the fit is in use from then on).
    """
    st = make_stream(gamma_deg, seed=1, disturbance_n=0.0, t_approach=0.8, t_roll=3.0,
                     fn0=12.0)  # pressing as when drawing (>= 10 N), above geom_min_force_n
    st.thrust_n *= 1.03
    out = {}
    for geom in (False, True):
        mhe = ContactMhe(MheConfig(geometry=geom), st.mass_nominal)
        sols, idx = run(mhe, st, every=3)
        t = (st.t_ns[idx] - st.t_contact_ns) * 1e-9
        err = np.abs(np.degrees([s.inclination_rad for s in sols]) - gamma_deg)
        out[geom] = (t, err, sols)
    t, err_f, _ = out[False]
    _, err_g, sols = out[True]
    late = t >= 1.5
    assert np.sqrt(np.mean(err_f[late] ** 2)) > 1.0
    assert np.max(err_g[late]) < 0.3
    spans = [s.plane_span_m for s, tt in zip(sols, t, strict=True) if tt >= 1.5]
    assert np.all(np.isfinite(spans))


def test_no_plane_while_pressing_lightly():
    """Pressing under geom_min_force_n (a wheel may still be off the wall): no points, the
    force's reading alone."""
    st = make_stream(30.0, seed=2, disturbance_n=0.0, t_approach=0.8, t_roll=1.5, fn0=4.0)
    sols, _ = run(ContactMhe(MheConfig(), st.mass_nominal), st, every=3)
    assert any(s.contact for s in sols)
    assert all(math.isnan(s.plane_span_m) for s in sols)
    assert all(s.normal_w == s.normal_force_w for s in sols)
