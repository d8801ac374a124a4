"""Sensor models with the profile's noise, biases, latency and faults.

Each model samples the vehicle's truth at its own rate and returns the message the companion
would receive, with `stamp_ns` = the sampling time and `recv_ns` = when it arrives (after the
link's latency and jitter). Noise is white per sample (density * sqrt(rate)) plus vibration.
"""

from __future__ import annotations

import math

from companion.dynamics.frames import qexp, qmul
from companion.msgs import AttitudeSample, Header, ImuSample, MocapPose
from sim.noise import Normals, Uniforms
from sim.profile import AttitudeProfile, ImuProfile, LinkProfile, MocapProfile
from sim.truth import Truth
from sim.vehicle import Vehicle


class Link:
    """MAVLink latency, each way: mean +- uniform jitter."""

    def __init__(self, prof: LinkProfile, uniforms: Uniforms):
        self.mean_ns = round(prof.mavlink_latency_s * 1e9)
        self.jit_ns = prof.mavlink_jitter_s * 1e9
        self._u = uniforms

    def delay_ns(self) -> int:
        return self.mean_ns + round((2.0 * self._u() - 1.0) * self.jit_ns)


class Imu:
    def __init__(self, prof: ImuProfile, truth: Truth, normals: Normals, link: Link):
        dt = 1.0 / prof.rate_hz
        self.period_ns = round(1e9 * dt)
        self.g_sigma = math.hypot(prof.gyro_density * math.sqrt(prof.rate_hz), prof.gyro_vibration)
        self.a_sigma = math.hypot(prof.accel_density * math.sqrt(prof.rate_hz),
                                  prof.accel_vibration)
        self.g_rw = prof.gyro_bias_rw * math.sqrt(dt)
        self.a_rw = prof.accel_bias_rw * math.sqrt(dt)
        self.bg = list(truth.gyro_bias)
        self.ba = list(truth.accel_bias)
        self._n = normals
        self._link = link
        self.seq = 0

    def sample(self, t_ns: int, veh: Vehicle) -> ImuSample:
        # one draw of the 12 normals, in the order of the per-axis loop they stand for:
        # (gyro bias step, accel bias step) per axis, then gyro noise, then accel noise
        n = self._n.take(12)
        bg, ba = self.bg, self.ba
        g_rw, a_rw = self.g_rw, self.a_rw
        bg[0] += g_rw * n[0]
        ba[0] += a_rw * n[1]
        bg[1] += g_rw * n[2]
        ba[1] += a_rw * n[3]
        bg[2] += g_rw * n[4]
        ba[2] += a_rw * n[5]
        f, w = veh.imu_average()
        gs, as_ = self.g_sigma, self.a_sigma
        self.seq += 1
        return ImuSample.make(
            header=Header.make(stamp_ns=t_ns, recv_ns=t_ns + self._link.delay_ns(),
                               seq=self.seq, source="px4.imu"),
            gyro_b=(w[0] + bg[0] + gs * n[6], w[1] + bg[1] + gs * n[7],
                    w[2] + bg[2] + gs * n[8]),
            accel_b=(f[0] + ba[0] + as_ * n[9], f[1] + ba[1] + as_ * n[10],
                     f[2] + ba[2] + as_ * n[11]))


