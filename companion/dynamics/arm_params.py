"""Parameters of the 4-DOF arm: the paper's modified (Craig) D-H table and the link inertias.

Reading of Table I (5 rows, 4-DOF arm): rows 1..4 are the four servo joints, row 5 is a fixed
transform to the gripper/wrist frame S5 (its theta_5 is a constant offset, 0 by default). Row 1
cannot be the fixed one: alpha_0 = a_0 = d_1 = 0, so a fixed row 1 would be the identity, and the
paper's "first link ... can rotate unhindered all-directionally" needs joint 1 at S0, the body
centre. ^{i-1}T_i = RotX(alpha_{i-1}) TransX(a_{i-1}) RotZ(theta_i) TransZ(d_i),
theta_i = q_i + theta_offset_i.

Mount: S0 sits at the body centre (paper II, symmetric mount) with z_0 along the body's lateral
axis y_b (the link is "mounted symmetrically on both sides of the body", i.e. joint 1 turns about
the axle direction, so the arm sweeps the body x-z plane and can reach a wall ahead in flight or
the surface under the wheels), x_0 = x_b forward, hence y_0 = -z_b: R_b0 = RotX(-pi/2).

Bodies: link i (i = 1..4) is rigid with frame S_i; the gripper is rigid with S5 (on link 4). Link
masses, centres of mass and inertias, joint limits and the tip offset are ESTIMATES (servo and
carbon-tube lumps, 0.18 kg in all as the paper states) until a CAD export replaces them.
"""

from __future__ import annotations

import math

import numpy as np

from companion.config.schema import config, param

Vec3 = tuple[float, float, float]
Vec4 = tuple[float, float, float, float]
Vec5 = tuple[float, float, float, float, float]
Vec6 = tuple[float, float, float, float, float, float]  # Ixx, Iyy, Izz, Ixy, Ixz, Iyz

N_JOINTS = 4
_H = math.sqrt(0.5)


