"""Property tests of the MHE's constraints: whatever the data and the cone's normal, the reported
force lies in the friction pyramid (so it never pulls); without constraints it is the KF's."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.estimation.mhe import ContactMhe, MheConfig

M = 2.4
G = 9.80665


def _feed(mhe, rng, f_true, n_nodes=12):
    p = np.zeros(3)
    v = np.zeros(3)
    t = 1_000_000_000
    for _ in range(n_nodes):
        dt = rng.choice([1 / 240, 2 / 240])
        thrust = M * G
        a = (f_true + np.array((0, 0, thrust))) / M - np.array((0, 0, G))
        p = p + v * dt + 0.5 * a * dt * dt
        v = v + a * dt
        t += round(dt * 1e9)
        mhe.push(t, tuple(p + rng.normal(0, 2e-4, 3)), (1.0, 0.0, 0.0, 0.0), thrust)


unit = st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)).filter(
    lambda x: math.sqrt(sum(c * c for c in x)) > 0.2)


@settings(max_examples=25, deadline=None)
@given(n=unit, f=st.tuples(*[st.floats(-20, 20)] * 3), seed=st.integers(0, 10_000))
def test_reported_force_is_in_the_cone(n, f, seed):
    cfg = MheConfig(horizon=6, cone_stride=3)
    mhe = ContactMhe(cfg, M)
    nn = np.array(n) / np.linalg.norm(n)
    mhe.set_cone_normal(tuple(nn))
    rng = np.random.default_rng(seed)
    _feed(mhe, rng, np.array(f))
    frame = mhe._cone.copy()  # the cone of this solve (a confident one moves it afterwards)
    s = mhe.solve()
    if not s.ok:  # reported as failed: then nothing is claimed about the force
        return
    fw = np.array(s.force_w)
    t1, t2 = frame[3:6], frame[6:9]
    assert fw @ nn >= -1e-9
    for c, s_ in ((1.0, 0.0), (-0.5, math.sqrt(3) / 2), (-0.5, -math.sqrt(3) / 2)):
        assert (c * t1 + s_ * t2) @ fw <= cfg.mu_cone * (fw @ nn) + 1e-9


@settings(max_examples=15, deadline=None)
@given(f=st.tuples(*[st.floats(-20, 20)] * 3), seed=st.integers(0, 10_000))
def test_unconstrained_equals_its_filter(f, seed):
    mhe = ContactMhe(MheConfig(horizon=6, friction_cone=False, noise_bound_sigma=0.0), M)
    _feed(mhe, np.random.default_rng(seed), np.array(f))
    s = mhe.solve()
    x, _ = mhe.filter_state()
    np.testing.assert_allclose(s.force_w, x[6:9], atol=1e-9)
    np.testing.assert_allclose(s.p_w, x[0:3], atol=1e-9)


@settings(max_examples=25, deadline=None)
@given(n=unit, f=st.tuples(*[st.floats(-20, 20)] * 3), seed=st.integers(0, 10_000),
       bound=st.sampled_from([6.0, 1.5]))
def test_shortcuts_equal_the_qp(n, f, seed, bound):
    """Whichever path answers (the unconstrained window, the cone nodes' QP, the full QP), the
    answer is the full QP's, on any data and cone."""
    cfg = MheConfig(horizon=6, cone_stride=3, noise_bound_sigma=bound)
    sols = []
    for fast in (True, False):
        mhe = ContactMhe(dataclasses.replace(cfg, fast_path=fast), M, private_form=True)
        mhe.set_cone_normal(tuple(np.array(n) / np.linalg.norm(n)))
        _feed(mhe, np.random.default_rng(seed), np.array(f))
        sols.append(mhe.solve())
    if not (sols[0].ok and sols[1].ok):
        return
    np.testing.assert_allclose(sols[0].force_w, sols[1].force_w, atol=1e-8)
    np.testing.assert_allclose(sols[0].p_w, sols[1].p_w, atol=1e-9)
