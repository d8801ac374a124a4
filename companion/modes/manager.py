"""Mode manager: which controller flies, and the failsafes, as a table stepped in time.

Pure: it is told the time and the facts (estimator health, what PX4 reports, whether the wheels
are on the surface, whether the terrestrial controller is out of thrust) and what the mission
asks, and returns the mode and, on every change, a `ModeEvent` with its reason.

    WAIT_ESTIMATOR --healthy--> READY --offboard and armed (or not required)--> AERIAL
    AERIAL --estimator unhealthy--> FAILSAFE --healthy for 1 s--> AERIAL (READY if PX4 is
                                                    no longer in offboard)
    AERIAL --PX4 left offboard--> READY (the pilot or PX4 took over: hold, stream, wait)
    AERIAL --"attach"--> APPROACH --contact confirmed--> CONTACT --settled--> TERRESTRIAL
    APPROACH --"attach_failed" (no contact in time)--> FAILSAFE_HOLD
    CONTACT, TERRESTRIAL --"detach"--> DETACH --"detached"--> AERIAL
    CONTACT, TERRESTRIAL --contact lost (wall ended, pushed off)--> FAILSAFE_HOLD
    TERRESTRIAL --thrust margin exhausted--> FAILSAFE_HOLD
    CONTACT, TERRESTRIAL --estimator unhealthy--> FAILSAFE_ATTACHED --healthy 1 s--> FAILSAFE_HOLD
    APPROACH, DETACH --estimator unhealthy--> FAILSAFE
    any --"land" requested--> LANDING (final: PX4 flies the descent)
    flying or on a surface --"hold" requested (the ground)--> FAILSAFE_HOLD
    FAILSAFE_HOLD --a ground mission taken ("mission")--> AERIAL
    FAILSAFE_HOLD --a ground resume taken ("resume", modes/pause.py)--> AERIAL

A ground mission (`MissionCommand`) is taken only where starting one is safe (`refuses_mission`):
READY before the flight (it replaces the configured mission), AERIAL (free flight), and
FAILSAFE_HOLD (the operator resumes after a hold); never on or at a surface (detach first),
while the estimator is lost, or while landing.

FAILSAFE_HOLD is the safe state off a surface: the aerial controller holds a point clear of it,
the mission is paused, and a ground mission, a ground resume (the paused mission continued where
it stopped, `pause.py`), a land request (the live service's, after `live.hold_wait_s` without
either) or PX4's pilot ends it. FAILSAFE_ATTACHED
keeps pressing on the surface without rolling (the wheels' friction holds it where the estimate
cannot) until the estimator is back.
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
APPROACH = "approach"  # flying slowly along the surface normal onto it
CONTACT = "contact"  # wheels on: pressing, settling into the terrestrial attitude
TERRESTRIAL = "terrestrial"  # rolling on the surface (paper IV-B)
DETACH = "detach"  # backing off the surface along its normal
FAILSAFE_HOLD = "failsafe_hold"  # off the surface, holding clear of it; mission abandoned
FAILSAFE_ATTACHED = "failsafe_attached"  # estimator lost on the surface: press and hold still
ON_SURFACE = (CONTACT, TERRESTRIAL, FAILSAFE_ATTACHED)
FLYING = (AERIAL, APPROACH, DETACH, FAILSAFE_HOLD)  # the aerial controller flies these
HOLD_AFTER_FAILSAFE_S = 1.0  # estimator must stay healthy this long to leave the failsafe


def refuses_mission(mode: str, started: bool) -> str | None:
    """Why a ground mission may not start in `mode` now (None: it may). `started`: the mission
    clock runs (the vehicle has flown)."""
    if mode == READY and not started:
        return None
    if mode in (AERIAL, FAILSAFE_HOLD):
        return None
    if mode == READY:
        return "PX4 is not flying the companion's setpoints (out of offboard): not now"
    if mode in ON_SURFACE or mode in (APPROACH, DETACH):
        return f"in {mode}, on or at a surface: detach (or hold) first"
    if mode == LANDING:
        return "the vehicle is landing"
    return f"in {mode} (no healthy estimate): not now"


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
        m = self.mode
        if request == "land" and m != LANDING:
            return self._go(t_ns, LANDING, reason or "landing requested")
        if request == "hold" and (m in FLYING or m in ON_SURFACE) and m != FAILSAFE_HOLD:
            return self._go(t_ns, FAILSAFE_HOLD, reason or "hold requested: holding in the "
                            "air clear of any surface, mission abandoned")
        if request == "attach" and m == AERIAL:
            return self._go(t_ns, APPROACH, reason or "attach: approaching the surface")
        if request == "attach_failed" and m == APPROACH:
            return self._go(t_ns, FAILSAFE_HOLD, reason or "no contact where the surface "
                            "should be: holding clear of it")
        if request == "detach" and m in (CONTACT, TERRESTRIAL):
            return self._go(t_ns, DETACH, reason or "detach: backing off the surface")
        if request == "mission" and m == FAILSAFE_HOLD:
            return self._go(t_ns, AERIAL, reason or "ground mission accepted: flying it")
        if request == "resume" and m == FAILSAFE_HOLD:  # checked first: modes/pause.py
            return self._go(t_ns, AERIAL, reason or "resumed: the mission from where it stopped")
        if request == "detached" and m == DETACH:
            return self._go(t_ns, AERIAL, reason or "clear of the surface")
        return None

    def update(self, t_ns: int, estimator_healthy: bool, fcu: FcuStatus | None = None,
               in_contact: bool = False, thrust_exhausted: bool = False,
               settle_s: float = 0.5) -> ModeEvent | None:
        if estimator_healthy:
            if self._healthy_since is None:
                self._healthy_since = t_ns
        else:
            self._healthy_since = None
        in_control = not self.require_offboard or (
            fcu is not None and fcu.link_ok and fcu.offboard and fcu.armed)
        m = self.mode
        if m in (LANDING, FAILSAFE_HOLD):
            return None
        if m in ON_SURFACE or m == APPROACH:
            return self._on_surface(t_ns, m, estimator_healthy, in_contact, thrust_exhausted,
                                    settle_s)
        if m == DETACH and not estimator_healthy:
            return self._go(t_ns, FAILSAFE, "estimator unhealthy while detaching")
        if m == WAIT and estimator_healthy:
            return self._go(t_ns, READY, "estimator healthy")
        if m == READY and estimator_healthy and in_control:
            return self._go(t_ns, AERIAL, "PX4 in offboard" if self.require_offboard
                            else "estimator healthy, flying the mission")
        if m == READY and not estimator_healthy:
            return self._go(t_ns, WAIT, "estimator unhealthy before flight")
        if m == AERIAL and not estimator_healthy:
            return self._go(t_ns, FAILSAFE, "estimator unhealthy (mocap or IMU lost, or diverged)")
        if m == AERIAL and not in_control:
            return self._go(t_ns, READY, "PX4 left offboard or the link dropped: holding")
        if (m == FAILSAFE and self._healthy_since is not None
                and t_ns - self._healthy_since >= HOLD_AFTER_FAILSAFE_S * 1e9):
            if not in_control:  # PX4 left offboard meanwhile (its link dropped): hold, not
                # one tick of AERIAL before the check below sends it to READY
                return self._go(t_ns, READY, "estimator healthy again for 1 s; PX4 not in "
                                "offboard: holding")
            return self._go(t_ns, AERIAL, "estimator healthy again for 1 s")
        return None

    def _on_surface(self, t_ns: int, m: str, healthy: bool, in_contact: bool,
                    exhausted: bool, settle_s: float) -> ModeEvent | None:
        if m == APPROACH:
            if not healthy:
                return self._go(t_ns, FAILSAFE, "estimator unhealthy while approaching")
            if in_contact:
                return self._go(t_ns, CONTACT, "contact: rims on the surface and its push "
                                "confirmed by the force balance")
            return None
        if not in_contact:
            return self._go(t_ns, FAILSAFE_HOLD, "contact lost unexpectedly (surface ended "
                            "or pushed off): holding clear of it")
        if m == FAILSAFE_ATTACHED:
            if (self._healthy_since is not None
                    and t_ns - self._healthy_since >= HOLD_AFTER_FAILSAFE_S * 1e9):
                return self._go(t_ns, FAILSAFE_HOLD, "estimator healthy again for 1 s: leaving "
                                "the surface, mission abandoned")
            return None
        if not healthy:
            return self._go(t_ns, FAILSAFE_ATTACHED, "estimator unhealthy on the surface: "
                            "pressing and holding still")
        if m == TERRESTRIAL and exhausted:
            return self._go(t_ns, FAILSAFE_HOLD, "thrust margin exhausted on the surface (too "
                            "steep for the friction): leaving it")
        if m == CONTACT and t_ns - self.since_ns >= settle_s * 1e9:
            return self._go(t_ns, TERRESTRIAL, "settled on the surface: rolling")
        return None

    def _go(self, t_ns: int, mode: str, reason: str) -> ModeEvent:
        self._seq += 1
        ev = ModeEvent(header=Header(stamp_ns=t_ns, recv_ns=t_ns, seq=self._seq, source="modes"),
                       previous=self.mode, mode=mode, reason=reason)
        self.mode = mode
        self.since_ns = t_ns
        return ev
