"""When the live service ticks: on the arrival of a fresh mocap pose, or on a drift-free timer.

Trigger "mocap" (the default). The pose of the EKF's body is the input whose age the
controllers feel: PX4's attitude loop and the IMU run on their own, but the position loop only
learns where the vehicle is from the mocap. Ticking when a pose arrives sends its setpoint
within the tick's compute time, instead of after a wait for the next timer slot (0 to one
period, since a 240 Hz stream drifts through a 250 Hz grid). This is data-driven scheduling as
mocap-based controllers commonly do it, bounded both ways:
- no two ticks closer than `min_interval`: a burst of poses after a stall (or a duplicate
  stream) makes one tick, at the earliest `last + min_interval`, and the controllers' dt has a
  floor (the fallback grid's ticks keep it too: a grid tick run late is not followed at once);
- no fresh pose within `max_interval` of the last tick (mocap lost, a dropped frame): the timer
  ticks, and keeps ticking on the drift-free `period` grid (next = due + period) until poses
  return, so the EKF coasts and the failsafes run at the nominal rate.
Trigger "timer": the fixed grid only (next = due + period), the former behaviour.

Either way a tick that starts more than one period after it was due is an overrun: counted,
and the grid restarts from now rather than catching up in a burst. The core copes with the
varying interval by design: every controller integrates with the `dt` between the tick times
it is handed, the EKF predicts on IMU stamps, the MHE and telemetry count ticks (at 240 Hz
they run 4 % slower in time than at 250 Hz), and a replay feeds the logged tick times.

Ticks run synchronously in the event loop's thread: from the mocap reader's datagram callback
(no loop round trip between the pose and its setpoint) or from a timer handle. Nothing here
awaits.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable

from companion.core.clock import Clock


class Ticker:
    def __init__(self, clock: Clock, tick: Callable[[int], None], *, period_ns: int,
                 trigger: str = "mocap", min_interval_ns: int = 2_000_000,
                 max_interval_ns: int = 6_000_000,
                 on_overrun: Callable[[int], None] | None = None):
        if trigger not in ("mocap", "timer"):
            raise ValueError(f"trigger must be 'mocap' or 'timer', not {trigger!r}")
        if not 0 < min_interval_ns < max_interval_ns:
            raise ValueError("need 0 < min_interval_ns < max_interval_ns")
        self.clock = clock
        self._tick = tick
        self._on_overrun = on_overrun  # called with how late (ns), after counting
        self.period_ns = period_ns
        self.trigger = trigger
        self.min_ns, self.max_ns = min_interval_ns, max_interval_ns
        self.last_ns: int | None = None
        self.overruns = 0
        self.ticks = 0
        self.by_pose = 0  # ticks triggered by a pose (the rest by the timer)
        self._due: int | None = None  # when the armed timer should tick
        self._handle: asyncio.TimerHandle | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._failed: asyncio.Future | None = None

    async def run(self) -> None:
        """Tick until cancelled; a tick that raises ends this with its exception."""
        self._loop = asyncio.get_running_loop()
        self._failed = self._loop.create_future()
        self._run(self.clock.now_ns(), self.clock.now_ns(), by_pose=False)
        try:
            await self._failed
        finally:
            if self._handle is not None:
                self._handle.cancel()
            self._loop = None

    def on_pose(self) -> None:
        """A fresh pose of the EKF's body is in the mailbox: tick now, or as soon as allowed."""
        if self.trigger != "mocap" or self._loop is None or self.last_ns is None:
            return  # not ticking (yet, or any more: the first tick failed)
        now = self.clock.now_ns()
        earliest = self.last_ns + self.min_ns
        if now >= earliest:
            # the fallback's deadline long passed (the loop stalled): an overrun as well
            due = self._due if self._due is not None and self._due < now else now
            self._run(now, due, by_pose=True)
        elif self._due is None or self._due > earliest:
            self._arm(earliest, by_pose=True)

    # ------------------------------------------------------------------ internals
    def _overran(self, late_ns: int) -> None:
        self.overruns += 1
        if self._on_overrun is not None:
            self._on_overrun(late_ns)

    def _arm(self, due: int, by_pose: bool = False) -> None:
        if self._handle is not None:
            self._handle.cancel()
        self._due = due
        delay = max(0.0, (due - self.clock.now_ns()) * 1e-9)
        self._handle = self._loop.call_later(delay, self._on_timer, due, by_pose)

    def _on_timer(self, due: int, by_pose: bool) -> None:
        self._handle = None
        self._run(self.clock.now_ns(), due, by_pose)

    def _run(self, now: int, due: int, by_pose: bool) -> None:
        if self._handle is not None:
            self._handle.cancel()
            self._handle = None
        period = self.period_ns
        late = now - due > period
        if late:  # a whole period late: count it, restart the grid from now
            self._overran(now - due)
        try:
            self._tick(now)
        except BaseException as e:  # noqa: BLE001 -- handed to run()'s awaiter, not lost
            if self._failed is not None and not self._failed.done():
                self._failed.set_exception(e)
            return
        self.ticks += 1
        self.by_pose += by_pose
        self.last_ns = now
        if self.trigger == "mocap" and by_pose:
            nxt = now + self.max_ns  # wait this long for the next pose
        else:
            nxt = (now if late else due) + period  # the drift-free grid
            after = self.clock.now_ns()
            if after > nxt + period:  # the tick itself overran
                self._overran(after - nxt)
                nxt = after + period
            if self.trigger == "mocap":  # the floor holds for the grid's ticks too (a tick
                nxt = max(nxt, now + self.min_ns)  # run late is not followed at once)
        self._arm(nxt)
