"""MheWorker: solutions come back with their request time, merged requests lose no samples,
late solves are flagged, and the last good estimate ages out."""

from __future__ import annotations

import dataclasses
import threading

import numpy as np

from companion.estimation.mhe import ContactMhe, MheConfig, MheSample, MheWorker
from companion.estimation.mhe.synthetic import make_stream


def _samples(st, a, b):
    return [MheSample(t_ns=int(st.t_ns[k]), p_w=tuple(st.p_w[k]), q_wb=st.q_wb[k],
                      thrust_n=float(st.thrust_n[k]), arm_force_w=tuple(st.arm_force_w[k]))
            for k in range(a, b)]


def test_worker_answers_requests_and_matches_the_synchronous_estimator():
    st = make_stream(60.0, seed=0, t_approach=0.5, t_roll=1.0)
    got, done = [], threading.Event()

    def on_result(r):
        got.append(r)
        if r.request_ns == int(st.t_ns[-1]):
            done.set()

    w = MheWorker(MheConfig(), st.mass_nominal, on_result=on_result).start()
    try:
        k = 0
        while k < len(st.t_ns):  # the tick: a request per 4 samples (some merge if it lags)
            w.submit(int(st.t_ns[min(k + 4, len(st.t_ns)) - 1]), _samples(st, k, k + 4))
            k += 4
        assert done.wait(10.0)
    finally:
        w.stop()
    last = got[-1]
    assert last.solution.stamp_ns == last.request_ns == int(st.t_ns[-1])
    assert sum(r.merged for r in got) == (len(st.t_ns) + 3) // 4
    # every sample reached the estimator: the same answer as pushing them all synchronously
    ref = ContactMhe(MheConfig(), st.mass_nominal)
    for s in _samples(st, 0, len(st.t_ns)):
        ref.push(s.t_ns, s.p_w, s.q_wb, s.thrust_n, s.arm_force_w)
    np.testing.assert_allclose(last.solution.force_w, ref.solve().force_w, atol=1e-7)
    good = w.latest(last.request_ns)
    assert good is not None and good.ok
    # it ages out
    assert w.latest(last.request_ns + int(MheConfig().max_age_s * 1e9) + 1) is None


def test_worker_flags_late_solves():
    st = make_stream(30.0, seed=1, t_approach=0.5, t_roll=0.3)
    cfg = dataclasses.replace(MheConfig(), deadline_s=1e-4)  # nothing meets 0.1 ms
    res, done = [], threading.Event()
    w = MheWorker(cfg, st.mass_nominal, on_result=lambda r: (res.append(r), done.set())).start()
    try:
        w.submit(int(st.t_ns[60]), _samples(st, 0, 61))
        assert done.wait(10.0)
    finally:
        w.stop()
    assert res[0].solution.status == "late" and w.late == 1
