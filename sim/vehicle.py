"""6-DOF rigid body of the vehicle with four rotors; its step compiled (sim/kernels.py).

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
from operator import itemgetter

import numpy as np

from companion.dynamics.frames import qrotate, qrotate_inv
from sim import kernels as K
from sim.noise import Normals
from sim.profile import VehicleTruth
from sim.truth import Truth

DIST_STEP_S = 0.01
_DIST_DUE = DIST_STEP_S - 1e-12  # a draw when the time since the last reaches this
_vehicle_step, _imu_mean = K.vehicle_step, K.imu_mean

# Quad-X in FLU body axes, PX4 motor numbering; spin +1 = reaction torque along +z_b.
_DIRS = ((1.0, -1.0, 1.0), (-1.0, 1.0, 1.0), (1.0, 1.0, -1.0), (-1.0, -1.0, -1.0))
assert tuple(d[2] for d in _DIRS) == (1.0, 1.0, -1.0, -1.0)  # Vehicle.step's yaw torque


def _setter(i: int, n: int):
    """A property's setter of _x[i:i + n], element by element (a numpy slice assignment from a
    tuple costs a microsecond), that drops Vehicle's cache of the floats."""
    if n == 3:
        def fset(self, val):
            x = self._x
            x[i], x[i + 1], x[i + 2] = val
            self._xs = None
    else:
        def fset(self, val):
            self._x[i:i + n] = val
            self._xs = None
    return fset