class Px4Attitude:
    """PX4's own attitude estimate: truth with a slowly varying error (first-order Markov)."""

    def __init__(self, prof: AttitudeProfile, normals: Normals, link: Link):
        self.period_ns = round(1e9 / prof.rate_hz)
        self.sigma = math.radians(prof.error_deg) / math.sqrt(3.0)  # total angle ~ error_deg
        self.a = math.exp(-1.0 / (prof.rate_hz * prof.error_tau_s))
        self.b = self.sigma * math.sqrt(1.0 - self.a * self.a)
        self._n = normals
        self.err = [self.sigma * normals() for _ in range(3)]
        self._q_err = qexp(*self.err)  # changes only when the error advances (250 Hz)
        self._link = link
        self.seq = 0

    def advance(self) -> None:
        e = self.err
        a, b = self.a, self.b
        n0, n1, n2 = self._n.take(3)
        e[0] = a * e[0] + b * n0
        e[1] = a * e[1] + b * n1
        e[2] = a * e[2] + b * n2
        self._q_err = qexp(e[0], e[1], e[2])

    def q_est(self, veh: Vehicle):
        """What PX4's estimator reports now: the truth with the current error (read by the
        FCU emulation at 400 Hz as well)."""
        return qmul(veh.q, self._q_err)

    def sample(self, t_ns: int, veh: Vehicle) -> AttitudeSample:
        self.advance()
        self.seq += 1
        w = veh.w
        return AttitudeSample.make(
            header=Header.make(stamp_ns=t_ns, recv_ns=t_ns + self._link.delay_ns(),
                               seq=self.seq, source="px4.attitude"),
            q_wb=self.q_est(veh), omega_b=(w[0], w[1], w[2]))


class Mocap:
    """OptiTrack rigid body: white pose noise, latency with jitter, random frame loss, and
    occlusions (one per minute by default, at a random moment of each minute)."""

    def __init__(self, prof: MocapProfile, normals: Normals, uniforms: Uniforms,
                 duration_s: float, body_id: int = 1):
        self.period_ns = 1e9 / prof.rate_hz  # not an integer: frames land on the physics grid
        self.pos_sigma = prof.pos_sigma_m
        self.att_sigma = math.radians(prof.att_sigma_deg)
        self.lat_ns = prof.latency_s * 1e9
        self.jit_ns = prof.jitter_s * 1e9
        self.loss = prof.loss_frac
        self.body_id = body_id
        self._n, self._u = normals, uniforms
        self.occlusions: list[tuple[int, int]] = []
        if prof.occlusions_per_min > 0 and prof.occlusion_s > 0:
            window = 60.0 / prof.occlusions_per_min
            start = 0.0
            while start < duration_s:
                span = min(window, duration_s - start)
                t0 = start + (0.1 + 0.8 * uniforms()) * span
                self.occlusions.append((round(t0 * 1e9), round((t0 + prof.occlusion_s) * 1e9)))
                start += window
        for t0, d in prof.scripted_occlusions:
            self.occlusions.append((round(t0 * 1e9), round((t0 + d) * 1e9)))
        self.frame = 0
        self.next_ns = 0.0
        self.seq = 0

    def occluded(self, t_ns: int) -> bool:
        for a, b in self.occlusions:  # noqa: SIM110 -- a loop: no generator per frame
            if a <= t_ns < b:
                return True
        return False

    def sample(self, t_ns: int, veh: Vehicle) -> MocapPose | None:
        """A frame sampled at t_ns, or None if it was lost on the way."""
        self.frame += 1
        self.next_ns = self.frame * self.period_ns
        if self._u() < self.loss:
            return None
        n = self._n
        recv = t_ns + round(self.lat_ns + (2.0 * self._u() - 1.0) * self.jit_ns)
        self.seq += 1
        header = Header.make(stamp_ns=t_ns, recv_ns=recv, seq=self.seq, source="mocap")
        if self.occluded(t_ns):
            return MocapPose(header=header, body_id=self.body_id, p_w=(0.0, 0.0, 0.0),
                             q_wb=(1.0, 0.0, 0.0, 0.0), valid=False)
        p = veh.body_origin_w()
        s = self.pos_sigma
        a = self.att_sigma
        n0, n1, n2, n3, n4, n5 = n.take(6)  # attitude noise, then position noise
        q = qmul(veh.q, qexp(a * n0, a * n1, a * n2))
        return MocapPose.make(header=header, body_id=self.body_id,
                              p_w=(p[0] + s * n3, p[1] + s * n4, p[2] + s * n5), q_wb=q,
                              valid=True)
