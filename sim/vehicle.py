"""6-DOF rigid body of the vehicle with four rotors, on plain floats (see sim/noise.py for why).

State: centre-of-mass position and velocity in world (z up), attitude q_wb, body rates, and the
four rotor speeds as fractions of their maximum. The mass is the chassis': the arm (sim/arm.py)
acts through its reaction wrench, its weight included. The body origin (where mocap and the
rotors are referenced) is the geometric centre; the centre of mass sits at `com_b` from it.

Rotor i: thrust T_i = T_max * s_i^2 along +z_b (T = k_T w^2), first-order lag on the speed s_i,
drag torque spin_i * kappa * T_i about z_b. PX4 linearises thrust (THR_MDL_FAC = 1), so the ESC is
asked for s = sqrt(u); the battery sag lowers the speed reachable at a given command.
Integration: semi-implicit Euler at the physics rate (1 kHz), which is ample next to the 30 ms
motor lag and the ~10 rad/s attitude dynamics, and four times cheaper than RK4.
"""

from __future__ import annotations

import math

from companion.dynamics.frames import qmul, qnormalize, qrotate, qrotate_inv
from sim.noise import Normals
from sim.profile import VehicleTruth
from sim.truth import Truth

# Quad-X in FLU body axes, PX4 motor numbering; spin +1 = reaction torque along +z_b.
_DIRS = ((1.0, -1.0, 1.0), (-1.0, 1.0, 1.0), (1.0, 1.0, -1.0), (-1.0, -1.0, -1.0))


