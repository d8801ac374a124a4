"""The truth of one simulated vehicle, drawn once per seed from the profile's ranges."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.profile import SimProfile

Vec3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class Truth:
    mass_kg: float  # the chassis without the arm (sim/arm.py draws the arm's own truth)
    inertia_kgm2: Vec3
    com_b: Vec3  # centre of mass relative to the body origin (geometric centre), body axes
    rotor_max_thrust_n: float  # at a full battery
    motor_tau_s: float
    rotor_drag_n_per_mps: float
    gyro_bias: Vec3
    accel_bias: Vec3


def draw_truth(profile: SimProfile, rng: np.random.Generator) -> Truth:
    v = profile.vehicle

    def spread(nominal: float, frac: float) -> float:
        return nominal * (1.0 + frac * rng.uniform(-1.0, 1.0))

    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    com = direction * v.com_offset_max_m * rng.uniform() ** (1 / 3)  # uniform in the ball
    gb = math.radians(profile.imu.gyro_bias_max_dps)
    ab = profile.imu.accel_bias_max
    return Truth(
        mass_kg=spread(v.mass_kg, v.mass_frac),
        inertia_kgm2=tuple(spread(i, v.inertia_frac) for i in v.inertia_kgm2),
        com_b=tuple(float(c) for c in com),
        rotor_max_thrust_n=spread(v.rotor_max_thrust_n, v.kt_frac),
        motor_tau_s=spread(v.motor_tau_s, v.motor_tau_frac),
        rotor_drag_n_per_mps=spread(v.rotor_drag_n_per_mps, v.rotor_drag_frac),
        gyro_bias=tuple(float(x) for x in rng.uniform(-gb, gb, 3)),
        accel_bias=tuple(float(x) for x in rng.uniform(-ab, ab, 3)),
    )
