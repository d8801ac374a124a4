"""The control cycle against the emulator at 1 Mbps, both protocols."""

from servo_emu_helpers import IDS, MODEL, is_stale, make_bus, make_emulator, stamp

from servo_driver.emulator import Faults
from servo_driver.protocol.tables import MODELS


def test_full_four_servo_cycle_moves_the_servos(protocol):
    emu = make_emulator(protocol)
    bus = make_bus(emu, protocol)
    try:
        torque = MODELS[MODEL[protocol]]["torque_enable"]
        for i in IDS:
            assert bus.write(i, torque.addr, b"\x01") is not None  # acknowledged
        results = [bus.cycle({i: 2048 + 100 * i for i in IDS}) for _ in range(400)]
        assert sum(len(r.fresh) == 4 for r in results) > 200
        last = results[-1]
        for i in IDS:  # the emulated servos followed the goals we sent
            assert emu.servo(i).goal_position == 2048 + 100 * i
        final = bus.cycle({i: 2048 + 100 * i for i in IDS})
        assert {i: r.position for i, r in final.fresh.items()} == {
            i: 2048 + 100 * i for i in final.fresh}
        assert last.t_done_ns >= last.t_send_ns
        assert bus.counters.cycles == 401 and bus.counters.stale_rejected >= 0
    finally:
        emu.stop()


def test_cycle_budget_allows_250_hz_at_1_mbps(protocol):
    """By the timing model (not the wall clock): a cycle whose replies are all missing still
    ends inside a 4 ms period, with 1 ms adapter latency and 1 ms host margin."""
    emu = make_emulator(protocol)
    try:
        from servo_driver.transport import LinkTiming
        bus = make_bus(emu, protocol, timing=LinkTiming(1_000_000, adapter_latency_s=1e-3))
        assert bus.cycle_budget_s() < 1 / 250
    finally:
        emu.stop()


def test_one_write_per_cycle_carries_sync_write_and_sync_read(protocol):
    emu = make_emulator(protocol)
    bus = make_bus(emu, protocol)
    try:
        writes = []
        real_write = bus.port.write
        bus.port.write = lambda data: (writes.append(data), real_write(data))[1]
        n = 0
        while n < 50:  # until a complete cycle: the emulator has parsed everything before it
            n += 1
            if len(bus.cycle({i: 2000 for i in IDS}).fresh) == len(IDS):
                break
        assert len(writes) == n  # one write per cycle...
        assert emu.stats.instructions == 2 * n  # ...holding SYNC_WRITE and SYNC_READ
    finally:
        emu.stop()


def test_readings_are_fresh_and_read_length_alternates(protocol):
    emu = make_emulator(protocol)
    emu.on_sample = stamp
    bus = make_bus(emu, protocol)
    codec = bus.codec
    try:
        writes = []
        real_write = bus.port.write
        bus.port.write = lambda data: (writes.append(data), real_write(data))[1]
        for _ in range(50):
            r = bus.cycle({i: 2048 for i in IDS})
            assert not any(is_stale(x, protocol) for x in r.fresh.values())
        lengths = []
        for frame in writes:
            buf = bytearray(frame)
            while buf:
                inst, used = codec.decode_instruction(buf)
                del buf[:used]
                if inst and inst.inst == codec.SYNC_READ:
                    lengths.append(inst.params[1] if protocol == "sts" else inst.params[2])
        base = 4 if protocol == "sts" else 8
        assert lengths == [base + (k + 1) % 2 for k in range(50)]  # last cycle's reply != ours
    finally:
        emu.stop()


def test_echoing_adapter(protocol):
    """Adapter without echo suppression: our own frames come back first. For Feetech an echoed
    unicast READ is a valid status frame, so the bus must strip the echo explicitly."""
    emu = make_emulator(protocol, Faults(echo=True))
    emu.on_sample = stamp
    bus = make_bus(emu, protocol, echo=True)
    try:
        results = [bus.cycle({i: 2048 for i in IDS}) for _ in range(200)]
        assert sum(len(r.fresh) for r in results) > 600
        assert not any(is_stale(x, protocol) for r in results for x in r.fresh.values())
        table = MODELS[MODEL[protocol]]
        reply = bus.read(2, table["model_number"].addr, 2)
        assert reply is not None and int.from_bytes(reply.params, "little") == table.model_number
        bus.port.close()
        if protocol == "sts":  # the same read without echo handling takes its own echo
            naive = make_bus(emu, protocol, echo=False)
            echo = naive.read(2, table["model_number"].addr, 2)
            assert echo.error == 0x02 and echo.params == bytes((table["model_number"].addr, 2))
            naive.port.close()
    finally:
        emu.stop()
