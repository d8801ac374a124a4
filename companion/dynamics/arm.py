"""The arm as a pinocchio model: kinematics of the tool tip, its inverse, and the reaction wrench
of the arm on the vehicle (paper eq. 13) that stays exact while the vehicle rotates.

Model tree: universe -> free-flyer "vehicle" (massless body, frame = body frame b) -> joints 1..4
(revolute about z_i of the modified D-H frames S_i) with links 1..4; the gripper and an optional
payload ride on link 4. Frames "s0", "s5" and "tip" are operational frames.

Why a free-flyer root: `rnea` of a massless root returns, as the root's joint torque, exactly the
wrench the vehicle must apply to carry the arm through the given motion, Coriolis and centripetal
terms of the vehicle's rotation included (a fixed base with the gravity trick loses them).

Sign conventions (all SI, vectors in body axes unless the name says otherwise):
- `base_wrench` returns (f0_b, n0_b): force and torque exerted BY the arm ON the vehicle, torque
  about the S0 origin, i.e. the paper's ^0f_0, ^0n_0 ("acting on the vehicle by the base link"),
  rotated into body axes. Gravity on the arm is included: hovering level with the arm still,
  f0_b = (0, 0, -m_arm g). The vehicle's Newton-Euler equations then read
  m a_w = R_wb (F_rotors + f0_b) + m g_w and I dw + w x I w = M_rotors + n0_b + p_b0 x f0_b, and
  eq. 14's (F_d - ^0f_0) is the rotor force still needed. It is minus Craig's ^1f_1 (the force on
  link 1 by the vehicle), so eq. 12's "- ^r f_0" terms become "+" with this sign.
- The tip wrench (f_tip_5, n_tip_5) is what the environment (a wall, a held load) exerts ON the
  arm at the tool tip, in S5 axes, torque about the tip; Craig's ^5f_5 is its negative.
- Gravity: g_w = (0, 0, -g) in the z-up world. The paper's "^0 v_0 = R_b^0 R_w^b (r'' - g)" with
  its g = (0, 0, +g) has the sign slipped: the fictitious base acceleration is r'' + g e_z.

Pinocchio note: `rnea` fills `data.liMi` but not `data.oMi`, so the kinematic queries call
`forwardKinematics` on their own `Data` and never read placements left behind by `rnea`.
"""

from __future__ import annotations

import enum
import math
import struct
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from companion.config.schema import ConfigError
from companion.dynamics.arm_params import N_JOINTS, ArmModelConfig, inertia_matrix

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_ARM_Q0 = 7  # arm coordinates start after the free-flyer's (p, quaternion x y z w)
_ARM_V0 = 6
_TIP_JOINT = 1 + N_JOINTS  # pinocchio joint index of joint 4 (0 universe, 1 free-flyer)


def _skew(p: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])


def _rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def dh_fixed_part(alpha: float, a: float, d: float, theta_offset: float) -> pin.SE3:
    """RotX(alpha) TransX(a) RotZ(offset) TransZ(d): the D-H transform at q = 0. RotZ(q) commutes
    with TransZ(d), so the joint's own rotation can follow it."""
    R = _rot_x(alpha) @ _rot_z(theta_offset)
    return pin.SE3(R, np.array([a, 0.0, 0.0]) + R @ np.array([0.0, 0.0, d]))


def _inertia(mass: float, com: tuple, six: tuple) -> pin.Inertia:
    return pin.Inertia(mass, np.asarray(com, dtype=float), inertia_matrix(six))


class IkStatus(enum.Enum):
    REACHED = "reached"  # tip within tolerance of the target, joints within limits
    OUT_OF_REACH = "out_of_reach"  # farther from joint 1 than the stretched arm: no iteration
    # inside the reach sphere, but no pose within the joint limits found; `q` is the closest
    NOT_REACHED = "not_reached"


@dataclass(frozen=True, slots=True)
class IkResult:
    status: IkStatus
    q: np.ndarray  # rad, within the joint limits (the closest pose when not reached)
    error_m: float  # |tip(q) - target|
    iterations: int  # total damped-least-squares iterations over all starts

    @property
    def reached(self) -> bool:
        return self.status is IkStatus.REACHED


