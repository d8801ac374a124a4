"""The live service's own faults, with its real tick loop, clock and MCAP log: a host stall
(tick overrun) and a restart after kill -9 (the torn log recovered at startup). Counts and
logged records, not wall-clock timings."""

from __future__ import annotations

import asyncio
import socket
import time

from companion.config.params import CompanionConfig
from companion.config.schema import load
from companion.logging.reader import is_complete, read_log
from companion.logging.writer import McapLog
from companion.msgs import Header, ImuSample, ServiceEvent
from companion.service.runtime import Service


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def live_cfg(log_dir) -> CompanionConfig:
    return load(CompanionConfig, {"tick_hz": 250, "live": {
        "px4": {"url": f"udpin:127.0.0.1:{free_port()}", "preflight": False},
        "mocap": {"server": "127.0.0.1", "local": "127.0.0.1", "command_port": free_port(),
                  "data_port": free_port()},
        "use_servo_bus": False, "log_dir": str(log_dir)}})


def records(path, topic):
    return [m for _t, _s, m in read_log(path, topics={topic})]


def test_tick_overrun_is_counted_logged_and_not_caught_up(tmp_path):
    path = tmp_path / "overrun.mcap"

    async def main() -> Service:
        svc = Service(live_cfg(tmp_path), log_path=path)
        ticker = asyncio.create_task(svc._tick_loop())
        await asyncio.sleep(0.2)
        time.sleep(0.2)  # the host stalls the event loop for 50 tick periods
        await asyncio.sleep(0.2)
        ticker.cancel()
        await asyncio.gather(ticker, return_exceptions=True)
        svc.log.close()
        return svc

    svc = asyncio.run(main())
    events = records(path, "/service/event")
    assert svc.overruns >= 1 and len(events) == svc.overruns  # (a loaded host may add some)
    assert all(isinstance(e, ServiceEvent) and e.kind == "tick_overrun" for e in events)
    assert [e.count for e in events] == list(range(1, svc.overruns + 1))
    ticks = [r.header.stamp_ns for r in records(path, "/tick")]
    assert len(ticks) == svc.ticks
    period = svc.cfg.tick_period_ns
    gaps = [b - a for a, b in zip(ticks, ticks[1:], strict=False)]
    i = max(range(len(gaps)), key=gaps.__getitem__)
    assert gaps[i] >= 40 * period  # the stall, between two ticks
    # after it the schedule restarts from the late tick: no burst of the 50 missed ones
    after = [t for t in ticks if ticks[i + 1] < t <= ticks[i + 1] + 2 * period]
    assert len(after) <= 2


def test_a_restarted_service_recovers_the_killed_runs_log(tmp_path):
    """What a kill -9 leaves (flushed chunks, no summary or footer: the file cut short) is
    found by the next service started on the same log directory, rewritten into a valid
    NAME.recovered.mcap before it flies, and named in the new run's log."""
    old = tmp_path / "flight-old.mcap"
    small_chunks = load(CompanionConfig, {"log": {"chunk_size_bytes": 4096}}).log
    with McapLog(old, {"seed": 1}, small_chunks) as log:
        for k in range(3000):
            t = 1_000_000_000 + k * 4_000_000
            log.write(ImuSample(header=Header(stamp_ns=t, recv_ns=t, seq=k, source="px4.imu"),
                                gyro_b=(0.0, 0.0, 0.0), accel_b=(0.0, 0.0, 9.8)), t)
    data = old.read_bytes()
    old.write_bytes(data[: len(data) // 2])  # the tail a kill -9 never wrote
    assert not is_complete(old)

    new = tmp_path / "flight-new.mcap"

    async def main() -> Service:
        svc = Service(live_cfg(tmp_path), log_path=new)
        svc.log.close()
        return svc

    svc = asyncio.run(main())
    fixed = tmp_path / "flight-old.recovered.mcap"
    assert svc.recovered == [fixed] and is_complete(fixed) and is_complete(new)
    imu = records(fixed, "/in/imu")
    assert 1000 < len(imu) < 3000 and [m.header.seq for m in imu] == list(range(len(imu)))
    (ev,) = records(new, "/service/event")
    assert ev.kind == "log_recovered" and str(old) in ev.detail and f"{len(imu)} messages" \
        in ev.detail
    # started once more: nothing left to recover, the torn original left as it was
    assert asyncio.run(main()).recovered == [] and old.read_bytes() == data[: len(data) // 2]
