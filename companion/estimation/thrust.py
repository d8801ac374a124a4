"""Thrust model: newtons <-> PX4's normalised thrust, with the scale learnt in flight.

PX4 linearises its thrust curve (THR_MDL_FAC), so the nominal map is T = s * u * T_max with s = 1.
The truth differs by a few per cent (rotor k_T, mass, battery sag), and that error is the largest
error source of this robot, so s is estimated online as PX4's `mc_hover_thrust_estimator` does:
a one-state Kalman filter on the specific force along z_b, which reads s * u * T_max / m for the
thrust that was commanded a motor time constant ago. The estimate absorbs the mass error as well:
the controller asks for m_nominal * a, and s makes it happen.
"""

from __future__ import annotations

import math

from companion.config.params import ThrustModelConfig, VehicleModel


class ThrustModel:
    def __init__(self, cfg: ThrustModelConfig, vehicle: VehicleModel, mass_kg: float,
                 motor_tau_s: float = 0.03):
        """`mass_kg`: all-up mass (chassis, arm, payload); `set_mass` when a payload changes."""
        self.cfg = cfg
        self.t_max = vehicle.max_thrust_n
        self.mass = mass_kg
        self.g = vehicle.gravity_mps2
        hover = cfg.hover_thrust_init or self.mass * self.g / self.t_max
        self.scale = self.mass * self.g / (hover * self.t_max)
        self.var = 0.05**2
        self.motor_tau_s = motor_tau_s
        self.u_lagged = hover  # the commanded thrust through the nominal motor lag
        self.accepted = 0
        self.rejected = 0
        # per-sample constants of `update` (it runs for every IMU sample in flight)
        self._q = cfg.process_noise**2
        self._r = cfg.accel_noise_mps2**2
        self._k_dt = -1.0
        self._k_lag = 0.0

    def set_mass(self, mass_kg: float) -> None:
        self.mass = mass_kg

    @property
    def hover_thrust(self) -> float:
        return self.mass * self.g / (self.scale * self.t_max)

    def to_normalized(self, thrust_n: float) -> float:
        u = thrust_n / (self.scale * self.t_max)
        return min(max(u, self.cfg.min_thrust), self.cfg.max_thrust)

    def to_newtons(self, u: float) -> float:
        return u * self.scale * self.t_max

    def command(self, u: float, dt: float) -> None:
        """Record the thrust sent, through the motors' lag, for the next measurement."""
        if dt != self._k_dt:  # the tick period is fixed: exp() once
            self._k_dt = dt
            self._k_lag = 1.0 - math.exp(-dt / self.motor_tau_s)
        self.u_lagged += (u - self.u_lagged) * self._k_lag

    def update(self, dt: float, specific_force_z: float) -> None:
        """Fuse one bias-corrected accelerometer z reading (m/s^2) taken in free flight."""
        if not self.cfg.learn or self.u_lagged < 0.05:
            return
        self.var += self._q * dt
        h = self.u_lagged * self.t_max / self.mass  # d(specific force)/d(scale)
        innov = specific_force_z - h * self.scale
        r = self._r
        s = h * h * self.var + r
        if innov * innov > 25.0 * s:  # a bump or a contact, not thrust: skip it
            self.rejected += 1
            return
        k = self.var * h / s
        self.scale = min(max(self.scale + k * innov, self.cfg.min_scale), self.cfg.max_scale)
        self.var *= 1.0 - k * h
        self.accepted += 1
