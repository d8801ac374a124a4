"""Synthetic contact data for the MHE's tests and benchmark: a vehicle approaching an inclined
plane, rolling on it, optionally leaving it, with the realism profile's noises as the companion
sees them (shared/design/sim-profile.md):

- mocap position sigma 0.2 mm at 240 Hz, 0.5 % of the frames lost;
- attitude from the EKF: 0.05 deg slowly varying (1 s) + 0.03 deg white (mocap 0.1 deg at 240 Hz
  fused);
- thrust: the truth is 2 % stronger than nominal, sagging 2 %/5 min, with 0.5 % white noise; the
  companion converts its command through `ThrustModel`, whose scale was learnt in a free-flight
  hover beforehand from accelerometer z with the profile's 0.3 m/s^2 noise;
- true mass +2 % off nominal, an unmodelled Ornstein-Uhlenbeck force (sigma 0.1 N, 1 s) and
  rotor drag 0.3 N/(m/s) horizontally;
- the contact: normal force F_n, rolling friction mu_r = 0.03 +30 % along the heading, and the
  lateral wheel friction that holds the load across the heading (the rotors have no y_r force),
  F_n raised to keep it within 0.42 F_n as the terrestrial controller does.
Everything is drawn from one seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.config.params import ThrustModelConfig, VehicleModel
from companion.dynamics.frames import qexp, qfrom_rotmat, qmul
from companion.estimation.thrust import ThrustModel

G = 9.80665


@dataclass
class Stream:
    t_ns: np.ndarray  # (K,) mocap stamps
    p_w: np.ndarray  # (K, 3) measured positions
    q_wb: list  # K attitude quaternions as the EKF reports them
    thrust_n: np.ndarray  # (K,) thrust through the companion's thrust model
    arm_force_w: np.ndarray  # (K, 3) the arm's (known) force on the vehicle
    force_true_w: np.ndarray  # (K, 3) true contact force
    v_true_w: np.ndarray
    normal_w: np.ndarray  # (3,) true surface normal
    gamma_rad: float
    t_contact_ns: int
    t_loss_ns: int | None
    mass_nominal: float
    thrust_scale_est: float


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (10 - 15 * x + 6 * x * x)


def make_stream(gamma_deg: float = 60.0, seed: int = 0, t_approach: float = 1.0,
                t_roll: float = 3.0, t_loss: float | None = None, fn0: float = 8.0,
                azimuth_deg: float = 30.0, rate_hz: float = 240.0, noise: bool = True,
                heading0_deg: float = 0.0, disturbance_n: float = 0.1) -> Stream:
    rng = np.random.default_rng(seed)
    veh = VehicleModel()
    m_nom = veh.mass_kg + 0.18
    m_true = m_nom * (1.02 if noise else 1.0)
    s_true0 = 1.02 if noise else 1.0
    g_, az = math.radians(gamma_deg), math.radians(azimuth_deg)
    rz = np.array(((math.cos(az), -math.sin(az), 0), (math.sin(az), math.cos(az), 0), (0, 0, 1)))
    ry = np.array(((math.cos(g_), 0, math.sin(g_)), (0, 1, 0), (-math.sin(g_), 0, math.cos(g_))))
    n = rz @ ry @ np.array((0, 0, 1.0))
    u_ax, v_ax = rz @ ry @ np.array((1.0, 0, 0)), rz @ np.array((0, 1.0, 0))
    center = np.array((0.3, -0.2, 1.0))

    t_end = t_approach + t_roll + (1.0 if t_loss is not None else 0.0)
    k_n = int(t_end * rate_hz)
    t = np.arange(k_n) / rate_hz
    tr = np.clip(t - t_approach, 0.0, None)
    # heading on the surface (from u_ax towards v_ax) and rolling speed along it
    alpha = math.radians(heading0_deg) + 0.3 * np.sin(2 * np.pi * 0.1 * tr)
    dalpha = 0.3 * 2 * np.pi * 0.1 * np.cos(2 * np.pi * 0.1 * tr) * (t > t_approach)
    spd = 0.1 * np.sin(2 * np.pi * 0.25 * tr)
    dspd = 0.1 * 2 * np.pi * 0.25 * np.cos(2 * np.pi * 0.25 * tr) * (t > t_approach)
    x_r = np.cos(alpha)[:, None] * u_ax + np.sin(alpha)[:, None] * v_ax
    y_r = np.cross(n, x_r)
    # position on the plane: integrate the rolling velocity (trapezoid, fine enough at 240 Hz
    # for 0.1 m/s); approach: from 0.1 m off the plane along n, ending at rest in contact
    vel_plane = spd[:, None] * x_r
    s = np.zeros((k_n, 3))
    s[1:] = np.cumsum(0.5 * (vel_plane[1:] + vel_plane[:-1]) / rate_hz, axis=0)
    xa = np.clip(t / t_approach, 0, 1)
    d = 0.1 * (1 - _smoothstep(xa))
    dd = -0.1 * 30 * xa ** 2 * (1 - xa) ** 2 / t_approach
    ddd = -0.1 * 60 * xa * (1 - xa) * (1 - 2 * xa) / t_approach ** 2
    p = center + s + d[:, None] * n
    v = vel_plane + dd[:, None] * n
    a = dspd[:, None] * x_r + (spd * dalpha)[:, None] * y_r + ddd[:, None] * n

    # forces on the vehicle other than thrust and contact
    f_arm = np.tile((0.0, 0.0, -0.18 * G), (k_n, 1))
    f_arm[:, 0] += 0.2 * np.sin(2 * np.pi * 0.3 * t)  # the arm moving: known
    f_un = np.zeros((k_n, 3))
    if noise:
        ou = np.zeros(3)
        phi = math.exp(-1.0 / rate_hz)
        for k in range(k_n):
            ou = phi * ou + disturbance_n * math.sqrt(1 - phi * phi) * rng.normal(size=3)
            f_un[k] = ou
        f_un[:, 0:2] -= 0.3 * v[:, 0:2]
    need = m_true * a + m_true * G * np.array((0, 0, 1.0)) - f_arm - f_un  # T + F_contact
    on = _smoothstep((t - t_approach) / 0.1)
    if t_loss is not None:
        on *= 1 - _smoothstep((t - (t_approach + t_loss)) / 0.05)
    f_lat = np.einsum("ij,ij->i", need, y_r)
    fn = np.maximum(fn0, np.abs(f_lat) / 0.42)
    mu_r = 0.03 * (1.3 if noise else 1.0)
    f_c = on[:, None] * (fn[:, None] * n + f_lat[:, None] * y_r
                         - (mu_r * fn * np.tanh(spd / 0.005))[:, None] * x_r)
    thrust_v = need - f_c
    thrust = np.linalg.norm(thrust_v, axis=1)
    z_b = thrust_v / thrust[:, None]

    qs, q_true = [], []
    ou_att = np.zeros(3)
    phi = math.exp(-1.0 / rate_hz)
    for k in range(k_n):
        yb = y_r[k] - np.dot(y_r[k], z_b[k]) * z_b[k]
        yb /= np.linalg.norm(yb)
        xb = np.cross(yb, z_b[k])
        q = qfrom_rotmat(tuple(map(tuple, np.column_stack((xb, yb, z_b[k])))))
        q_true.append(q)
        if noise:
            ou_att = phi * ou_att + math.radians(0.05) * math.sqrt(1 - phi * phi) * rng.normal(
                size=3)
            q = qmul(q, qexp(*(ou_att + math.radians(0.03) * rng.normal(size=3))))
        qs.append(q)

    # the companion's thrust model, its scale learnt in a 5 s hover before the approach
    tm = ThrustModel(ThrustModelConfig(), veh, m_nom)
    t_max = veh.max_thrust_n
    hover = m_true * G
    for _ in range(int(5 * 250)):
        u = hover / (s_true0 * t_max)
        tm.command(u, 1 / 250)
        fz = hover / m_true + (rng.normal(0, 0.3) if noise else 0.0)
        tm.update(1 / 250, fz)
    sag = 1.0 - (0.02 * (5 + t) / 300.0 if noise else 0.0)
    applied_noise = 1 + (0.005 * rng.normal(size=k_n) if noise else 0.0)
    u_cmd = thrust / (s_true0 * sag * t_max * applied_noise)
    thrust_meas = u_cmd * tm.scale * t_max

    p_meas = p + (rng.normal(0, 2e-4, (k_n, 3)) if noise else 0.0)
    keep = np.ones(k_n, bool)
    if noise:
        keep[1:] = rng.random(k_n - 1) > 0.005
    t_ns = np.round(t * 1e9).astype(np.int64) + 1_000_000_000
    idx = np.nonzero(keep)[0]
    return Stream(t_ns=t_ns[idx], p_w=p_meas[idx], q_wb=[qs[i] for i in idx],
                  thrust_n=thrust_meas[idx], arm_force_w=f_arm[idx], force_true_w=f_c[idx],
                  v_true_w=v[idx], normal_w=n, gamma_rad=g_,
                  t_contact_ns=int(t_ns[0] + t_approach * 1e9),
                  t_loss_ns=None if t_loss is None else int(t_ns[0] + (t_approach + t_loss)
                                                            * 1e9),
                  mass_nominal=m_nom, thrust_scale_est=tm.scale)


def run(mhe, st: Stream, every: int = 1, start: int = 0, stop: int | None = None):
    """Push the stream into `mhe`, solving after every `every`-th push: the solutions and the
    indices of the stream they belong to."""
    sols, idx = [], []
    stop = len(st.t_ns) if stop is None else stop
    for k in range(start, stop):
        mhe.push(int(st.t_ns[k]), tuple(st.p_w[k]), st.q_wb[k], float(st.thrust_n[k]),
                 tuple(st.arm_force_w[k]))
        if (k - start) % every == every - 1:
            sols.append(mhe.solve())
            idx.append(k)
    return sols, np.array(idx)
