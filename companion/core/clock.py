"""The clock port: the only way anything learns the time. The core is handed t_ns instead."""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    def now_ns(self) -> int: ...


class MonotonicClock:
    """Live: CLOCK_MONOTONIC, never jumps with NTP."""

    def now_ns(self) -> int:
        return time.monotonic_ns()


class ManualClock:
    """Simulation and replay: time moves only when the driver says so."""

    def __init__(self, t_ns: int = 0):
        self.t_ns = t_ns

    def now_ns(self) -> int:
        return self.t_ns

    def set(self, t_ns: int) -> None:
        if t_ns < self.t_ns:
            raise ValueError(f"time went backwards: {t_ns} < {self.t_ns}")
        self.t_ns = t_ns
