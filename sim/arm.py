"""The simulated arm: a truth arm drawn from the profile, four servos, and its reaction wrench.

Truth: each link and the gripper get mass x (1 +- mass_frac), their inertia scaled with it (a
heavier part of the same shape), and the mount S0 moves by up to mount_offset_max_m, uniform in
the ball. The truth model is its own `ArmModel`, so the wrench on the vehicle is what the truth
arm does, while the companion keeps using the nominal one.

Timing: `step` advances the servos over [t, t + dt] and returns the wrench at t + dt from the
output's q, qd and the step's mean qdd. The base motion passed in is the vehicle's latest
(one step old, which at 1 kHz is far inside the servo's 20 ms). Goals take effect at the time
given with them, so the engine can pass the moment a bus write reaches the servo.

Feedback: the encoder reads the output shaft (after the backlash), quantised to whole ticks plus
uniform integer noise; the rate is reported in ticks per second (the STS unit), also quantised.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace

import numpy as np

from companion.dynamics.arm import ArmModel
from companion.dynamics.arm_params import N_JOINTS, ArmModelConfig
from companion.dynamics.frames import qfrom_rotmat, qrotate
from companion.msgs import Header, ServoState
from sim.noise import Uniforms
from sim.profile import ArmProfile
from sim.servo_model import ServoModel

Vec3 = tuple[float, float, float]
_FRESH = (True,) * N_JOINTS


def draw_truth_arm(nominal: ArmModelConfig, prof: ArmProfile,
                   rng: np.random.Generator) -> ArmModelConfig:
    """The truth arm of one seed: masses +- mass_frac per body, mount offset within the ball."""
    f = prof.mass_frac
    scale = 1.0 + f * rng.uniform(-1.0, 1.0, N_JOINTS + 1)  # links 1..4, gripper
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    offset = direction * prof.mount_offset_max_m * rng.uniform() ** (1 / 3)  # uniform in ball
    return replace(
        nominal,
        link_mass_kg=tuple(float(m * s)
                           for m, s in zip(nominal.link_mass_kg, scale[:N_JOINTS], strict=True)),
        link_inertia_kgm2=tuple(tuple(float(c * s) for c in six)
                                for six, s in zip(nominal.link_inertia_kgm2, scale[:N_JOINTS],
                                                  strict=True)),
        gripper_mass_kg=float(nominal.gripper_mass_kg * scale[N_JOINTS]),
        gripper_inertia_kgm2=tuple(float(c * scale[N_JOINTS])
                                   for c in nominal.gripper_inertia_kgm2),
        p_b0_m=tuple(float(p + o) for p, o in zip(nominal.p_b0_m, offset, strict=True)),
        payload_kg=0.0,
    )


class SimArm:
    def __init__(self, nominal: ArmModelConfig, prof: ArmProfile, rng: np.random.Generator,
                 gravity: float = 9.80665, *, q0: tuple[float, ...] | None = None,
                 vehicle_com_b: Vec3 = (0.0, 0.0, 0.0)):
        """`vehicle_com_b`: the vehicle's centre of mass from its body origin (truth.com_b), the
        point the returned torque is taken about (sim.vehicle applies it there)."""
        self.nominal = nominal
        self.truth_cfg = draw_truth_arm(nominal, prof, rng)
        self.model = ArmModel(self.truth_cfg, gravity)
        self.g = gravity
        q0 = (0.0,) * N_JOINTS if q0 is None else tuple(q0)
        backlash = math.radians(prof.backlash_deg)
        self.servos = tuple(
            ServoModel(prof.servo_tau_s, prof.servo_speed_max_radps, backlash,
                       nominal.q_min_rad[i], nominal.q_max_rad[i], q0[i],
                       prof.servo_accel_max_radps2)
            for i in range(N_JOINTS))
        self.com_b = tuple(float(c) for c in vehicle_com_b)
        self.t_s = 0.0
        self._goals: deque[tuple[float, tuple[float, ...]]] = deque()
        self._goal_set: tuple[float, ...] | None = None  # the last goals set on the servos
        # gripper: closure 0 (open) .. 1 (closed), moved at a constant rate by its servo
        self.has_gripper = nominal.gripper_servo_id is not None
        self._grip_rate = 1.0 / prof.gripper_travel_s
        self._grip_goal = 0.0
        self.gripper_closure = 0.0
        self._grip_cmds: deque[tuple[float, float]] = deque()
        # feedback
        self.tick_rad = 2.0 * math.pi / prof.encoder_ticks_per_rev
        self.noise_ticks = prof.encoder_noise_ticks
        self.period_ns = round(1e9 / prof.bus_rate_hz)
        self.latency_ns = prof.feedback_latency_s * 1e9
        self.jitter_ns = prof.feedback_jitter_s * 1e9
        self._u = Uniforms(rng)
        self.seq = 0
        self._enc = [[s.q, round(s.q / self.tick_rad)] for s in self.servos]
        # preallocated buffers for the wrench, written only when a servo moved
        self._q = np.array([s.q for s in self.servos])
        self._qd = np.array([s.qd for s in self.servos])
        self._qdd = np.array([s.qdd for s in self.servos])
        self._R = np.eye(3)
        self.f_w: Vec3 = (0.0, 0.0, 0.0)
        self.torque_b: Vec3 = (0.0, 0.0, 0.0)
        self._rigid_key: tuple | None = None  # (q, payload) of the cached composite inertia
        self._rigid_stale = True  # a servo has stepped since the key was last taken
        self._rigid: tuple = ()

    # ------------------------------------------------------------------------------ commands
    def set_goals(self, q_goal: tuple[float, ...], t_s: float) -> None:
        """Joint goals [rad] that reach the servos at t_s [s] (applied by the first step that
        starts at or after it; half a step of slack absorbs float drift of the step clock)."""
        if len(q_goal) != N_JOINTS:
            raise ValueError(f"expected {N_JOINTS} joint goals, got {len(q_goal)}")
        self._goals.append((t_s, tuple(q_goal)))

    def set_gripper(self, closed: bool, t_s: float) -> None:
        if not self.has_gripper:
            raise ValueError("the arm has no gripper servo (gripper_servo_id is null)")
        self._grip_cmds.append((t_s, 1.0 if closed else 0.0))

    @property
    def gripper_closed(self) -> bool:
        return self.gripper_closure >= 1.0

    def attach_payload(self, kg: float) -> None:
        """A grasped object of `kg` held at the tool tip (truth model)."""
        self.model.set_payload(kg)

    def release_payload(self) -> None:
        self.model.set_payload(0.0)

    # ------------------------------------------------------------------------------ physics
    def step(self, dt: float, R_wb, omega_b, domega_b, a_w, f_tip_5=None, n_tip_5=None,
             ) -> tuple[Vec3, Vec3]:
        """Advance the servos by dt and return (f_w [N], torque_b [N m]): the truth arm's force
        on the vehicle in world axes and its torque about the vehicle's centre of mass in body
        axes, for `Vehicle.ext_force_w` / `ext_torque_b`.

        R_wb: body -> world (3x3 nested tuple or array). omega_b, domega_b: body rate and its
        derivative, body axes. a_w: acceleration of the body origin in world, without gravity.
        f_tip_5, n_tip_5: wrench on the arm by the environment at the tip, S5 axes (contact)."""
        R = np.asarray(R_wb, dtype=float)
        a_app_b = R.T @ (np.asarray(a_w, dtype=float) - (0.0, 0.0, -self.g))
        return self.step_q(dt, qfrom_rotmat(tuple(map(tuple, R.tolist()))), omega_b, domega_b,
                           a_app_b.tolist(), f_tip_5, n_tip_5)

    def step_q(self, dt: float, q_wb, omega_b, domega_b, a_app_b, f_tip_5=None, n_tip_5=None,
               ) -> tuple[Vec3, Vec3]:
        """`step` for the engine's 1 kHz loop: attitude as a quaternion and the base's apparent
        acceleration R_wb^T (a_w - g_w) in body axes (the vehicle's specific force), so no
        rotation matrix is built."""
        half = 0.5 * dt
        goals = self._goals
        while goals and goals[0][0] <= self.t_s + half:
            _, qg = goals.popleft()
            if qg is self._goal_set:  # the very goals already set (a resting reference)
                continue
            self._goal_set = qg
            for s, g in zip(self.servos, qg, strict=True):
                s.set_goal(g)
        if self.has_gripper:
            self._step_gripper(dt, half)
        q, qd, qdd = self._q, self._qd, self._qdd
        still = True  # every joint without rate and acceleration over this step
        for i, s in enumerate(self.servos):
            if s.step(dt):  # a servo resting on its goal keeps its values
                q[i] = s.q
                qd[i] = s.qd
                qdd[i] = s.qdd
                self._rigid_stale = True
            if s.qd != 0.0 or s.qdd != 0.0:
                still = False
        self.t_s += dt
        if still and f_tip_5 is None and n_tip_5 is None:
            fx, fy, fz, nx, ny, nz = self._rigid_wrench_b(omega_b, domega_b, a_app_b)
        else:
            f_b, n_b = self.model.base_wrench_b(q, qd, qdd, omega_b, domega_b, a_app_b,
                                                f_tip_5, n_tip_5, at_body_origin=True)
            fx, fy, fz = f_b.tolist()
            nx, ny, nz = n_b.tolist()
        cx, cy, cz = self.com_b
        self.f_w = qrotate(q_wb, (fx, fy, fz))
        # about the CoM: n_c = n_o - c x f
        self.torque_b = (nx - (cy * fz - cz * fy), ny - (cz * fx - cx * fz),
                         nz - (cx * fy - cy * fx))
        return self.f_w, self.torque_b

    def _rigid_wrench_b(self, omega_b, domega_b, a_app_b) -> tuple[float, ...]:
        """`ArmModel.base_wrench_b(..., at_body_origin=True)` for joints at rest (qd = qdd = 0)
        and no tip wrench: the arm then moves as one rigid body with the vehicle, and RNEA
        reduces to Newton-Euler of its composite inertia (what the arm must be given, negated:
        the arm's force and torque on the vehicle about the body origin, body axes). The same
        physics for a fifth of pinocchio's call cost (through its bindings): the arm rests
        through most of a hover. Returns (fx, fy, fz, nx, ny, nz)."""
        m, (cx, cy, cz), I = self._rigid_inertia()
        wx, wy, wz = omega_b
        ax, ay, az = domega_b
        # acceleration of the CoM: a + alpha x c + w x (w x c)
        ux, uy, uz = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx  # w x c
        fx = m * (a_app_b[0] + (ay * cz - az * cy) + (wy * uz - wz * uy))
        fy = m * (a_app_b[1] + (az * cx - ax * cz) + (wz * ux - wx * uz))
        fz = m * (a_app_b[2] + (ax * cy - ay * cx) + (wx * uy - wy * ux))
        # about the body origin: I_o alpha + w x (I_o w) + c x (m a), so with the force above
        # N_o = I_c alpha + w x (I_c w) + c x F, I_c about the CoM
        (i00, i01, i02), (i10, i11, i12), (i20, i21, i22) = I
        hx = i00 * wx + i01 * wy + i02 * wz
        hy = i10 * wx + i11 * wy + i12 * wz
        hz = i20 * wx + i21 * wy + i22 * wz
        nx = i00 * ax + i01 * ay + i02 * az + (wy * hz - wz * hy) + (cy * fz - cz * fy)
        ny = i10 * ax + i11 * ay + i12 * az + (wz * hx - wx * hz) + (cz * fx - cx * fz)
        nz = i20 * ax + i21 * ay + i22 * az + (wx * hy - wy * hx) + (cx * fy - cy * fx)
        return -fx, -fy, -fz, -nx, -ny, -nz

    def _rigid_inertia(self) -> tuple[float, Vec3, tuple[Vec3, Vec3, Vec3]]:
        """(mass, CoM, inertia about the CoM) of the arm as it stands, body axes; recomputed
        when a joint angle or the payload has changed since the last call."""
        payload = self.model.payload_kg
        if not self._rigid_stale and payload == self._rigid_key[1]:
            return self._rigid  # no servo has stepped since the key was taken: same angles
        self._rigid_stale = False
        key = (tuple(s.q for s in self.servos), payload)
        if key != self._rigid_key:
            m, c, inertia = self.model.com_and_inertia(np.array(key[0]))
            self._rigid = (m, tuple(c.tolist()), tuple(map(tuple, inertia.tolist())))
            self._rigid_key = key
        return self._rigid

    def _step_gripper(self, dt: float, half: float) -> None:
        cmds = self._grip_cmds
        while cmds and cmds[0][0] <= self.t_s + half:
            self._grip_goal = cmds.popleft()[1]
        c, g, d = self.gripper_closure, self._grip_goal, self._grip_rate * dt
        self.gripper_closure = min(c + d, g) if g > c else max(c - d, g)

    # ------------------------------------------------------------------------------ truth
    @property
    def q(self) -> tuple[float, ...]:
        """Truth output joint angles [rad]."""
        return tuple(s.q for s in self.servos)

    @property
    def qd(self) -> tuple[float, ...]:
        return tuple(s.qd for s in self.servos)

    @property
    def mass_kg(self) -> float:
        """Truth arm mass: links, gripper and any held payload [kg]."""
        return self.model.mass_kg

    def tip_w(self, p_wb, R_wb) -> Vec3:
        """Truth tool-tip position in world for the body origin at p_wb, attitude R_wb."""
        _, p = self.model.tip_pose_w(self._q_now(), p_wb, R_wb)
        return tuple(p.tolist())

    def tip_b(self) -> Vec3:
        """Truth tool-tip position in the body frame."""
        _, p = self.model.tip_pose_b(self._q_now())
        return (float(p[0]), float(p[1]), float(p[2]))

    def _q_now(self) -> np.ndarray:
        return np.array([s.q for s in self.servos])

    # ------------------------------------------------------------------------------ feedback
    def sample(self, t_ns: int) -> ServoState:
        """The bus cycle's reading at t_ns: encoder ticks of the output plus noise."""
        res = self.tick_rad
        n = self.noise_ticks
        span = 2 * n + 1
        top = span - 1
        draws = self._u.take(N_JOINTS + 1)  # one per encoder, then the bus jitter
        qs = []
        qds = []
        enc = self._enc  # per servo [q, round(q / res)]: a resting joint is not rounded again
        # (zip without strict=: a keyword costs zip's type call a dict, 250 times a second)
        for s, x, e in zip(self.servos, draws, enc):  # noqa: B905 -- draws has one more
            v = int(x * span)
            noise = (top if top < v else v) - n  # min(v, span - 1) - n
            q = s.q
            if q != e[0]:
                e[0], e[1] = q, round(q / res)
            qs.append((e[1] + noise) * res)
            qd = s.qd
            qds.append(0.0 if qd == 0.0 else round(qd / res) * res)
        recv = t_ns + round(self.latency_ns + (2.0 * draws[N_JOINTS] - 1.0) * self.jitter_ns)
        self.seq += 1
        return ServoState.make(header=Header.make(stamp_ns=t_ns, recv_ns=recv, seq=self.seq,
                                                  source="servo"),
                               q=tuple(qs), qd=tuple(qds), fresh=_FRESH)
