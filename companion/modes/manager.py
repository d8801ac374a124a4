"""Mode manager: which controller flies, and the failsafes, as a table stepped in time.

Pure: it is told the time and the facts (estimator health, mission state) and returns the mode
and, on every change, a `ModeEvent` with its reason. Issue-5 modes (approach, contact,
terrestrial, detach) plug into the same table.
"""

from __future__ import annotations

from companion.msgs import Header, ModeEvent

WAIT = "wait_estimator"  # no setpoints until the estimator has converged
AERIAL = "aerial"
FAILSAFE = "failsafe_descend"  # estimator lost: level attitude, descend on the thrust model
HOLD_AFTER_FAILSAFE_S = 1.0  # estimator must stay healthy this long to leave the failsafe


class ModeManager:
    def __init__(self) -> None:
        self.mode = WAIT
        self.since_ns = 0
        self._healthy_since: int | None = None
        self._seq = 0

    def update(self, t_ns: int, estimator_healthy: bool) -> ModeEvent | None:
        if estimator_healthy:
            if self._healthy_since is None:
                self._healthy_since = t_ns
        else:
            self._healthy_since = None
        if self.mode == WAIT and estimator_healthy:
            return self._go(t_ns, AERIAL, "estimator healthy")
        if self.mode == AERIAL and not estimator_healthy:
            return self._go(t_ns, FAILSAFE, "estimator unhealthy (mocap lost or diverged)")
        if (self.mode == FAILSAFE and self._healthy_since is not None
                and t_ns - self._healthy_since >= HOLD_AFTER_FAILSAFE_S * 1e9):
            return self._go(t_ns, AERIAL, "estimator healthy again for 1 s")
        return None

    def _go(self, t_ns: int, mode: str, reason: str) -> ModeEvent:
        self._seq += 1
        ev = ModeEvent(header=Header(stamp_ns=t_ns, recv_ns=t_ns, seq=self._seq, source="modes"),
                       previous=self.mode, mode=mode, reason=reason)
        self.mode = mode
        self.since_ns = t_ns
        return ev
