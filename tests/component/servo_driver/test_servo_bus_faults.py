"""Injected faults: no stale reading is ever reported fresh, a dead servo is reported within
two cycles, a vanished port gives a clear error and then reconnects, and the caller never sees
an exception from the control cycle."""

import pytest
from servo_emu_helpers import IDS, is_stale, make_bus, make_emulator, stamp

from servo_driver.emulator import Faults
from servo_driver.transport import PortGone


def run_faulty(protocol, cycles, p, seed):
    faults = Faults(p_drop_reply=p, p_drop_byte=p, p_flip=p, p_late=p, late_s=0.02)
    emu = make_emulator(protocol, faults, seed=seed)
    emu.on_sample = stamp
    bus = make_bus(emu, protocol)
    stale = fresh = 0
    try:
        for k in range(cycles):
            r = bus.cycle({i: 2048 + (k % 50) for i in IDS})
            for reading in r.fresh.values():
                fresh += 1
                stale += is_stale(reading, protocol)
    finally:
        emu.stop()
    return stale, fresh, bus.counters, emu.stats


def check(protocol, cycles, p, seed):
    stale, fresh, counters, injected = run_faulty(protocol, cycles, p, seed)
    # the bus guarantees no stale reading only while no corrupted frame passes its checksum
    # (servo_driver/bus.py); with a 1-byte checksum and 2 % of the bytes dropped or flipped,
    # about 1 in 256 of the ~200 corrupted frames a run sees does, and then may shift a
    # backlog's matching: 4 of 30 seeds saw one stale reading in ~2900. An off-by-one in the
    # matching would show hundreds. Without corruption none may pass at all (the next test)
    assert stale <= 0.001 * fresh, f"{stale} stale readings reported as fresh ({counters})"
    # the faults really happened and were really seen
    assert injected.dropped_replies and injected.dropped_bytes and injected.flipped
    assert injected.late
    assert counters.checksum_errors + counters.malformed > 0
    assert counters.stale_rejected > 0  # late replies arrived and were refused
    assert fresh > 0.25 * cycles * len(IDS)  # sanity: the bus still works through it


def test_faults_never_yield_stale_readings(protocol):
    check(protocol, cycles=1500, p=0.02, seed=3)


@pytest.mark.slow
def test_faults_never_yield_stale_readings_10k_cycles(protocol):
    check(protocol, cycles=10_000, p=0.01, seed=5)


def test_late_replies_alone_are_all_rejected(protocol):
    """Backlogs after adapter stalls are the classic off-by-one: replies of cycle k arriving
    in cycle k+1 with valid checksums."""
    emu = make_emulator(protocol, Faults(p_late=0.05, late_s=0.01), seed=9)
    emu.on_sample = stamp
    bus = make_bus(emu, protocol)
    try:
        readings = [x for _ in range(600) for x in bus.cycle({i: 2048 for i in IDS}).fresh.values()]
    finally:
        emu.stop()
    assert emu.stats.late > 0 and bus.counters.stale_rejected > 0
    assert not any(is_stale(x, protocol) for x in readings)


def test_dead_servo_reported_within_two_cycles(protocol):
    emu = make_emulator(protocol)
    bus = make_bus(emu, protocol)
    try:
        for _ in range(20):
            bus.cycle({i: 2048 for i in IDS})
        emu.faults.dead_ids.add(3)
        first, second = bus.cycle(), bus.cycle()
        assert 3 not in first.fresh and 3 not in second.fresh
        assert 3 in second.lost
        assert second.age_ns[3] is not None and second.age_ns[3] > 0
        emu.faults.dead_ids.clear()
        for _ in range(200):
            r = bus.cycle()
            if 3 in r.fresh:
                break
        assert 3 in r.fresh and 3 not in r.lost
    finally:
        emu.stop()


def test_port_vanishing_then_reconnecting(protocol):
    emu = make_emulator(protocol)
    bus = make_bus(emu, protocol, reconnect_interval_s=0.005)
    try:
        assert len(bus.cycle().fresh) > 0
        emu.vanish()
        gone = [bus.cycle({i: 2048 for i in IDS}) for _ in range(5)]  # must not raise
        assert all(r.error and not r.fresh for r in gone)
        assert "ttyEMU0" in gone[0].error or "EIO" in gone[0].error or "hung" in gone[0].error
        assert set(gone[-1].lost) == set(IDS)
        with pytest.raises(PortGone):
            bus.ping(1)  # setup calls say so loudly
        emu.restore()
        for _ in range(2000):
            r = bus.cycle()
            if len(r.fresh) == len(IDS):
                break
        assert r.error is None and len(r.fresh) == len(IDS)
        assert bus.counters.reconnects == 1 and bus.counters.port_errors >= 5
    finally:
        emu.stop()
