"""The core's entrance check: its fast path never passes what the full check refuses, and the
full check refuses what it should (non-finite, beyond a sensor's range, not a rotation)."""

from __future__ import annotations

import math
import random

import pytest

from companion.core.inputs import plausible, problem
from companion.msgs import AttitudeSample, FcuStatus, Header, ImuSample, MocapPose, ServoState

VALUES = [0.0, 1.0, -1.0, 35.0, 35.1, 156.9, 157.0, 99.9, 100.1, math.nan, math.inf,
          -math.inf, 1e4, -0.0]
QUAT = [1.0, 0.0, 0.5, 0.99, 0.995, 1.005, 1.01, math.nan]
JOINTS = [0.0, 1.0, -3.0, 6.28, -6.3, 49.9, 50.1, math.nan, math.inf, -0.0]


def h(rng=None, i=0):
    r = rng or random.Random(0)
    return Header(stamp_ns=r.choice([0, 5, -1]), recv_ns=r.choice([0, 7, -3]), seq=i,
                  source="x")


def test_fast_path_is_a_subset_of_the_full_check():
    rng = random.Random(1)
    passed = dict.fromkeys((ImuSample, MocapPose, AttitudeSample, ServoState), 0)
    for i in range(20000):
        hdr = h(rng, i)
        imu = ImuSample(header=hdr, gyro_b=tuple(rng.choice(VALUES) for _ in range(3)),
                        accel_b=tuple(rng.choice(VALUES) for _ in range(3)))
        pose = MocapPose(header=hdr, body_id=1, p_w=tuple(rng.choice(VALUES) for _ in range(3)),
                         q_wb=tuple(rng.choice(QUAT) for _ in range(4)), valid=rng.random() < 0.9)
        q = (rng.choice([(1.0, 0.0, 0.0, 0.0), (0.5, 0.5, -0.5, 0.5), (0.5, 0.5, 0.5)])
             if rng.random() < 0.5 else tuple(rng.choice(QUAT) for _ in range(4)))
        att = AttitudeSample(header=hdr, q_wb=q, omega_b=tuple(
            rng.choice(VALUES) for _ in range(rng.choice([3, 3, 2]))))
        n = rng.choice([4, 4, 4, 3])
        servo = ServoState(header=hdr, q=tuple(rng.choice(JOINTS) for _ in range(n)),
                           qd=tuple(rng.choice(JOINTS) for _ in range(rng.choice([n, n, 2]))),
                           fresh=(True,) * rng.choice([n, n, 1]))
        for m in (imu, pose, att, servo):
            if plausible(m):
                passed[type(m)] += 1
                assert problem(m) is None, m
    # the fast path does take the common case (random poses are seldom rotations)
    assert min(passed[t] for t in (ImuSample, AttitudeSample, ServoState)) > 50


HDR = Header(stamp_ns=1, recv_ns=2, seq=1, source="x")


@pytest.mark.parametrize("msg, words", [
    (ImuSample(header=HDR, gyro_b=(0.0, math.nan, 0.0), accel_b=(0.0, 0.0, 9.8)), "finite"),
    (ImuSample(header=HDR, gyro_b=(0.0, 0.0, 0.0), accel_b=(0.0, 0.0, 200.0)), "beyond"),
    (MocapPose(header=HDR, body_id=1, p_w=(0.0, 0.0, 1.0), q_wb=(0.5, 0.0, 0.0, 0.0),
               valid=True), "not a rotation"),
    (MocapPose(header=HDR, body_id=1, p_w=(0.0, 1e3, 1.0), q_wb=(1.0, 0.0, 0.0, 0.0),
               valid=True), "beyond"),
    (ServoState(header=HDR, q=(0.0, math.inf), qd=(0.0, 0.0), fresh=(True, True)), "finite"),
    (ServoState(header=HDR, q=(0.0,), qd=(0.0, 0.0), fresh=(True,)), "rates"),
    (FcuStatus(header=HDR, armed=True, offboard=True, link_ok=True, battery_v=math.nan),
     "battery"),
])
def test_refused_with_a_reason(msg, words):
    why = problem(msg)
    assert why is not None and words in why


def test_an_invalid_flagged_pose_is_the_estimators_business():
    m = MocapPose(header=HDR, body_id=1, p_w=(0.0, 0.0, 0.0), q_wb=(1.0, 0.0, 0.0, 0.0),
                  valid=False)
    assert problem(m) is None