class ArmModel:
    """One arm built from `ArmModelConfig`; the simulator builds its own with truth values
    (`dataclasses.replace(cfg, link_mass_kg=..., p_b0_m=...)`). Holds preallocated buffers, so
    one instance per thread."""

    def __init__(self, cfg: ArmModelConfig, gravity_mps2: float = 9.80665):
        problems = cfg.check()
        if problems:
            raise ConfigError(problems, "ArmModelConfig")
        self.cfg = cfg
        self.gravity_mps2 = gravity_mps2
        self.q_min = np.array(cfg.q_min_rad)
        self.q_max = np.array(cfg.q_max_rad)
        self._q_mid = 0.5 * (self.q_min + self.q_max)
        self._q_half = 0.5 * (self.q_max - self.q_min)
        self._centre_scale = float(np.mean(self._q_half[1:]))
        self.R_b0 = cfg.R_b0
        self.p_b0 = np.array(cfg.p_b0_m, dtype=float)
        self.p_5_tip = np.array(cfg.p_5_tip_m, dtype=float)
        self.model, self._M_4_5, self._M_4_tip = self._build(cfg)
        self._fid_s0 = self.model.getFrameId("s0")
        self._fid_s5 = self.model.getFrameId("s5")
        self._fid_tip = self.model.getFrameId("tip")
        self._Y_link4 = self.model.inertias[_TIP_JOINT].copy()  # link 4 + gripper, no payload
        self.payload_kg = 0.0
        self.set_payload(cfg.payload_kg)

        # rnea state: the base sits at the world origin with identity attitude; gravity enters as
        # the base's fictitious acceleration R_wb^T (a_w - g_w), which is the same quantity
        # pinocchio forms internally (a_gf[0] = -gravity), so no quaternion is built per call.
        # The base's linear velocity is left at 0: the wrench does not depend on it.
        self.model.gravity = pin.Motion.Zero()
        self._rdata = self.model.createData()
        # q, v and a as views of one buffer, so a tick's inputs go in with one assignment
        nq, nv = self.model.nq, self.model.nv
        self._qva = np.zeros(nq + 2 * nv)
        self._qva[0:nq] = pin.neutral(self.model)
        self._q, self._v, self._a = (self._qva[0:nq], self._qva[nq:nq + nv],
                                     self._qva[nq + nv:])
        # the tick's inputs written into the buffer as raw doubles: 24 floats into a numpy
        # slice cost ~1.5 us of conversions, packed ~0.3 us (the same values)
        self._qva_buf = memoryview(self._qva).cast("B")
        self._tick_in = struct.Struct(f"={len(self._qva) - _ARM_Q0}d")  # native order
        self._tmp3 = np.zeros(3)
        self._g_w = np.array([0.0, 0.0, -gravity_mps2])
        self._fext = pin.StdVec_Force()
        for _ in range(self.model.njoints):
            self._fext.append(pin.Force.Zero())
        self._fext_tip = self._fext[_TIP_JOINT]  # a reference into the vector, set in place
        self._w_tip = np.zeros(6)
        self._w_4 = np.zeros(6)
        # tip wrench (S5 axes, about the tip) -> joint-4 frame, about its origin
        R, p = self._M_4_tip.rotation, self._M_4_tip.translation
        self._X_4_tip = np.block([[R, np.zeros((3, 3))], [_skew(p) @ R, R]])
        # root torque -> arm-on-vehicle wrench about S0 (or about the body origin)
        eye = np.eye(3)
        self._Y_s0 = -np.block([[eye, np.zeros((3, 3))], [-_skew(self.p_b0), eye]])
        self._Y_b = -np.eye(6)

        self._kdata = self.model.createData()  # kinematic queries only
        self._qk = pin.neutral(self.model)
        self._reach_m = self._reach()
        self._p_0_j1 = self._M_0_1.translation.copy()
        self._ik_seeds = np.random.default_rng(0).uniform(self.q_min, self.q_max,
                                                          size=(8, N_JOINTS))

    # ------------------------------------------------------------------------------ building
    def _build(self, cfg: ArmModelConfig) -> tuple[pin.Model, pin.SE3, pin.SE3]:
        model = pin.Model()
        model.name = "chat_pm_arm"
        root = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "vehicle")
        model.appendBodyToJoint(root, pin.Inertia.Zero(), pin.SE3.Identity())
        M_b0 = pin.SE3(self.R_b0, self.p_b0)
        model.addFrame(pin.Frame("s0", root, 0, M_b0, pin.FrameType.OP_FRAME))
        rows = list(zip(cfg.dh_alpha_rad, cfg.dh_a_m, cfg.dh_d_m, cfg.dh_theta_offset_rad,
                        strict=True))
        parent = root
        for i in range(N_JOINTS):
            placement = dh_fixed_part(*rows[i])
            if i == 0:
                self._M_0_1 = placement
                placement = M_b0 * placement
            parent = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{i + 1}",
                                    np.full(1, 1e3), np.full(1, cfg.qd_max_radps[i]),
                                    np.array([cfg.q_min_rad[i]]), np.array([cfg.q_max_rad[i]]))
            model.appendBodyToJoint(parent, _inertia(cfg.link_mass_kg[i], cfg.link_com_m[i],
                                                     cfg.link_inertia_kgm2[i]), pin.SE3.Identity())
        M_4_5 = dh_fixed_part(*rows[N_JOINTS])
        M_4_tip = M_4_5 * pin.SE3(np.eye(3), self.p_5_tip)
        model.appendBodyToJoint(parent, _inertia(cfg.gripper_mass_kg, cfg.gripper_com_m,
                                                 cfg.gripper_inertia_kgm2), M_4_5)
        model.addFrame(pin.Frame("s5", parent, 0, M_4_5, pin.FrameType.OP_FRAME))
        model.addFrame(pin.Frame("tip", parent, 0, M_4_tip, pin.FrameType.OP_FRAME))
        return model, M_4_5, M_4_tip

    def _reach(self) -> float:
        """Upper bound of |tip - joint-1 origin|: the sum of the segment lengths after joint 1."""
        cfg = self.cfg
        total = 0.0
        for i in range(1, N_JOINTS + 1):  # |(a, -sin(alpha) d, cos(alpha) d)| = hypot(a, d)
            total += math.hypot(cfg.dh_a_m[i], cfg.dh_d_m[i])
        return total + float(np.linalg.norm(self.p_5_tip))

    def set_payload(self, mass_kg: float) -> None:
        """A point mass held at the tool tip (a grasped object); 0 releases it."""
        if not 0.0 <= mass_kg <= 0.5:
            raise ValueError(f"payload {mass_kg} kg outside [0, 0.5]")
        point = pin.Inertia(mass_kg, self._M_4_tip.translation.copy(), np.zeros((3, 3)))
        self.model.inertias[_TIP_JOINT] = self._Y_link4 + point
        self.payload_kg = mass_kg

    @property
    def mass_kg(self) -> float:
        return sum(self.model.inertias[j].mass for j in range(2, self.model.njoints))

    # ------------------------------------------------------------------------------ dynamics
    def base_wrench(self, q, qd, qdd, R_wb, omega_b, domega_b, a_w, f_tip_5=None, n_tip_5=None,
                    *, at_body_origin: bool = False, tau_out: np.ndarray | None = None,
                    ) -> tuple[np.ndarray, np.ndarray]:
        """Force f0_b [N] and torque n0_b [N m] of the arm ON the vehicle, in body axes, torque
        about the S0 origin (about the body origin with `at_body_origin`).

        q, qd, qdd: joints (rad, rad/s, rad/s^2). R_wb: body -> world rotation. omega_b, domega_b:
        body rate and its derivative in body axes. a_w: acceleration of the body origin in world
        (without gravity; a hovering vehicle has a_w = 0). f_tip_5, n_tip_5: wrench on the arm by
        the environment at the tip, S5 axes. `tau_out` (4,) receives the joint torques.
        """
        np.subtract(a_w, self._g_w, out=self._tmp3)
        # (a_w - g_w)^T R_wb = R_wb^T (a_w - g_w): the base's apparent acceleration, body axes
        return self.base_wrench_b(q, qd, qdd, omega_b, domega_b, np.dot(self._tmp3, R_wb),
                                  f_tip_5, n_tip_5, at_body_origin=at_body_origin,
                                  tau_out=tau_out)

    def base_wrench_b(self, q, qd, qdd, omega_b, domega_b, a_app_b, f_tip_5=None, n_tip_5=None,
                      *, at_body_origin: bool = False, tau_out: np.ndarray | None = None,
                      ) -> tuple[np.ndarray, np.ndarray]:
        """`base_wrench` with the base's apparent acceleration given in body axes,
        a_app_b = R_wb^T (a_w - g_w) (what an accelerometer at the body origin reads), for
        callers that already have it without a rotation matrix."""
        qb, v, a = self._q, self._v, self._a
        qb[_ARM_Q0:] = q
        # one assignment per buffer (each costs a conversion): v = (0, omega, qd) with the
        # base's linear velocity left at 0, a = (a_app, domega, qdd)
        v[3:] = (*omega_b, *qd)
        a[:] = (*a_app_b, *domega_b, *qdd)
        if f_tip_5 is None and n_tip_5 is None:
            tau = pin.rnea(self.model, self._rdata, qb, v, a)
        else:
            w = self._w_tip
            w[0:3] = 0.0 if f_tip_5 is None else f_tip_5
            w[3:6] = 0.0 if n_tip_5 is None else n_tip_5
            np.dot(self._X_4_tip, w, out=self._w_4)
            self._fext_tip.linear = self._w_4[0:3]
            self._fext_tip.angular = self._w_4[3:6]
            tau = pin.rnea(self.model, self._rdata, qb, v, a, self._fext)
        if tau_out is not None:
            tau_out[:] = tau[_ARM_V0:]
        out = np.dot(self._Y_b if at_body_origin else self._Y_s0, tau[0:6])
        return out[0:3], out[3:6]

    def wrench_b_origin(self, q, qd, qdd, omega_b, domega_b, a_app_b) -> tuple[float, ...]:
        """`base_wrench_b(..., at_body_origin=True)` without a tip wrench, as six floats
        (fx, fy, fz, nx, ny, nz), for the tick: the inputs in one buffer assignment (the base's
        linear velocity 0), the root's wrench negated rather than multiplied by -I. The same
        numbers, but for a component that is exactly zero, whose sign the product may flip:
        such a result takes the product."""
        self._tick_in.pack_into(self._qva_buf, 8 * _ARM_Q0, *q, 0.0, 0.0, 0.0, *omega_b, *qd,
                                *a_app_b, *domega_b, *qdd)
        t = pin.rnea(self.model, self._rdata, self._q, self._v, self._a)[0:6]
        fx, fy, fz, nx, ny, nz = w = t.tolist()
        if 0.0 in w:
            return tuple(np.dot(self._Y_b, t).tolist())
        return (-fx, -fy, -fz, -nx, -ny, -nz)

    def com_and_inertia(self, q) -> tuple[float, np.ndarray, np.ndarray]:
        """(mass [kg], CoM in body [m], inertia about that CoM in body axes [kg m^2]) of the arm
        with gripper and payload, for the vehicle's CoM shift and parallel-axis inertia."""
        self._kinematics(q)
        total = pin.Inertia.Zero()
        for j in range(2, self.model.njoints):
            total += self._kdata.oMi[j].act(self.model.inertias[j])
        return float(total.mass), total.lever.copy(), total.inertia.copy()

    # ------------------------------------------------------------------------------ kinematics
    def _kinematics(self, q) -> None:
        self._qk[_ARM_Q0:] = q
        pin.forwardKinematics(self.model, self._kdata, self._qk)

    def _frame(self, q, fid: int) -> pin.SE3:
        self._kinematics(q)
        return pin.updateFramePlacement(self.model, self._kdata, fid)

    def tip_pose_b(self, q) -> tuple[np.ndarray, np.ndarray]:
        """(R_b5, p_b_tip): tool frame axes (= S5) and tip position in the body frame."""
        M = self._frame(q, self._fid_tip)
        return M.rotation.copy(), M.translation.copy()

    def tip_pose_0(self, q) -> tuple[np.ndarray, np.ndarray]:
        """(R_05, p_0_tip) in the arm's base frame S0."""
        R_b5, p_b = self.tip_pose_b(q)
        return self.R_b0.T @ R_b5, self.R_b0.T @ (p_b - self.p_b0)

    def tip_pose_w(self, q, p_wb, R_wb) -> tuple[np.ndarray, np.ndarray]:
        """(R_w5, p_w_tip) for the vehicle at p_wb, R_wb."""
        R_b5, p_b = self.tip_pose_b(q)
        R_wb = np.asarray(R_wb, dtype=float)
        return R_wb @ R_b5, np.asarray(p_wb, dtype=float) + R_wb @ p_b

    def frame_pose_b(self, q, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Placement of "s0", "s5", "tip" or "joint1".."joint4" (= S1..S4) in the body frame."""
        if self.model.existFrame(name):
            M = self._frame(q, self.model.getFrameId(name))
        else:
            self._kinematics(q)
            M = self._kdata.oMi[self.model.getJointId(name)]
        return M.rotation.copy(), M.translation.copy()

    def tip_jacobian_b(self, q) -> np.ndarray:
        """6x4: [tip linear velocity; tool angular velocity] relative to the vehicle, body axes,
        per joint rate."""
        self._kinematics(q)
        J = pin.computeFrameJacobian(self.model, self._kdata, self._qk, self._fid_tip, _LWA)
        return J[:, _ARM_V0:].copy()

    # ------------------------------------------------------------------------------ inverse kin.
    def ik_tip_b(self, p_b_target, q0=None, *, tol_m: float = 1e-6, max_iter: int = 60,
                 restarts: int = 8) -> IkResult:
        """Joint angles putting the tip at `p_b_target` (body frame), within the joint limits.

        Damped least squares with adaptive damping, joints clipped to their limits and a joint
        held at a limit dropped from the step while the error pushes it outward. It starts from
        `q0` (default the mid-range pose), so a warm start gives the solution nearest the current
        pose; if that stalls it tries fixed seeds and keeps the best."""
        target = np.asarray(p_b_target, dtype=float)
        p_0 = self.R_b0.T @ (target - self.p_b0)
        if np.linalg.norm(p_0 - self._p_0_j1) > self._reach_m + tol_m:
            q = np.clip(self._start(q0), self.q_min, self.q_max)
            return IkResult(IkStatus.OUT_OF_REACH, q, self._tip_error(q, target), 0)
        best_q, best_err, iters = None, math.inf, 0
        starts = [self._start(q0), *self._ik_seeds[:restarts]]
        for start in starts:
            q, err, n = self._dls(target, start, tol_m, max_iter)
            iters += n
            if err < best_err:
                best_q, best_err = q, err
            if best_err <= tol_m:
                return IkResult(IkStatus.REACHED, best_q, best_err, iters)
        return IkResult(IkStatus.NOT_REACHED, best_q, best_err, iters)

    def centring_step(self, q, step_rad: float) -> np.ndarray:
        """Joints 2-4 moved towards the middle of their ranges through the tip's null space
        (the tip stays, to first order), joint 2..4 at a limit by up to ~`step_rad`.

        The arm has one joint more than a tip position needs. A warm-started least-squares IK
        leaves that spare motion to drift, and on a drawing it drifts into a limit, where the
        chain loses a direction: on a wall, joints 3 and 4 sat at their limits and froze the
        tip across the body while its target moved 9 cm (a reachable target: the other
        branch of the redundancy reaches it). Gradient of H = 1/2 sum ((q_i - mid_i) / half_i)^2
        over joints 2..4; joint 1 turns all round and is left free."""
        q = np.asarray(q, dtype=float)
        J = self.tip_jacobian_b(q)[0:3]
        g = self._centre_scale * (q - self._q_mid) / self._q_half ** 2  # ~1 at a limit
        g[0] = 0.0
        null = g - J.T @ np.linalg.solve(J @ J.T + 1e-9 * np.eye(3), J @ g)
        return np.clip(q - step_rad * null, self.q_min, self.q_max)

    def ik_tip_w(self, p_w_target, p_wb, R_wb, q0=None, **kw) -> IkResult:
        """`ik_tip_b` for a world target and the vehicle at p_wb, R_wb."""
        R_wb = np.asarray(R_wb, dtype=float)
        p_b = R_wb.T @ (np.asarray(p_w_target, dtype=float) - np.asarray(p_wb, dtype=float))
        return self.ik_tip_b(p_b, q0, **kw)

    def _start(self, q0) -> np.ndarray:
        if q0 is None:
            return 0.5 * (self.q_min + self.q_max)
        return np.asarray(q0, dtype=float).copy()

    def _tip_error(self, q: np.ndarray, target: np.ndarray) -> float:
        return float(np.linalg.norm(target - self.tip_pose_b(q)[1]))

    def _dls(self, target: np.ndarray, q: np.ndarray, tol: float,
             max_iter: int) -> tuple[np.ndarray, float, int]:
        q = np.clip(q, self.q_min, self.q_max)
        e = target - self.tip_pose_b(q)[1]
        err = float(np.linalg.norm(e))
        lam2 = 1e-4  # damping^2, m^2: adapted Levenberg-Marquardt style
        n = 0
        while n < max_iter and err > tol:
            n += 1
            J = self.tip_jacobian_b(q)[0:3]
            # a joint at a limit whose gradient points out of range would only be clipped back
            grad = J.T @ e
            blocked = ((q <= self.q_min) & (grad < 0)) | ((q >= self.q_max) & (grad > 0))
            J[:, blocked] = 0.0
            dq = J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(3), e)
            q_new = np.clip(q + dq, self.q_min, self.q_max)
            e_new = target - self.tip_pose_b(q_new)[1]
            err_new = float(np.linalg.norm(e_new))
            if err_new < err:
                q, e, err = q_new, e_new, err_new
                lam2 = max(lam2 * 0.25, 1e-12)
            else:
                lam2 *= 8.0
                if lam2 > 1.0:  # no descent even with tiny steps: a local minimum
                    break
        return q, err, n