class Vehicle:
    def __init__(self, truth: Truth, prof: VehicleTruth, normals: Normals,
                 p_w=(0.0, 0.0, 1.0), yaw: float = 0.0, carried_kg: float = 0.0):
        """`carried_kg`: mass hanging on the chassis through `ext_force_w` (the arm), only for
        the initial hover speed of the rotors."""
        self.m = truth.mass_kg
        self.ixx, self.iyy, self.izz = truth.inertia_kgm2
        self.cx, self.cy, self.cz = truth.com_b
        self.tmax = truth.rotor_max_thrust_n
        self.tau_m = truth.motor_tau_s
        self.drag = truth.rotor_drag_n_per_mps
        self.kappa = prof.yaw_moment_m
        self.g = prof.gravity_mps2
        self.sag_frac = prof.battery_sag_frac
        self.sag_time = prof.battery_sag_time_s
        half = prof.diagonal_m / 2.0 / math.sqrt(2.0)
        self.rotors = tuple((sx * half, sy * half, spin) for sx, sy, spin in _DIRS)
        self.dist_sigma = prof.dist_sigma_n
        self.dist_tau = prof.dist_tau_s
        self._n = normals
        self.dist_w = [0.0, 0.0, 0.0]
        # state (centre of mass)
        self.q = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        c = qrotate(self.q, truth.com_b)
        self.p = [p_w[0] + c[0], p_w[1] + c[1], p_w[2] + c[2]]
        self.v = [0.0, 0.0, 0.0]
        self.w = [0.0, 0.0, 0.0]
        hover = math.sqrt((self.m + carried_kg) * self.g / (4 * self.tmax))
        self.s = [hover] * 4
        self.u_cmd = [hover * hover] * 4
        # external wrench (arm reaction, contact), applied at the centre of mass
        self.ext_force_w = (0.0, 0.0, 0.0)
        self.ext_torque_b = (0.0, 0.0, 0.0)
        # outputs of the last step, for the sensors
        self.specific_force_b = (0.0, 0.0, self.g)
        self.a_w = (0.0, 0.0, 0.0)  # centre-of-mass acceleration, world, without gravity
        self.domega_b = (0.0, 0.0, 0.0)
        self._imu_acc = [0.0] * 7  # sums of specific force, rates, and the step count
        self.t_flight = 0.0

    # ---------------------------------------------------------------- what sensors see
    def body_origin_w(self) -> tuple[float, float, float]:
        c = qrotate(self.q, (self.cx, self.cy, self.cz))
        return (self.p[0] - c[0], self.p[1] - c[1], self.p[2] - c[2])

    def body_origin_velocity_w(self) -> tuple[float, float, float]:
        wx, wy, wz = self.w
        # v_origin = v_com + w x (origin - com), in world
        r = (-self.cx, -self.cy, -self.cz)
        wr = (wy * r[2] - wz * r[1], wz * r[0] - wx * r[2], wx * r[1] - wy * r[0])
        d = qrotate(self.q, wr)
        return (self.v[0] + d[0], self.v[1] + d[1], self.v[2] + d[2])

    def imu_average(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Mean specific force and body rate since the last call: what PX4 reports.

        PX4's IMU pipeline integrates the kHz sensor into delta velocity and delta angle and
        publishes their averages, so a 250 Hz vibration (here: servo goals stepped at the tick
        rate) is averaged out instead of aliasing to a bias, as a 250 Hz point sample would.
        """
        a = self._imu_acc
        n = a[6]
        if n == 0.0:
            return self.specific_force_b, (self.w[0], self.w[1], self.w[2])
        out = (a[0] / n, a[1] / n, a[2] / n), (a[3] / n, a[4] / n, a[5] / n)
        self._imu_acc = [0.0] * 7
        return out

    def thrust_n(self) -> float:
        return self.tmax * sum(s * s for s in self.s)

    # ---------------------------------------------------------------- dynamics
    def step(self, dt: float, u: list[float]) -> None:
        """Advance by dt with normalised motor commands u (PX4 actuator outputs in [0, 1])."""
        self.t_flight += dt
        sag = 1.0 - self.sag_frac * min(1.0, self.t_flight / self.sag_time)
        k = 1.0 - math.exp(-dt / self.tau_m)
        s = self.s
        tmax = self.tmax
        thrust = [0.0] * 4
        for i in range(4):
            ui = u[i]
            ui = 0.0 if ui < 0.0 else (1.0 if ui > 1.0 else ui)
            s[i] += (math.sqrt(ui * sag) - s[i]) * k
            thrust[i] = tmax * s[i] * s[i]
        total = thrust[0] + thrust[1] + thrust[2] + thrust[3]

        # torques about the centre of mass, body axes
        cx, cy = self.cx, self.cy
        tx = ty = tz = 0.0
        for (rx, ry, spin), ti in zip(self.rotors, thrust, strict=True):
            tx += (ry - cy) * ti
            ty -= (rx - cx) * ti
            tz += spin * self.kappa * ti
        # thrust acts above/below the CoM too: lever of the cz offset is along z, no torque
        etx, ety, etz = self.ext_torque_b
        tx += etx
        ty += ety
        tz += etz

        q = self.q
        vx, vy, vz = self.v
        vb = qrotate_inv(q, (vx, vy, vz))
        fb = (-self.drag * vb[0], -self.drag * vb[1], total)  # rotor drag: horizontal in body
        fw = qrotate(q, fb)

        # Ornstein-Uhlenbeck disturbance, exact discretisation
        a = math.exp(-dt / self.dist_tau)
        b = self.dist_sigma * math.sqrt(1.0 - a * a)
        n = self._n
        d = self.dist_w
        d[0] = a * d[0] + b * n()
        d[1] = a * d[1] + b * n()
        d[2] = a * d[2] + b * n()

        efx, efy, efz = self.ext_force_w
        m = self.m
        ax = (fw[0] + d[0] + efx) / m
        ay = (fw[1] + d[1] + efy) / m
        az = (fw[2] + d[2] + efz) / m - self.g
        # what an accelerometer at the CoM reads: all non-gravitational force / m, body axes
        sf = qrotate_inv(q, (ax, ay, az + self.g))
        self.specific_force_b = sf
        self.a_w = (ax, ay, az)
        acc = self._imu_acc  # PX4 integrates its IMU between samples: see imu_average()
        acc[0] += sf[0]
        acc[1] += sf[1]
        acc[2] += sf[2]
        acc[3] += self.w[0]
        acc[4] += self.w[1]
        acc[5] += self.w[2]
        acc[6] += 1.0

        self.v[0] = vx + ax * dt
        self.v[1] = vy + ay * dt
        self.v[2] = vz + az * dt
        self.p[0] += self.v[0] * dt
        self.p[1] += self.v[1] * dt
        self.p[2] += self.v[2] * dt

        wx, wy, wz = self.w
        ixx, iyy, izz = self.ixx, self.iyy, self.izz
        # Euler: I dw = tau - w x I w
        dwx = (tx - (wy * izz * wz - wz * iyy * wy)) / ixx
        dwy = (ty - (wz * ixx * wx - wx * izz * wz)) / iyy
        dwz = (tz - (wx * iyy * wy - wy * ixx * wx)) / izz
        self.domega_b = (dwx, dwy, dwz)
        wx += dwx * dt
        wy += dwy * dt
        wz += dwz * dt
        self.w[0], self.w[1], self.w[2] = wx, wy, wz
        h = 0.5 * dt
        self.q = qnormalize(qmul(q, (1.0, wx * h, wy * h, wz * h)))
