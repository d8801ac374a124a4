"""Mailbox, clock and the thrust model: pure parts stepped by hand."""

import pytest

from companion.config.params import ThrustModelConfig, VehicleModel
from companion.core.clock import ManualClock
from companion.core.mailbox import Mailbox
from companion.estimation.thrust import ThrustModel
from companion.msgs import Header, ImuSample


def _imu(seq, recv):
    return ImuSample(header=Header(stamp_ns=recv - 2, recv_ns=recv, seq=seq, source="px4.imu"),
                     gyro_b=(0.0, 0.0, 0.0), accel_b=(0.0, 0.0, 9.8))


def test_mailbox_hands_out_only_what_has_arrived_in_arrival_order():
    box = Mailbox()
    for seq, recv in [(1, 30), (2, 10), (3, 20), (4, 20)]:
        box.put(_imu(seq, recv))
    assert [m.header.seq for m in box.drain(19)] == [2]
    assert [m.header.seq for m in box.drain(25)] == [3, 4]  # ties keep insertion order
    assert box.drain(29) == []
    assert [m.header.seq for m in box.drain(30)] == [1]


def test_mailbox_overflow_drops_oldest_and_counts():
    box = Mailbox(capacity=3)
    for i in range(5):
        box.put(_imu(i, 100 + i))
    assert box.dropped == 2
    assert [m.header.seq for m in box.drain(1000)] == [2, 3, 4]


def test_manual_clock_never_goes_back():
    c = ManualClock()
    c.set(5)
    assert c.now_ns() == 5
    with pytest.raises(ValueError):
        c.set(4)


def test_thrust_model_nominal_map_and_learning():
    veh = VehicleModel()
    m = 2.4
    tm = ThrustModel(ThrustModelConfig(), veh, m)
    assert tm.to_newtons(tm.hover_thrust) == pytest.approx(m * veh.gravity_mps2)
    assert tm.hover_thrust == pytest.approx(2.4 * 9.80665 / 44.0)
    # truth: 5 % more thrust per unit command; hold the command and feed what an IMU would read
    u = tm.hover_thrust
    for _ in range(2000):
        tm.command(u, 0.004)
        tm.update(0.004, 1.05 * u * veh.max_thrust_n / m)
    assert tm.scale == pytest.approx(1.05, abs=2e-3)
    assert tm.to_normalized(m * veh.gravity_mps2) == pytest.approx(u / 1.05,
                                                                                   rel=3e-3)


def test_thrust_model_rejects_a_bump():
    tm = ThrustModel(ThrustModelConfig(), VehicleModel(), 2.4)
    tm.command(tm.hover_thrust, 0.004)
    before = tm.scale
    tm.update(0.004, 60.0)  # a contact or a crash, not thrust
    assert tm.scale == before and tm.rejected == 1
