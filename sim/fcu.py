"""An emulation of PX4's multicopter attitude and rate loops and mixer, as the companion meets
them: it takes an attitude quaternion + normalised collective thrust (SET_ATTITUDE_TARGET, type
mask 7) and drives the four motors.

Modelled after PX4's `AttitudeControl::update` (reduced attitude first, yaw blended in with
MC_YAW_WEIGHT, P on the quaternion error, rate limits), `RateControl::update` (P on the error,
I with the large-error reduction and clamp, D on the filtered angular acceleration), the 40 Hz
2nd-order gyro filter and the 20 Hz D-term filter, and a mixer that keeps roll/pitch authority
over yaw and thrust when it saturates. Frames are FLU/ENU here (the companion's); the real PX4
works in FRD/NED, which changes no algebra. The offboard-loss failsafe (COM_OF_LOSS_T) levels the
vehicle and descends.
"""

from __future__ import annotations

import math

import numpy as np

from companion.dynamics.frames import Quat
from sim import kernels as K
from sim.profile import FcuProfile

# Quad-X mixer rows (roll, pitch, yaw) per motor: the same geometry as sim/vehicle.py, each
# torque command in [-1, 1] moves a motor by at most 0.5 (PX4's normalised allocation).
_MIX = ((-0.5, -0.5, 0.5), (0.5, 0.5, 0.5), (0.5, -0.5, -0.5), (-0.5, 0.5, -0.5))
# PX4's large-error reduction of the rate integrator: full rate below, none beyond 400 deg/s
# (sim/kernels.py's _I_ERR_SCALE)


class Biquad:
    """2nd-order Butterworth low-pass (PX4's LowPassFilter2p)."""

    __slots__ = ("b0", "b1", "b2", "a1", "a2", "d1", "d2")

    def __init__(self, fs: float, fc: float):
        k = math.tan(math.pi * fc / fs)
        q = math.sqrt(2.0)
        c = 1.0 + q * k + k * k
        self.b0 = k * k / c
        self.b1 = 2.0 * self.b0
        self.b2 = self.b0
        self.a1 = 2.0 * (k * k - 1.0) / c
        self.a2 = (1.0 - q * k + k * k) / c
        self.d1 = self.d2 = 0.0

    def apply(self, x: float) -> float:
        d0 = x - self.a1 * self.d1 - self.a2 * self.d2
        y = self.b0 * d0 + self.b1 * self.d1 + self.b2 * self.d2
        self.d2 = self.d1
        self.d1 = d0
        return y


class Fcu:
    """The state in one float64 array (`_f`, layout in sim/kernels.py), the gains and filter
    coefficients in another (`_c`); the update is `sim.kernels.fcu_update` (compiled)."""

    def __init__(self, prof: FcuProfile, hover_thrust: float):
        self.p = prof
        self.dt = 1.0 / prof.loop_hz
        self.att_p = prof.att_p
        self.rate_p, self.rate_i, self.rate_d = prof.rate_p, prof.rate_i, prof.rate_d
        self.rate_max = tuple(math.radians(r) for r in prof.rate_max_dps)
        lpf = Biquad(prof.loop_hz, prof.gyro_cutoff_hz)  # the same on the three axes
        a = 2 * math.pi * prof.dgyro_cutoff_hz * self.dt
        self.dlpf_alpha = a / (1.0 + a)
        c = np.zeros(K.N_FCU_C)
        c[K.C_ATT_P:K.C_ATT_P + 3] = self.att_p
        c[K.C_RATE_P:K.C_RATE_P + 3] = self.rate_p
        c[K.C_RATE_I:K.C_RATE_I + 3] = self.rate_i
        c[K.C_RATE_D:K.C_RATE_D + 3] = self.rate_d
        c[K.C_RATE_MAX:K.C_RATE_MAX + 3] = self.rate_max
        c[K.C_LPF:K.C_LPF + 5] = (lpf.b0, lpf.b1, lpf.b2, lpf.a1, lpf.a2)
        c[K.C_DLPF], c[K.C_DT], c[K.C_YAW_W] = self.dlpf_alpha, self.dt, prof.yaw_weight
        c[K.C_INT_LIM], c[K.C_LOSS] = prof.rate_int_lim, prof.offboard_loss_s
        self._c = c
        self._f = f = np.zeros(K.N_FCU)
        # the vehicle starts hovering under PX4's own control, level; offboard takes over
        f[K.Q_SP] = 1.0
        f[K.THRUST_SP] = hover_thrust
        f[K.HOVER] = hover_thrust  # MPC_THR_HOVER, used by the failsafe descent
        f[K.U:K.U + 4] = hover_thrust
        self.u = f[K.U:K.U + 4]  # the motor commands, a view the update writes

    @property
    def q_sp(self) -> Quat:
        return tuple(self._f[K.Q_SP:K.Q_SP + 4].tolist())

    @property
    def thrust_sp(self) -> float:
        return float(self._f[K.THRUST_SP])

    @property
    def hover_thrust_param(self) -> float:
        return float(self._f[K.HOVER])

    @property
    def last_setpoint_s(self) -> float:
        return float(self._f[K.LAST_SP])

    @property
    def failsafe(self) -> bool:
        return bool(self._f[K.FAILSAFE])

    def set_setpoint(self, q_wb: Quat, thrust: float, t_s: float) -> None:
        f = self._f
        f[0], f[1], f[2], f[3] = q_wb  # Q_SP
        f[K.THRUST_SP] = thrust
        f[K.LAST_SP] = t_s
        f[K.FAILSAFE] = 0.0

    def update(self, t_s: float, q: Quat, gyro: tuple[float, float, float]) -> np.ndarray:
        """One rate-loop cycle: attitude estimate q (body->world) and raw gyro -> motor commands
        (`self.u`). The offboard-loss failsafe levels the setpoint at the current yaw and
        descends at 0.9 x hover thrust."""
        K.fcu_update(self._f, self._c, t_s, q[0], q[1], q[2], q[3], gyro[0], gyro[1], gyro[2])
        return self.u

    def update_plant(self, t_s: float, x: np.ndarray, q_err: Quat, sigma: float,
                     n0: float, n1: float, n2: float) -> None:
        """`update` for the engine's loop, from the vehicle's state array x: PX4's estimate
        q_wb * q_err (Px4Attitude.q_est) and the gyro w + sigma * n, computed in the kernel."""
        K.fcu_update_plant(self._f, self._c, t_s, x, q_err, sigma, n0, n1, n2)

    def _attitude(self, q: Quat, qd: Quat) -> tuple[float, float, float]:
        """PX4's AttitudeControl::update (the kernel `fcu_attitude`): the rate setpoint."""
        return K.fcu_attitude(self._c, *q, *qd)
