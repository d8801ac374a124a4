"""A loaded host: a peer that answers late now and then, and a host that wakes after a cycle's
deadline, must not make live servos flap between lost and back; a dead servo is still lost.

Claims are made in bus cycles and request stamps (the bus's own bookkeeping), never in elapsed
wall time: the pacing below only sets the cycle rate.
"""

import subprocess
import sys
import threading
import time

from servo_emu_helpers import IDS, MODEL, make_bus, make_emulator

from servo_driver.bus import Bus
from servo_driver.emulator import Faults
from servo_driver.protocol.tables import MODELS
from servo_driver.transport import LinkTiming, SerialPort

PERIOD_S = 0.004  # 250 Hz, the service's bus rate


def paced(bus, n: int, goals=None, on_cycle=None) -> list:
    """n cycles on a 250 Hz schedule (a late cycle is not caught up in a burst)."""
    out, t_next = [], time.monotonic()
    for k in range(n):
        if on_cycle is not None:
            on_cycle(k)
        out.append(bus.cycle(goals))
        t_next += PERIOD_S
        time.sleep(max(0.0, t_next - time.monotonic()))
        t_next = max(t_next, time.monotonic() - PERIOD_S)
    return out


def transitions(results, dev_id: int) -> list[tuple[int, bool]]:
    """(cycle index, now lost) at each change of the servo's lost flag."""
    out, was = [], False
    for k, r in enumerate(results):
        now = dev_id in r.lost
        if now != was:
            out.append((k, now))
        was = now
    return out


def test_late_replies_flap_a_count_rule_but_not_the_timed_one(protocol):
    """Every 20th reply 10 ms late (one in five cycles at 250 Hz: the FIFO holds the replies
    behind it, so two or three cycles miss). Lost after 2 silent cycles, the servos flap; lost
    after 3 cycles spanning 50 ms and back after 3 fresh, they never do, and a dead servo is
    lost once its silence spans 50 ms of requests, back on its third fresh reading."""
    faults = Faults(late_every=20, late_s=0.010)
    emu = make_emulator(protocol, faults)
    try:
        count_rule = make_bus(emu, protocol, lost_after=2)
        flaps = paced(count_rule, 300, {i: 2048 for i in IDS})
        assert emu.stats.late > 40
        assert sum(len(transitions(flaps, i)) for i in IDS) > 20  # the fault is real

        emu.stats.late = 0
        timed = Bus(SerialPort(emu.path, 1_000_000), count_rule.table, IDS,
                    timing=count_rule.timing, lost_after=3, lost_after_s=0.05, back_after=3)
        count_rule.port.close()

        def fault(k: int) -> None:
            if k == 300:
                faults.dead_ids.add(3)
            if k == 400:  # alive again, on time (a steady late peer could keep it lost)
                faults.dead_ids.clear()
                faults.late_every = 0

        res = paced(timed, 500, {i: 2048 for i in IDS}, on_cycle=fault)
    finally:
        emu.stop()
    assert emu.stats.late > 40 and timed.counters.timeouts > 40  # the same misses...
    for i in (1, 2, 4):  # ...and no live servo ever declared lost
        assert transitions(res, i) == [], (i, transitions(res, i))
    (k_lost, lost), (k_back, back) = transitions(res, 3)
    assert lost and not back and 300 < k_lost < 400 < k_back
    # lost on the first cycle where 3 silent cycles span 50 ms of requests, not before
    first = k_lost
    while 3 not in res[first - 1].fresh:
        first -= 1
    span = [res[k].t_send_ns - res[first].t_send_ns for k in (k_lost - 1, k_lost)]
    assert k_lost - first + 1 >= 3 and span[1] >= 50_000_000
    assert k_lost - first + 1 == 3 or span[0] < 50_000_000
    # back on its third fresh reading in a row, not on the first
    fresh_again = [k for k in range(400, k_back + 1) if 3 in res[k].fresh]
    assert fresh_again[-3:] == [k_back - 2, k_back - 1, k_back]


_HOG = "x = 0\nwhile not stop.is_set():\n    x += 1\n"


def test_a_host_that_wakes_after_the_deadline_takes_the_replies_that_came(protocol, tmp_path):
    """The emulator in its own process answers in time; in this process a thread holding the
    GIL for 20 ms switch intervals makes the bus thread wake long after each cycle's deadline,
    the replies waiting in the pty. They are this cycle's answers: fresh, not missing."""
    link = str(tmp_path / "servo")
    emu = subprocess.Popen([sys.executable, "-m", "servo_driver.emulator", "--model",
                            MODEL[protocol], "--link", link, "--return-delay-us", "0"],
                           stdout=subprocess.PIPE, text=True)
    stop = threading.Event()
    switch = sys.getswitchinterval()
    try:
        assert emu.stdout.readline().startswith("READY")
        bus = Bus(SerialPort(link, 1_000_000), MODELS[MODEL[protocol]], IDS,
                  timing=LinkTiming(1_000_000, adapter_latency_s=0.5e-3))
        paced(bus, 20)  # the port open, the servos answering
        done = bus.counters.complete
        sys.setswitchinterval(0.02)
        hog = threading.Thread(target=exec, args=(_HOG, {"stop": stop}), daemon=True)
        hog.start()
        before = bus.counters.cycles
        late = []
        t_next = time.monotonic()
        for _ in range(100):
            r = bus.cycle()
            late.append(r.t_done_ns - r.t_send_ns > bus.timing.budget_ns(0, 0, 0) + 4_000_000)
            t_next += PERIOD_S
            time.sleep(max(0.0, t_next - time.monotonic()))
        n = bus.counters.cycles - before
    finally:
        stop.set()
        sys.setswitchinterval(switch)
        emu.terminate()
        emu.communicate(timeout=10)
    # the hog did its job: most cycles ended long past their deadline...
    assert sum(late) > 0.5 * n, sum(late)
    # ...and yet nearly every cycle got all four answers (a late peer may cost a few)
    assert bus.counters.complete - done >= 0.9 * n, bus.counters
