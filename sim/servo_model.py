"""One hobby/bus servo as the profile describes it, on plain floats (1 kHz, four of them).

Motor side: the servo's internal position loop, first order toward the goal with time constant
tau, its rate clamped to the speed limit. The first-order step is the exact discretisation
(k = 1 - exp(-dt/tau)), so the response does not depend on the physics step.
Output side: the gear train's backlash is a play (dead band) of total width `backlash` between
motor and output: the output moves only while the motor pushes one side of the play, so after a
reversal the motor travels the full width before the output follows. The play is kinematic (no
load settles the output against one side), which is the worst case for a position reading.
Optionally (`accel_max_radps2` > 0) the motor's rate changes by at most that per second, the
torque limit of a real servo; 0 keeps the profile's pure first-order loop, whose rate jumps at
every goal step (so its qdd is one-step spikes, e.g. 6000 rad/s^2 for a saturating step at 1 kHz).
The output is clamped to the joint limits; q, qd, qdd are the output's, qd and qdd as finite
differences over the step, so the momentum the arm's wrench hands to the vehicle over a step is
exactly the change of the arm's momentum.
"""

from __future__ import annotations

import math


class ServoModel:
    __slots__ = ("tau_s", "speed_max", "half_play", "q_min", "q_max", "goal", "motor", "q",
                 "qd", "qdd", "accel_max", "vm", "_dt", "_k")

    def __init__(self, tau_s: float, speed_max_radps: float, backlash_rad: float,
                 q_min: float, q_max: float, q0: float = 0.0, accel_max_radps2: float = 0.0):
        if not q_min < q_max:
            raise ValueError(f"q_min {q_min} must be below q_max {q_max}")
        if tau_s <= 0.0 or speed_max_radps <= 0.0 or backlash_rad < 0.0 or accel_max_radps2 < 0:
            raise ValueError("tau_s, speed_max_radps must be > 0; backlash, accel_max >= 0")
        self.tau_s = tau_s
        self.speed_max = speed_max_radps
        self.half_play = 0.5 * backlash_rad
        self.q_min = q_min
        self.q_max = q_max
        q0 = min(max(q0, q_min), q_max)
        self.goal = q0
        self.motor = q0  # starts centred in the play
        self.q = q0
        self.qd = 0.0
        self.qdd = 0.0
        self.accel_max = accel_max_radps2
        self.vm = 0.0  # motor rate, rad/s
        self._dt = -1.0
        self._k = 0.0

    def set_goal(self, q_goal: float) -> None:
        """Goal position [rad], clamped to the joint limits as the servo's angle limits do."""
        lo, hi = self.q_min, self.q_max
        g = lo if lo > q_goal else q_goal  # min(max(q_goal, lo), hi), as the builtins take it
        self.goal = hi if hi < g else g

    def step(self, dt: float) -> bool:
        """Advance by dt; False (and nothing done) when the servo rests on its goal, where a
        step would change nothing: no travel, no rate, so the output stays in the play."""
        if self.motor == self.goal and self.vm == 0.0 and self.qd == 0.0 and self.qdd == 0.0:
            return False
        if dt != self._dt:  # the engine's step is fixed: exp() once
            self._dt = dt
            self._k = 1.0 - math.exp(-dt / self.tau_s)
        dm = (self.goal - self.motor) * self._k
        lim = self.speed_max * dt
        if dm > lim:
            dm = lim
        elif dm < -lim:
            dm = -lim
        if self.accel_max > 0.0:
            dv = self.accel_max * dt * dt  # max change of the step's travel
            prev = self.vm * dt
            if dm > prev + dv:
                dm = prev + dv
            elif dm < prev - dv:
                dm = prev - dv
        self.vm = dm / dt
        m = self.motor + dm
        self.motor = m
        y = self.q
        h = self.half_play
        if m - y > h:
            y = m - h
        elif y - m > h:
            y = m + h
        if y < self.q_min:
            y = self.q_min
        elif y > self.q_max:
            y = self.q_max
        qd = (y - self.q) / dt
        self.qdd = (qd - self.qd) / dt
        self.qd = qd
        self.q = y
        return True
