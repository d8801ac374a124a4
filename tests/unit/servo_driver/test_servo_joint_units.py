"""Joint calibration: ticks <-> radians and rad/s, both directions."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from servo_driver.servos import Joint


def test_centre_tick_is_joint_zero_and_direction_flips():
    j = Joint("shoulder", 1)
    assert j.to_ticks(0.0) == 2048 and j.to_rad(2048) == 0.0
    assert j.to_rad(3072) == pytest.approx(math.pi / 2)
    flipped = Joint("elbow", 2, direction=-1)
    assert flipped.to_rad(3072) == pytest.approx(-math.pi / 2)
    assert flipped.to_ticks(-math.pi / 2) == 3072


def test_velocity_units_per_model():
    sts = Joint("a", 1, "STS3215")
    assert sts.rate_to_si(4096) == pytest.approx(2 * math.pi)  # 1 unit = 1 step/s
    dxl = Joint("b", 1, "XM430-W350", direction=-1)
    assert dxl.rate_to_si(100) == pytest.approx(-100 * 0.229 * 2 * math.pi / 60)


@given(st.integers(0, 4095), st.sampled_from([1, -1]), st.floats(0, 2 * math.pi))
def test_ticks_round_trip(ticks, direction, offset):
    j = Joint("j", 1, direction=direction, offset_rad=offset)
    assert j.to_ticks(j.to_rad(ticks)) == ticks


def test_invalid_calibration_is_refused():
    with pytest.raises(ValueError):
        Joint("j", 1, direction=2)
    with pytest.raises(ValueError):
        Joint("j", 1, min_rad=1.0, max_rad=0.0)
