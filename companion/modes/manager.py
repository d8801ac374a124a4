"""Mode manager: which controller flies, and the failsafes, as a table stepped in time.

Pure: it is told the time and the facts (estimator health, what PX4 reports) and returns the mode
and, on every change, a `ModeEvent` with its reason. Issue-5 modes (approach, contact,
terrestrial, detach) plug into the same table.

    WAIT_ESTIMATOR --healthy--> READY --offboard and armed (or not required)--> AERIAL
    AERIAL --estimator unhealthy--> FAILSAFE --healthy for 1 s--> AERIAL
    AERIAL --PX4 left offboard--> READY (the pilot or PX4 took over: hold, stream, wait)
    any --"land" requested--> LANDING (final: PX4 flies the descent)

READY streams hold-position setpoints, which PX4 needs before it accepts offboard; the mission
clock starts when AERIAL is first entered.
"""

from __future__ import annotations

from companion.msgs import FcuStatus, Header, ModeEvent

WAIT = "wait_estimator"  # no setpoints until the estimator has converged
READY = "ready"  # estimator healthy: hold-position setpoints streamed, waiting for offboard
AERIAL = "aerial"
FAILSAFE = "failsafe_descend"  # estimator lost: level attitude, descend on the thrust model
LANDING = "landing"  # PX4 lands on request; the companion sends no setpoints
HOLD_AFTER_FAILSAFE_S = 1.0  # estimator must stay healthy this long to leave the failsafe


class ModeManager:
    def __init__(self, require_offboard: bool = False) -> None:
        """`require_offboard`: AERIAL only while PX4 reports offboard and armed (live, HIL);
        the lockstep simulator's PX4 emulation is in offboard from the start."""
        self.require_offboard = require_offboard
        self.mode = WAIT
        self.since_ns = 0
        self._healthy_since: int | None = None
        self._seq = 0

    def request(self, t_ns: int, request: str, reason: str = "") -> ModeEvent | None:
        if request == "land" and self.mode != LANDING:
            return self._go(t_ns, LANDING, reason or "landing requested")
        return None

    def update(self, t_ns: int, estimator_healthy: bool,
               fcu: FcuStatus | None = None) -> ModeEvent | None:
        if estimator_healthy:
            if self._healthy_since is None:
                self._healthy_since = t_ns
        else:
            self._healthy_since = None
        in_control = not self.require_offboard or (
            fcu is not None and fcu.link_ok and fcu.offboard and fcu.armed)
        m = self.mode
        if m == LANDING:
            return None
        if m == WAIT and estimator_healthy:
            return self._go(t_ns, READY, "estimator healthy")
        if m == READY and estimator_healthy and in_control:
            return self._go(t_ns, AERIAL, "PX4 in offboard" if self.require_offboard
                            else "estimator healthy, flying the mission")
        if m == READY and not estimator_healthy:
            return self._go(t_ns, WAIT, "estimator unhealthy before flight")
        if m == AERIAL and not estimator_healthy:
            return self._go(t_ns, FAILSAFE, "estimator unhealthy (mocap lost or diverged)")
        if m == AERIAL and not in_control:
            return self._go(t_ns, READY, "PX4 left offboard or the link dropped: holding")
        if (m == FAILSAFE and self._healthy_since is not None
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
