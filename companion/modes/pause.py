"""A hold is a pause: what the core keeps when it enters failsafe_hold, whether a ground `resume`
may continue the mission from there, and the clock ramp that restarts it (pure).

A resume continues the mission where the hold stopped it, by the mode the hold interrupted:

    aerial    the task's own clock set back by the hold, so its reference goes on from the
              point where it stopped, its time ramped from standstill (`Ramp`);
    approach  the attach task again, planned from the hold (the hold backed off the surface);
    detach    done (the hold point is clear of the surface): the next task.

Refused, with the reason: nothing paused (flying, not started, the mission flown to its end or
replaced by a ground mission); the cause of a failsafe still present (no healthy estimate:
mocap or IMU lost); the hold left a surface mid-task (rolling or drawing on it: a resume there
needs a new attach, which the operator sends as a mission); landing.
"""

from __future__ import annotations

from dataclasses import dataclass

from companion.modes import manager as modes

RESUME = "resume"


@dataclass(frozen=True, slots=True)
class Pause:
    tau_s: float  # the task's own time (mission time less its start) when the hold began
    previous: str  # the mode the hold interrupted
    task: int  # the mission's task index then
    mission_done: bool  # the mission had been flown to its end
    arm_goal: tuple[float, ...]  # where the arm was going (the hold sends it to its safe pose)
    surface: str = ""  # the surface it was on or at, if any


def refuses_resume(mode: str, pause: Pause | None, healthy: bool, started: bool) -> str | None:
    """Why a `resume` may not be taken in `mode` now (None: it may). `pause`: what the current
    hold interrupted (None outside a hold); `started`: the mission clock runs."""
    if mode == modes.LANDING:
        return "the vehicle is landing"
    if mode == modes.FAILSAFE:
        return ("the estimator failsafe is on (no healthy estimate: mocap or IMU lost): the "
                "mission resumes by itself once the estimate is healthy for "
                f"{modes.HOLD_AFTER_FAILSAFE_S:g} s")
    if mode == modes.FAILSAFE_ATTACHED:
        return "the estimator is not healthy on the surface (mocap or IMU lost): not now"
    if mode == modes.WAIT:
        return "nothing to resume: no healthy estimate yet, the mission has not started"
    if mode == modes.READY:
        if not started:
            return "nothing to resume: the mission has not started"
        return ("PX4 is not flying the companion's setpoints (out of offboard): the mission "
                "resumes by itself when PX4 is back in offboard")
    if mode != modes.FAILSAFE_HOLD:
        return f"nothing to resume: flying the mission (in {mode})"
    if not healthy:
        return ("the estimator is not healthy (mocap or IMU lost, or diverged): the hold's "
                "cause is still present")
    if pause is None:
        return "nothing to resume: the hold interrupted no mission"
    if pause.mission_done:
        return "nothing to resume: the mission was flown to its end before the hold"
    if pause.previous in modes.ON_SURFACE:
        return (f"the hold left the surface {pause.surface!r} mid-task (from {pause.previous}): "
                "resuming there needs a new attach; send a mission (attach, then the rest)")
    if pause.previous not in (modes.AERIAL, modes.APPROACH, modes.DETACH):
        return f"nothing to resume: the hold interrupted {pause.previous}"
    return None


class Ramp:
    """The resumed task's clock, from standstill to full rate: its time tau advances at
    s = e / T of mission time for e < T after the resume (tau = tau_p + e^2 / 2T), then at 1.
    The reference's velocity is scaled by s and its acceleration gets s^2 a + v / T: with
    T = |v(tau_p)| / a_max the speed builds up at the trajectory's own acceleration limit
    instead of stepping from the hold's 0 to the path's speed."""

    def __init__(self, t_m: float, tau_p: float, duration_s: float, task: int):
        self.t_r, self.tau_p, self.T, self.task = t_m, tau_p, duration_s, task

    def tau(self, t_m: float) -> tuple[float, float, bool]:
        """(task time, clock rate s, ramp over) at mission time t_m."""
        e = max(0.0, t_m - self.t_r)
        if e >= self.T:
            return self.tau_p + e - 0.5 * self.T, 1.0, True
        return self.tau_p + e * e / (2.0 * self.T), e / self.T, False

    def scale(self, p_v_a, s: float):
        """(p, v, a) of a path sampled at the ramp's tau, as moved at its rate s."""
        p, v, a = p_v_a
        k, T = s * s, self.T
        return (p, (v[0] * s, v[1] * s, v[2] * s),
                (a[0] * k + v[0] / T, a[1] * k + v[1] / T, a[2] * k + v[2] / T))