class Vehicle:
    def __init__(self, truth: Truth, prof: VehicleTruth, normals: Normals,
                 p_w=(0.0, 0.0, 1.0), yaw: float = 0.0, carried_kg: float = 0.0):
        """`carried_kg`: mass hanging on the chassis through `ext_force_w` (the arm), only for
        the initial hover speed of the rotors."""
        self.m = truth.mass_kg
        self.ixx, self.iyy, self.izz = truth.inertia_kgm2
        self.cx, self.cy, self.cz = truth.com_b
        self._com = (self.cx, self.cy, self.cz)
        self._com_neg = (-self.cx, -self.cy, -self.cz)  # the origin from the CoM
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
        # the step's constants, in the order sim.kernels.vehicle_step reads them
        self._k = (self.sag_frac, self.sag_time, self.tau_m, self.tmax, self.kappa, self.drag,
                   self.m, self.g, self.ixx, self.iyy, self.izz, *self._levers[0],
                   *self._levers[1])
        self.dist_sigma = prof.dist_sigma_n
        self.dist_tau = prof.dist_tau_s
        self._n = normals
        self._dist_t = 0.0
        self._dt = -1.0
        self._k_motor = 0.0
        # the state and the step's outputs in one array, stepped in place by sim/kernels.py
        self._x = np.zeros(K.N_STATE)
        self._xs: list[float] | None = None  # _x[:N_READ] as floats, while unchanged
        self._karr = np.array(self._k)
        # state (centre of mass)
        self.q = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        c = qrotate(self.q, truth.com_b)
        self.p = (p_w[0] + c[0], p_w[1] + c[1], p_w[2] + c[2])
        hover = math.sqrt((self.m + carried_kg) * self.g / (4 * self.tmax))
        self.s = (hover,) * 4
        self.u_cmd = [hover * hover] * 4
        # outputs of the last step, for the sensors
        self._x[K.SF + 2] = self.g  # specific force (0, 0, g)

    # ---------------------------------------------------------------- state, in the array
    # The kinematics as Python floats, converted once after a step on the first read (a read of
    # veh.q costs a tuple, not a numpy slice); every write to `_x` from Python drops the cache.
    def _cached(i: int, n: int = 3):  # noqa: N805 -- a property factory, run in the class body
        get = itemgetter(*range(i, i + n))

        def fget(self):
            c = self._xs
            if c is None:
                c = self._xs = self._x[:K.N_READ].tolist()
            return get(c)

        return property(fget, _setter(i, n))

    def _direct(i: int, n: int = 3):  # noqa: N805
        j = i + n
        return property(lambda self: tuple(self._x[i:j].tolist()), _setter(i, n))

    p = _cached(K.P)  # centre of mass, world
    v = _cached(K.V)
    w = _cached(K.W)  # body rate, body axes
    q = _cached(K.Q, 4)  # q_wb
    specific_force_b = _cached(K.SF)  # what an accelerometer at the CoM reads
    a_w = _cached(K.AW)  # centre-of-mass acceleration, world, without gravity
    domega_b = _cached(K.DW)
    s = _direct(K.S, 4)  # rotor speeds, fractions of their maximum
    dist_w = _direct(K.DIST)  # the disturbance force, world
    ext_force_w = _direct(K.EXT_F)  # external wrench (arm reaction, contact), at the CoM
    ext_torque_b = _direct(K.EXT_T)
    del _cached, _direct

    @property
    def t_flight(self) -> float:
        return float(self._x[K.T_FLIGHT])

    # ---------------------------------------------------------------- what sensors see
    def body_origin_w(self) -> tuple[float, float, float]:
        q, p = self.q, self.p
        c = qrotate(q, self._com)
        return (p[0] - c[0], p[1] - c[1], p[2] - c[2])

    def body_origin_velocity_w(self) -> tuple[float, float, float]:
        return self.origin_state()[1]

    def origin_state(self) -> tuple[tuple, tuple, tuple]:
        """(body_origin_w(), body_origin_velocity_w(), q) from one read of the state."""
        c = self._xs
        if c is None:
            c = self._xs = self._x[:K.N_READ].tolist()
        q = (c[K.Q], c[K.Q + 1], c[K.Q + 2], c[K.Q + 3])
        r = qrotate(q, self._com)
        o = (c[K.P] - r[0], c[K.P + 1] - r[1], c[K.P + 2] - r[2])
        wx, wy, wz = c[K.W], c[K.W + 1], c[K.W + 2]
        # v_origin = v_com + w x (origin - com), in world
        rx, ry, rz = self._com_neg
        d = qrotate(q, (wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx))
        return o, (c[K.V] + d[0], c[K.V + 1] + d[1], c[K.V + 2] + d[2]), q

    def hold_still(self) -> None:
        """On the stand (before arming, after disarming): no motion, the IMU reads gravity."""
        x = self._x
        x[K.V:K.V + 3] = 0.0
        x[K.W:K.W + 3] = 0.0
        x[K.AW:K.AW + 3] = 0.0
        x[K.DW:K.DW + 3] = 0.0
        x[K.IMU_ACC:K.IMU_ACC + 7] = 0.0
        self._xs = None
        self.specific_force_b = qrotate_inv(self.q, (0.0, 0.0, self.g))

    def imu_average(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Mean specific force and body rate since the last call: what PX4 reports.

        PX4's IMU pipeline integrates the kHz sensor into delta velocity and delta angle and
        publishes their averages, so a 250 Hz vibration (here: servo goals stepped at the tick
        rate) is averaged out instead of aliasing to a bias, as a 250 Hz point sample would.
        """
        f0, f1, f2, w0, w1, w2, n = _imu_mean(self._x)  # (the sums are not in the cache)
        if n == 0.0:
            return self.specific_force_b, self.w
        return (f0, f1, f2), (w0, w1, w2)

    def thrust_n(self) -> float:
        return self.tmax * sum(s * s for s in self.s)

    def _disturbance(self, h: float) -> None:
        """Ornstein-Uhlenbeck force per axis, exact discretisation over h, drawn every 10 ms: a
        1 s correlation time needs no finer steps, and it saves two thirds of the step's draws."""
        a = math.exp(-h / self.dist_tau)
        b = self.dist_sigma * math.sqrt(1.0 - a * a)
        n0, n1, n2 = self._n.take(3)
        d0, d1, d2 = self.dist_w
        self.dist_w = (a * d0 + b * n0, a * d1 + b * n1, a * d2 + b * n2)

    # ---------------------------------------------------------------- dynamics
    def step(self, dt: float, u) -> None:
        """Advance by dt with normalised motor commands u (PX4 actuator outputs in [0, 1]; a
        float64 array, as `Fcu.u` is, or any sequence of four).

        The arithmetic is `sim.kernels.vehicle_step` (compiled); here only what draws noise:
        the disturbance, which the step reads after its drag term and nothing before."""
        if dt != self._dt:  # the physics step is fixed: the exponentials once
            self._dt = dt
            self._k_motor = 1.0 - math.exp(-dt / self.tau_m)
        h = self._dist_t + dt
        if h >= _DIST_DUE:
            self._dist_t = 0.0
            self._disturbance(h)
        else:
            self._dist_t = h
        if type(u) is not np.ndarray:
            u = np.asarray(u, dtype=float)
        _vehicle_step(self._x, self._karr, dt, u, self._k_motor)
        self._xs = None
