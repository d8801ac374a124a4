"""The live service's `Ticker` on a real event loop and clock: ticks follow fresh poses, never
closer than the minimum interval, a burst of poses is one tick, and the timer takes over when
poses stop. Structural properties of the tick times, not wall-clock timings."""

from __future__ import annotations

import asyncio

import pytest

from companion.core.clock import MonotonicClock
from companion.service.ticker import Ticker

MIN, MAX, PERIOD = 2_000_000, 6_000_000, 4_000_000


async def _run(scenario, trigger="mocap"):
    clock = MonotonicClock()
    ticks: list[int] = []
    tk = Ticker(clock, ticks.append, period_ns=PERIOD, trigger=trigger, min_interval_ns=MIN,
                max_interval_ns=MAX)
    task = asyncio.create_task(tk.run())
    await asyncio.sleep(0)
    marks = await scenario(tk, ticks)
    task.cancel()
    await asyncio.gather(task, return_exceptions=True)
    return tk, ticks, marks


def test_poses_trigger_ticks_and_the_timer_takes_over_when_they_stop():
    async def scenario(tk, ticks):
        for _ in range(40):  # a 240 Hz stream
            await asyncio.sleep(1 / 240)
            tk.on_pose()
        by_pose = tk.by_pose
        n = len(ticks)
        await asyncio.sleep(0.1)  # the stream stops: the grid ticks on
        return by_pose, n

    tk, ticks, (by_pose, n_streaming) = asyncio.run(_run(scenario))
    assert by_pose >= 30  # (a loaded host may merge a few poses into one tick)
    assert len(ticks) - n_streaming >= 5 and tk.by_pose == by_pose  # the fallback ticked
    gaps = [b - a for a, b in zip(ticks, ticks[1:], strict=False)]
    assert min(gaps) >= MIN  # never closer than the floor, by construction


def test_a_burst_of_poses_is_at_most_one_tick_now_and_one_at_the_floor():
    async def scenario(tk, ticks):
        await asyncio.sleep(0.01)
        n = len(ticks)
        for _ in range(5):  # five poses at once (a stalled reader catching up)
            tk.on_pose()
        first = len(ticks) - n
        await asyncio.sleep(0.003)  # past the floor: a deferred tick has run by now
        return first

    tk, ticks, first = asyncio.run(_run(scenario))
    # the first pose ticks at once if the floor allows it; the poses after that tick (or all
    # five, if the floor did not allow it) make one more tick, at last + min_interval
    assert first <= 1
    assert tk.by_pose == first + 1
    assert min(b - a for a, b in zip(ticks, ticks[1:], strict=False)) >= MIN


def test_timer_trigger_ignores_poses():
    async def scenario(tk, ticks):
        for _ in range(10):
            tk.on_pose()
            await asyncio.sleep(0.001)
        return None

    tk, ticks, _ = asyncio.run(_run(scenario, trigger="timer"))
    assert tk.by_pose == 0 and len(ticks) >= 2


def test_a_tick_that_raises_ends_the_ticker_with_its_error():
    async def main():
        def tick(t):
            raise RuntimeError("core bug")

        tk = Ticker(MonotonicClock(), tick, period_ns=PERIOD)
        with pytest.raises(RuntimeError, match="core bug"):
            await asyncio.wait_for(tk.run(), 2.0)

    asyncio.run(main())
