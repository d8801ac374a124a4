"""`MheWorker`: the MHE beside the tick (architecture §1), in its own thread.

The tick hands over the samples since its last request (`submit`, never blocks); the worker pushes
them, solves, and posts the solution with the request's time. Requests that arrive while a solve
runs are merged (their samples all reach the estimator; one solve answers them), so a slow solve
costs latency, never data. A solve longer than `cfg.deadline_s` is posted with status 'late'; a
failed one with ok False. `latest(now_ns)` gives the last good solution while it is younger than
`cfg.max_age_s` (by its stamp), else None: the consumer falls back.

From asyncio: pass `on_result=lambda r: loop.call_soon_threadsafe(queue.put_nowait, r)`.
In sim and replay do not use the thread: call `ContactMhe.push/solve` synchronously and release
the solution after a fixed configured latency, so runs are reproducible.
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from companion.estimation.mhe.config import MheConfig
from companion.estimation.mhe.estimator import ContactMhe, MheSolution, Vec3


@dataclass(frozen=True, slots=True)
class MheSample:
    """One node for `ContactMhe.push` (same units and meaning)."""

    t_ns: int
    p_w: Vec3
    q_wb: tuple[float, float, float, float]
    thrust_n: float
    arm_force_w: Vec3 | None = None
    v_w: Vec3 | None = None


@dataclass(frozen=True, slots=True)
class MheResult:
    request_ns: int  # the (newest merged) request's time, as given to submit
    solution: MheSolution
    merged: int  # requests this solve answered (> 1: the worker fell behind)


class MheWorker:
    def __init__(self, cfg: MheConfig, mass_kg: float, g: float = 9.80665,
                 on_result: Callable[[MheResult], None] | None = None):
        self.cfg = cfg
        # the form is built here, not on the tick; private: this thread alone calls it
        self.mhe = ContactMhe(cfg, mass_kg, g, private_form=True)
        self.on_result = on_result
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._pending: list[MheSample] = []
        self._req_ns: int | None = None
        self._merged = 0
        self._mass: float | None = None
        self._reset = False
        self._stop = False
        self._last: MheResult | None = None
        self._good: MheSolution | None = None
        self.solves = 0
        self.late = 0
        self.failed = 0
        self._thread = threading.Thread(target=self._run, name="mhe-worker", daemon=True)

    def start(self) -> MheWorker:
        self._thread.start()
        return self

    def stop(self, timeout: float = 1.0) -> None:
        with self._lock:
            self._stop = True
            self._wake.notify()
        if self._thread.is_alive():
            self._thread.join(timeout)

    def submit(self, request_ns: int, samples: Sequence[MheSample]) -> None:
        """Queue the samples since the last request and ask for a solve (non-blocking)."""
        with self._lock:
            self._pending.extend(samples)
            self._req_ns = request_ns
            self._merged += 1
            self._wake.notify()

    def set_mass(self, mass_kg: float) -> None:
        with self._lock:
            self._mass = mass_kg

    def reset(self) -> None:
        with self._lock:
            self._reset = True
            self._pending.clear()

    def result(self) -> MheResult | None:
        """The newest posted result (good or not)."""
        with self._lock:
            return self._last

    def latest(self, now_ns: int) -> MheSolution | None:
        """The last good solution, or None once it is older than cfg.max_age_s."""
        with self._lock:
            good = self._good
        if good is None or (now_ns - good.stamp_ns) * 1e-9 > self.cfg.max_age_s:
            return None
        return good

    def _run(self) -> None:
        while True:
            with self._lock:
                while not self._stop and self._req_ns is None:
                    self._wake.wait()
                if self._stop:
                    return
                samples, self._pending = self._pending, []
                req, merged = self._req_ns, self._merged
                self._req_ns, self._merged = None, 0
                reset, self._reset = self._reset, False
                mass, self._mass = self._mass, None
            if reset:
                self.mhe.reset()
            if mass is not None:
                self.mhe.set_mass(mass)
            for s in samples:
                self.mhe.push(s.t_ns, s.p_w, s.q_wb, s.thrust_n, s.arm_force_w, s.v_w)
            if self.mhe.buf.n == 0:
                continue
            sol = self.mhe.solve()
            self.solves += 1
            if sol.solve_ms > self.cfg.deadline_s * 1e3:
                self.late += 1
                sol = dataclasses.replace(sol, status="late")
            if not sol.ok:
                self.failed += 1
            res = MheResult(request_ns=req, solution=sol, merged=merged)
            with self._lock:
                self._last = res
                if sol.ok and sol.status in ("ok", "late"):  # late: right, aging from now
                    self._good = sol
            if self.on_result is not None:
                self.on_result(res)
