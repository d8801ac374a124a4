"""Control tables: layout sanity and value encodings."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from servo_driver.protocol.tables import MODELS, STS3215, XL330_M288, XM430_W350
from servo_driver.transport import LinkTiming


@pytest.mark.parametrize("table", list(MODELS.values()), ids=list(MODELS))
def test_registers_do_not_overlap_and_fit_memory(table):
    spans = sorted((r.addr, r.addr + r.size, r.name) for r in table.registers.values())
    for (_, end, a), (start, _, b) in zip(spans, spans[1:], strict=False):
        assert end <= start, f"{a} overlaps {b}"
    assert spans[-1][1] <= table.memory_size


def test_key_addresses_match_the_vendor_tables():
    assert (STS3215["goal_position"].addr, STS3215["present_position"].addr) == (42, 56)
    assert STS3215.block("present_position", "present_velocity") == (56, 4)
    assert XL330_M288.block("present_velocity", "present_position") == (128, 8)
    assert (XM430_W350["goal_position"].addr, XM430_W350["return_delay_time"].addr) == (116, 9)
    assert (XL330_M288.model_number, XM430_W350.model_number, STS3215.model_number) == (
        1200, 1020, 777)
    assert XL330_M288["present_current"].scale == 1e-3 and XM430_W350["present_current"].scale \
        == pytest.approx(2.69e-3)


def test_sign_magnitude_and_twos_complement():
    reg = STS3215["present_velocity"]
    assert reg.encode(-5) == bytes((5, 0x80)) and reg.decode(bytes((5, 0x80))) == -5
    reg = XL330_M288["present_velocity"]
    assert reg.encode(-1) == b"\xff\xff\xff\xff" and reg.decode(b"\xfd\xff\xff\xff") == -3
    with pytest.raises(ValueError):
        STS3215["goal_position"].encode(1 << 15)


@given(st.integers(-(1 << 15) + 1, (1 << 15) - 1))
def test_sign_magnitude_round_trip(v):
    reg = STS3215["goal_position"]
    assert reg.decode(reg.encode(v)) == v


@given(st.integers(-(1 << 31), (1 << 31) - 1))
def test_int32_round_trip(v):
    reg = XM430_W350["goal_position"]
    assert reg.decode(reg.encode(v)) == v


def test_baud_codes():
    assert STS3215.baud_code(1_000_000) == 0 and XL330_M288.baud_code(1_000_000) == 3
    with pytest.raises(ValueError):
        XL330_M288.baud_code(500_000)  # X-series has no 500 k


def test_deadline_model_matches_the_research_budget():
    # STS: 20 B sync-write + 12 B sync-read + 4 x 10 B status = 72 B -> 0.72 ms at 1 Mbps
    t = LinkTiming(1_000_000, turnaround_s=50e-6, adapter_latency_s=0.0, margin_s=0.0)
    assert t.budget_s(32, 40, 4) == pytest.approx(0.92e-3)
    # Dynamixel factory Return Delay Time (500 us) adds 2 ms for four servos
    t = LinkTiming(1_000_000, return_delay_s=500e-6, turnaround_s=50e-6, adapter_latency_s=0.0,
                   margin_s=0.0)
    assert t.budget_s(52, 76, 4) == pytest.approx(3.48e-3)
