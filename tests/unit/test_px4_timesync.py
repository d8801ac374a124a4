"""The PX4 adapter's pure parts: TIMESYNC offset estimation and parameter encoding."""

import math

import pytest

from companion.adapters.px4.link import OffsetEstimator, decode_param, encode_param, mavlink2

MS = 1_000_000


def test_offset_is_recovered_from_round_trips_with_asymmetric_delays():
    # ours = theirs + 5 s; out and back delays differ, some round trips stalled by the host
    true = 5_000 * MS
    est = OffsetEstimator()
    for k in range(40):
        sent = 10_000 * MS + k * 100 * MS
        out = 200_000 if k % 5 else 4 * MS  # one in five stalled on the way out
        back = 100_000
        remote = sent + out - true
        assert est.add(sent, remote, sent + out + back) or out + back > est.max_rtt_ns
    # the best round trips are 0.3 ms: the error is within half of one
    assert abs(est.offset_ns - true) <= 150_000
    assert est.rtt_ns == 300_000


def test_long_round_trips_are_rejected():
    est = OffsetEstimator()
    assert not est.add(0, 0, 20 * MS)
    assert est.offset_ns is None and est.rejected == 1
    assert not est.add(10 * MS, 0, 9 * MS)  # negative round trip: clock went backwards


def test_a_reboot_of_the_other_side_restarts_the_estimate_after_three_samples():
    est = OffsetEstimator()
    for k in range(10):
        est.add(k * MS, k * MS - 1000 * MS, k * MS + 100_000)
    assert abs(est.offset_ns - 1000 * MS) < MS
    # the other side rebooted: its clock restarted at 0 at our time 50 s
    for k in range(2):
        t = 50_000 * MS + k * MS
        assert not est.add(t, t - 50_000 * MS, t + 100_000)
    assert abs(est.offset_ns - 1000 * MS) < MS  # one or two outliers do not move it
    t = 50_010 * MS
    assert est.add(t, t - 50_000 * MS, t + 100_000)
    assert abs(est.offset_ns - 50_000 * MS) < MS


@pytest.mark.parametrize("value", [0, 1, 2, 11, 400, -1, 2**31 - 1, -(2**31)])
def test_int32_parameters_use_px4s_bytewise_encoding(value):
    f = encode_param(value, mavlink2.MAV_PARAM_TYPE_INT32)
    assert decode_param(f, mavlink2.MAV_PARAM_TYPE_INT32) == value
    if value == 2:
        assert f != 2.0 and f < 1e-40  # not a cast: the int's bytes, a denormal


def test_real_parameters_pass_through():
    assert decode_param(0.15, mavlink2.MAV_PARAM_TYPE_REAL32) == 0.15
    assert math.isclose(encode_param(6.5, mavlink2.MAV_PARAM_TYPE_REAL32), 6.5)
