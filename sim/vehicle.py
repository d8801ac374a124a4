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

from companion.dynamics.frames import qrotate, qrotate_inv
from sim.noise import Normals
from sim.profile import VehicleTruth
from sim.truth import Truth

DIST_STEP_S = 0.01

# Quad-X in FLU body axes, PX4 motor numbering; spin +1 = reaction torque along +z_b.
_DIRS = ((1.0, -1.0, 1.0), (-1.0, 1.0, 1.0), (1.0, 1.0, -1.0), (-1.0, -1.0, -1.0))
assert tuple(d[2] for d in _DIRS) == (1.0, 1.0, -1.0, -1.0)  # Vehicle.step's yaw torque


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
        # each rotor's lever about the centre of mass (y, x) and its spin, for the torques
        self._levers = (tuple(ry - self.cy for _, ry, _ in self.rotors),
                        tuple(rx - self.cx for rx, _, _ in self.rotors),
                        tuple(spin for _, _, spin in self.rotors))
        # the step's constants in one tuple: one attribute read per step instead of nineteen
        self._k = (self.sag_frac, self.sag_time, self.tau_m, self.tmax, self.kappa, self.drag,
                   self.m, self.g, self.ixx, self.iyy, self.izz, *self._levers[0],
                   *self._levers[1])
        self.dist_sigma = prof.dist_sigma_n
        self.dist_tau = prof.dist_tau_s
        self._n = normals
        self.dist_w = [0.0, 0.0, 0.0]
        self._dist_t = 0.0
        self._dt = -1.0
        self._k_motor = 0.0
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

    def hold_still(self) -> None:
        """On the stand (before arming, after disarming): no motion, the IMU reads gravity."""
        self.v = [0.0, 0.0, 0.0]
        self.w = [0.0, 0.0, 0.0]
        self.a_w = (0.0, 0.0, 0.0)
        self.domega_b = (0.0, 0.0, 0.0)
        self.specific_force_b = qrotate_inv(self.q, (0.0, 0.0, self.g))
        self._imu_acc = [0.0] * 7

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

    def _disturbance(self, h: float) -> None:
        """Ornstein-Uhlenbeck force per axis, exact discretisation over h, drawn every 10 ms: a
        1 s correlation time needs no finer steps, and it saves two thirds of the step's draws."""
        a = math.exp(-h / self.dist_tau)
        b = self.dist_sigma * math.sqrt(1.0 - a * a)
        n0, n1, n2 = self._n.take(3)
        d = self.dist_w
        d[0] = a * d[0] + b * n0
        d[1] = a * d[1] + b * n1
        d[2] = a * d[2] + b * n2

    # ---------------------------------------------------------------- dynamics
    def step(self, dt: float, u: list[float]) -> None:
        """Advance by dt with normalised motor commands u (PX4 actuator outputs in [0, 1]).

        Written out on local floats: this runs at 1 kHz and CPython charges for every call,
        attribute and tuple, so helpers are inlined (same operations, same order)."""
        self.t_flight += dt
        (sag_frac, sag_time, tau_m, tmax, kappa, drag, m, g, ixx, iyy, izz,
         ly0, ly1, ly2, ly3, lx0, lx1, lx2, lx3) = self._k
        x = self.t_flight / sag_time
        sag = 1.0 - sag_frac * (x if x < 1.0 else 1.0)  # min(1.0, x)
        if dt != self._dt:  # the physics step is fixed: the exponentials once
            self._dt = dt
            self._k_motor = 1.0 - math.exp(-dt / tau_m)
        k = self._k_motor
        # rotors: speed fraction through the first-order lag toward sqrt(u * sag), T = T_max s^2
        s = self.s
        s0, s1, s2, s3 = s
        u0, u1, u2, u3 = u
        sqrt = math.sqrt
        s0 += (sqrt((0.0 if u0 < 0.0 else (1.0 if u0 > 1.0 else u0)) * sag) - s0) * k
        s1 += (sqrt((0.0 if u1 < 0.0 else (1.0 if u1 > 1.0 else u1)) * sag) - s1) * k
        s2 += (sqrt((0.0 if u2 < 0.0 else (1.0 if u2 > 1.0 else u2)) * sag) - s2) * k
        s3 += (sqrt((0.0 if u3 < 0.0 else (1.0 if u3 > 1.0 else u3)) * sag) - s3) * k
        s[0], s[1], s[2], s[3] = s0, s1, s2, s3
        t0, t1, t2, t3 = tmax * (s0 * s0), tmax * (s1 * s1), tmax * (s2 * s2), tmax * (s3 * s3)
        total = t0 + t1 + t2 + t3

        # torques about the centre of mass, body axes (the rotors are in the z_b = 0 plane, so
        # a CoM offset along z_b adds no torque from the thrust)
        etx, ety, etz = self.ext_torque_b
        tx = ly0 * t0 + ly1 * t1 + ly2 * t2 + ly3 * t3 + etx
        ty = -(lx0 * t0 + lx1 * t1 + lx2 * t2 + lx3 * t3) + ety
        tz = kappa * (t0 + t1 - t2 - t3) + etz  # the spins (+1, +1, -1, -1) of _DIRS

        # rotation matrix once, for every frame change of the step
        qw, qx, qy, qz = self.q
        r00 = 1 - 2 * (qy * qy + qz * qz)
        r01 = 2 * (qx * qy - qw * qz)
        r02 = 2 * (qx * qz + qw * qy)
        r10 = 2 * (qx * qy + qw * qz)
        r11 = 1 - 2 * (qx * qx + qz * qz)
        r12 = 2 * (qy * qz - qw * qx)
        r20 = 2 * (qx * qz - qw * qy)
        r21 = 2 * (qy * qz + qw * qx)
        r22 = 1 - 2 * (qx * qx + qy * qy)
        v = self.v
        vx, vy, vz = v
        # rotor drag: horizontal in body, against the body-frame velocity
        fbx = -drag * (r00 * vx + r10 * vy + r20 * vz)
        fby = -drag * (r01 * vx + r11 * vy + r21 * vz)

        self._dist_t += dt
        if self._dist_t >= DIST_STEP_S - 1e-12:
            h, self._dist_t = self._dist_t, 0.0
            self._disturbance(h)
        d0, d1, d2 = self.dist_w
        efx, efy, efz = self.ext_force_w
        ax = (r00 * fbx + r01 * fby + r02 * total + d0 + efx) / m
        ay = (r10 * fbx + r11 * fby + r12 * total + d1 + efy) / m
        azg = (r20 * fbx + r21 * fby + r22 * total + d2 + efz) / m  # az + g
        az = azg - g
        # what an accelerometer at the CoM reads: all non-gravitational force / m, body axes
        sfx = r00 * ax + r10 * ay + r20 * azg
        sfy = r01 * ax + r11 * ay + r21 * azg
        sfz = r02 * ax + r12 * ay + r22 * azg
        self.specific_force_b = (sfx, sfy, sfz)
        self.a_w = (ax, ay, az)
        w = self.w
        wx, wy, wz = w
        acc = self._imu_acc  # PX4 integrates its IMU between samples: see imu_average()
        acc[0] += sfx
        acc[1] += sfy
        acc[2] += sfz
        acc[3] += wx
        acc[4] += wy
        acc[5] += wz
        acc[6] += 1.0

        vx = vx + ax * dt
        vy = vy + ay * dt
        vz = vz + az * dt
        v[0], v[1], v[2] = vx, vy, vz
        p = self.p
        p[0] += vx * dt
        p[1] += vy * dt
        p[2] += vz * dt

        # Euler: I dw = tau - w x I w
        dwx = (tx - (wy * izz * wz - wz * iyy * wy)) / ixx
        dwy = (ty - (wz * ixx * wx - wx * izz * wz)) / iyy
        dwz = (tz - (wx * iyy * wy - wy * ixx * wx)) / izz
        self.domega_b = (dwx, dwy, dwz)
        wx += dwx * dt
        wy += dwy * dt
        wz += dwz * dt
        w[0], w[1], w[2] = wx, wy, wz
        # q <- normalize(q * (1, w dt / 2)), the product written out
        h = 0.5 * dt
        bx, by, bz = wx * h, wy * h, wz * h
        nw = qw - qx * bx - qy * by - qz * bz
        nx = qw * bx + qx + qy * bz - qz * by
        ny = qw * by - qx * bz + qy + qz * bx
        nz = qw * bz + qx * by - qy * bx + qz
        r = sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        self.q = (nw / r, nx / r, ny / r, nz / r)
