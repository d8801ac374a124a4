"""What stands between the core and bad data, both ways: the diagnostics the core logs, the
entrance gate (`companion.core.inputs.problem`) counted per source, and the exit guard that
keeps a non-finite or out-of-range command from ever reaching PX4 or the servos.

Pure and deterministic (time only from the tick), so a replay logs the same diagnostics.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from companion.core.inputs import finite, plausible, problem
from companion.msgs import AttitudeSetpoint, Diagnostic, Header, InputMsg, JointGoals

REPEAT_NS = 1_000_000_000  # a fault that persists is logged again at most once a second


class Diagnostics:
    """Counts per (kind, source); a `Diagnostic` for the first of each, then at most one a
    second while it repeats (its `count` carries how many there were): a NaN-spewing IMU at
    250 Hz must not flood the log."""

    def __init__(self) -> None:
        self.counts: dict[tuple[str, str], int] = {}
        self._last_ns: dict[tuple[str, str], int] = {}
        self._pending: list[Diagnostic] = []
        self._seq = 0

    def note(self, t_ns: int, kind: str, source: str, detail: str,
             always: bool = False) -> None:
        key = (kind, source)
        n = self.counts.get(key, 0) + 1
        self.counts[key] = n
        last = self._last_ns.get(key)
        if always or last is None or t_ns - last >= REPEAT_NS:
            self._last_ns[key] = t_ns
            self._seq += 1
            self._pending.append(Diagnostic(
                header=Header(stamp_ns=t_ns, recv_ns=t_ns, seq=self._seq, source="core"),
                kind=kind, source=source, detail=detail, count=n))

    def take(self) -> tuple[Diagnostic, ...]:
        out = tuple(self._pending)
        self._pending.clear()
        return out

    def per_source(self, kind: str) -> dict[str, int]:
        return {s: n for (k, s), n in self.counts.items() if k == kind}


def admit(t_ns: int, inputs: Sequence[InputMsg], diags: Diagnostics) -> list[InputMsg]:
    """The inputs the core may use; the others counted per source and logged."""
    ok = []
    for m in inputs:
        why = None if plausible(m) else problem(m)
        if why is None:
            ok.append(m)
        else:
            diags.note(t_ns, "input_rejected", m.header.source,
                       f"{type(m).__name__} seq {m.header.seq}: {why}")
    return ok


def setpoint_ok(sp: AttitudeSetpoint) -> bool:
    q = sp.q_wb
    n = math.nan
    if len(q) == 4 and finite(q):
        w, x, y, z = q
        n = math.sqrt(w * w + x * x + y * y + z * z)
    return abs(n - 1.0) < 0.01 and math.isfinite(sp.thrust) and 0.0 <= sp.thrust <= 1.0 \
        and math.isfinite(sp.thrust_n)


def joint_goals_ok(jg: JointGoals) -> bool:
    return finite(jg.q) and finite(jg.qd) and (jg.gripper is None or math.isfinite(jg.gripper))