@config
class ArmModelConfig:
    # ---- kinematics: paper Table I, rows i = 1..5 (row 5 = fixed S4 -> S5)
    dh_alpha_rad: Vec5 = param((0.0, 0.0, -math.pi / 2, math.pi / 2, -math.pi / 2), "rad",
                               -math.pi, math.pi, "D-H alpha_{i-1}, i = 1..5 (Table I)")
    dh_a_m: Vec5 = param((0.0, 0.134, 0.028, 0.038, 0.034), "m", -0.5, 0.5,
                         "D-H a_{i-1}, i = 1..5 (Table I)")
    dh_d_m: Vec5 = param((0.0, 0.0, 0.013, 0.0, 0.015), "m", -0.5, 0.5,
                         "D-H d_i, i = 1..5 (Table I)")
    dh_theta_offset_rad: Vec5 = param((0.0, 0.0, 0.0, 0.0, 0.0), "rad", -math.pi, math.pi,
                                      "theta_i = q_i + offset_i (row 5: the fixed theta_5)")
    # ---- mount of S0 in the body frame
    p_b0_m: Vec3 = param((0.0, 0.0, 0.0), "m", -0.3, 0.3,
                         "origin of S0 in the body frame (paper: the body centre)")
    q_b0: tuple[float, float, float, float] = param(
        (_H, -_H, 0.0, 0.0), "", -1.0, 1.0,
        "rotation S0 -> body, w first (default RotX(-pi/2): z_0 = y_b, x_0 = x_b)")
    # ---- tool
    p_5_tip_m: Vec3 = param((0.03, 0.0, 0.0), "m", -0.3, 0.3,
                            "tool (pen / gripper) tip in S5; ESTIMATE")
    # ---- inertial parameters, link i in S_i axes (ESTIMATES until CAD)
    link_mass_kg: Vec4 = param((0.055, 0.040, 0.035, 0.020), "kg", 0.0, 0.5,
                               "mass of links 1..4 incl. the servo each carries; ESTIMATE")
    link_com_m: tuple[Vec3, Vec3, Vec3, Vec3] = param(
        ((0.080, 0.0, 0.0), (0.016, 0.007, 0.0), (0.020, 0.0, 0.0), (0.020, 0.008, 0.0)),
        "m", -0.3, 0.3, "centre of mass of link i in S_i; ESTIMATE")
    link_inertia_kgm2: tuple[Vec6, Vec6, Vec6, Vec6] = param(
        ((4.0e-6, 9.0e-5, 9.0e-5, 0.0, 0.0, 0.0),
         (6.0e-6, 8.0e-6, 8.0e-6, 0.0, 0.0, 0.0),
         (5.0e-6, 7.0e-6, 7.0e-6, 0.0, 0.0, 0.0),
         (2.0e-6, 5.0e-6, 5.0e-6, 0.0, 0.0, 0.0)),
        "kg m^2", -1.0, 1.0, "link i inertia about its CoM in S_i axes "
        "(Ixx, Iyy, Izz, Ixy, Ixz, Iyz); ESTIMATE")
    gripper_mass_kg: float = param(0.030, "kg", 0.0, 0.5, "gripper (with its servo); ESTIMATE")
    gripper_com_m: Vec3 = param((0.012, 0.0, 0.0), "m", -0.3, 0.3,
                                "gripper centre of mass in S5; ESTIMATE")
    gripper_inertia_kgm2: Vec6 = param((3.0e-6, 4.0e-6, 4.0e-6, 0.0, 0.0, 0.0), "kg m^2",
                                       -1.0, 1.0, "gripper inertia about its CoM in S5 axes; "
                                       "ESTIMATE")
    payload_kg: float = param(0.0, "kg", 0.0, 0.5,
                              "point mass held at the tool tip (0 = empty gripper)")
    # ---- joints
    q_min_rad: Vec4 = param((-math.pi, -2.6, -1.6, -2.0), "rad", -2 * math.pi, 2 * math.pi,
                            "lower joint limits; ESTIMATE (joint 1 turns all round)")
    q_max_rad: Vec4 = param((math.pi, 2.6, 1.6, 2.0), "rad", -2 * math.pi, 2 * math.pi,
                            "upper joint limits; ESTIMATE")
    qd_max_radps: Vec4 = param((6.0, 6.0, 6.0, 6.0), "rad/s", 0.0, 50.0,
                               "joint speed limits (servo: 6 rad/s)")
    qdd_max_radps2: Vec4 = param((40.0, 40.0, 40.0, 40.0), "rad/s^2", 0.0, 1000.0,
                                 "joint acceleration limits of generated trajectories")
    joint_servo_ids: tuple[int, int, int, int] = param((1, 2, 3, 4), "", 0, 253,
                                                       "bus id of the servo of joints 1..4")
    gripper_servo_id: int | None = param(None, "", 0, 253,
                                         "bus id of the gripper servo; null = no gripper servo")

    def check(self) -> list[str]:
        out = []
        norm = math.sqrt(sum(c * c for c in self.q_b0))
        if abs(norm - 1.0) > 1e-6:
            out.append(f"q_b0 must be a unit quaternion (norm {norm:.9f})")
        for i, (lo, hi) in enumerate(zip(self.q_min_rad, self.q_max_rad, strict=True)):
            if not lo < hi:
                out.append(f"joint {i + 1}: q_min_rad {lo} must be below q_max_rad {hi}")
        inertias = [*self.link_inertia_kgm2, self.gripper_inertia_kgm2]
        names = [f"link_inertia_kgm2[{i}]" for i in range(N_JOINTS)] + ["gripper_inertia_kgm2"]
        for name, six in zip(names, inertias, strict=True):
            problem = _inertia_problem(inertia_matrix(six))
            if problem:
                out.append(f"{name}: {problem}")
        ids = [*self.joint_servo_ids] + ([self.gripper_servo_id]
                                         if self.gripper_servo_id is not None else [])
        if len(set(ids)) != len(ids):
            out.append(f"servo ids must be distinct, got {ids}")
        return out

    @property
    def mass_kg(self) -> float:
        """Arm mass incl. gripper and payload."""
        return sum(self.link_mass_kg) + self.gripper_mass_kg + self.payload_kg

    @property
    def R_b0(self) -> np.ndarray:
        return quat_to_matrix(self.q_b0)


def inertia_matrix(six: Vec6) -> np.ndarray:
    ixx, iyy, izz, ixy, ixz, iyz = six
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def quat_to_matrix(q: tuple[float, float, float, float]) -> np.ndarray:
    """Rotation matrix of a w-first quaternion (normalised here, so 1e-6 slack is harmless)."""
    w, x, y, z = np.asarray(q, dtype=float) / math.sqrt(sum(c * c for c in q))
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _inertia_problem(inertia: np.ndarray) -> str:
    ev = np.linalg.eigvalsh(inertia)
    if ev[0] < 0.0:
        return f"not positive semi-definite (eigenvalues {ev.tolist()})"
    # principal moments of a real body obey the triangle inequality
    if ev[0] + ev[1] < ev[2] * (1 - 1e-9):
        return f"principal moments {ev.tolist()} violate the triangle inequality"
    return ""
