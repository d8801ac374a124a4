"""The FCU emulation's attitude law, written out on floats, against the same law in quaternion
helpers (PX4's AttitudeControl::update as `sim/fcu.py` first wrote it)."""

import math

import numpy as np
import pytest

from companion.dynamics.frames import qconj, qmul, qnormalize
from sim.fcu import Fcu
from sim.scenario import load_scenario


def _z_axis(q):
    w, x, y, z = q
    return (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))


def reference_attitude(fcu: Fcu, q, qd):
    e_z, e_z_d = _z_axis(q), _z_axis(qd)
    c = (e_z[1] * e_z_d[2] - e_z[2] * e_z_d[1], e_z[2] * e_z_d[0] - e_z[0] * e_z_d[2],
         e_z[0] * e_z_d[1] - e_z[1] * e_z_d[0])
    dot = sum(a * b for a, b in zip(e_z, e_z_d, strict=True))
    qr = qnormalize((1.0 + dot, *c)) if dot > -0.99999 else (0.0, 1.0, 0.0, 0.0)
    qd_red = qmul(qr, q)
    qm = qmul(qconj(qd_red), qd)
    if qm[0] < 0.0:
        qm = tuple(-v for v in qm)
    yw = fcu.p.yaw_weight
    qd = qmul(qd_red, (math.cos(yw * math.acos(min(1.0, qm[0]))), 0.0, 0.0,
                       math.sin(yw * math.asin(max(-1.0, min(1.0, qm[3]))))))
    qe = qmul(qconj(q), qd)
    s = 2.0 if qe[0] >= 0.0 else -2.0
    r = [s * qe[1 + i] * fcu.att_p[i] for i in range(3)]
    if yw > 1e-4:
        r[2] /= yw
    return tuple(max(-m, min(m, v)) for v, m in zip(r, fcu.rate_max, strict=True))


@pytest.fixture(scope="module")
def fcu():
    return Fcu(load_scenario("nominal-hover").profile.fcu, 0.5)


def test_attitude_law_matches_the_quaternion_form(fcu):
    rng = np.random.default_rng(3)
    for k in range(2000):
        q = qnormalize(tuple(rng.normal(size=4)))
        if k % 3 == 0:  # small errors, where the rate limits do not clip
            qd = qnormalize(tuple(np.array(q) + 0.02 * rng.normal(size=4)))
        else:
            qd = qnormalize(tuple(rng.normal(size=4)))
        got = fcu._attitude(q, qd)
        assert got == pytest.approx(reference_attitude(fcu, q, qd), rel=1e-12, abs=1e-15)


def test_opposite_thrust_axes_take_the_fixed_reduced_rotation(fcu):
    q = (1.0, 0.0, 0.0, 0.0)
    qd = (0.0, 1.0, 0.0, 0.0)  # upside down: the reduced rotation is ill-defined
    assert fcu._attitude(q, qd) == pytest.approx(reference_attitude(fcu, q, qd), abs=1e-15)
