"""The companion's parameters: the nominal model and every gain, with unit, bounds and meaning.

These are what the companion *believes*; the simulator's truth lives in `sim/profile.py` and is
never read from here. `companion check-config FILE` validates a file against this tree.
"""

from __future__ import annotations

from companion.config.live import LiveConfig
from companion.config.schema import config, items, param, section
from companion.control.arm import ArmControlConfig
from companion.control.terrestrial import TerrestrialConfig
from companion.control.tip import TipConfig
from companion.control.torque_ff import Px4LoopModel
from companion.dynamics.arm_params import ArmModelConfig
from companion.estimation.mhe.config import MheConfig
from companion.modes.contact import ContactConfig

Vec3 = tuple[float, float, float]


@config
class VehicleModel:
    mass_kg: float = param(2.22, "kg", 0.5, 10.0,
                           "chassis mass without the arm (paper: 2.4 kg all up)")
    inertia_kgm2: Vec3 = param((0.025, 0.025, 0.045), "kg m^2", 1e-4, 1.0,
                               "chassis inertia about the body axes")
    rotor_max_thrust_n: float = param(11.0, "N", 1.0, 50.0, "maximum thrust of one rotor")
    rotor_count: int = param(4, "", 4, 8, "number of rotors")
    gravity_mps2: float = param(9.80665, "m/s^2", 9.7, 9.9, "local gravity")

    @property
    def max_thrust_n(self) -> float:
        return self.rotor_max_thrust_n * self.rotor_count


@config
class EkfConfig:
    # Defaults tuned for the realism profile (docs: sim-profile.md): per-sample noise is the
    # vibration sigma combined with the white-noise density at 250 Hz, e.g. gyro
    # sqrt(0.02^2 + 2.4e-4^2 * 250) = 0.0204 rad/s, accel sqrt(0.3^2 + 2e-3^2 * 250) = 0.30 m/s^2.
    gyro_noise: float = param(0.021, "rad/s", 1e-5, 1.0,
                              "gyro white noise per sample incl. vibration (PX4 EKF2_GYR_NOISE)")
    accel_noise: float = param(0.31, "m/s^2", 1e-4, 5.0,
                               "accel white noise per sample incl. vibration (EKF2_ACC_NOISE)")
    gyro_bias_rw: float = param(2e-5, "rad/s^2/sqrt(Hz)", 0.0, 1.0, "gyro bias random walk")
    accel_bias_rw: float = param(2e-4, "m/s^3/sqrt(Hz)", 0.0, 1.0, "accel bias random walk")
    mocap_pos_std_m: float = param(0.00025, "m", 1e-5, 0.1, "mocap position noise")
    mocap_att_std_rad: float = param(0.002, "rad", 1e-5, 0.5, "mocap attitude noise (per axis)")
    init_vel_std_mps: float = param(0.5, "m/s", 1e-4, 10.0,
                                    "initial velocity uncertainty (velocity starts at 0)")
    init_gyro_bias_std: float = param(0.01, "rad/s", 0.0, 1.0, "initial gyro bias uncertainty")
    init_accel_bias_std: float = param(0.05, "m/s^2", 0.0, 2.0, "initial accel bias uncertainty")
    mocap_fuse_hz: float = param(120.0, "Hz", 0.0, 1000.0,
                                 "fuse mocap at most this often (0 = every frame): each fusion "
                                 "rewinds and replays the IMU, and half the 240 Hz frames give "
                                 "the same accuracy at half the cost")
    gate_sigma: float = param(5.0, "sigma", 1.0, 100.0, "innovation gate for mocap (test ratio)")
    history_s: float = param(0.1, "s", 0.01, 1.0,
                             "how far back a late mocap sample can be fused (rewind buffer)")
    latency_compensation: bool = param(True, "",
                                       desc="fuse mocap at its stamp (rewind and replay); off "
                                            "fuses it as if taken now (ablation only)")
    imu_gap_s: float = param(0.012, "s", 0.001, 1.0,
                             "an IMU interval longer than this is counted as a gap")
    max_extrapolation_s: float = param(0.05, "s", 0.0, 1.0,
                                       "estimate() extrapolates at most this far past the latest "
                                       "IMU sample; beyond it the estimate is unhealthy")
    mocap_timeout_s: float = param(0.5, "s", 0.01, 10.0,
                                   "no accepted mocap for this long: estimator unhealthy")
    max_pos_std_m: float = param(0.05, "m", 1e-4, 10.0,
                                 "position std above which the estimate is unhealthy")
    mocap_body_id: int = param(1, "", 0, 65535, "rigid body id of the vehicle in the mocap stream")


@config
class AerialConfig:
    """Cascaded position/velocity PID with reference feed-forward (paper IV-A)."""

    kp_pos: Vec3 = param((3.5, 3.5, 4.0), "1/s", 0.0, 20.0, "position -> velocity gain")
    ki_pos: Vec3 = param((0.0, 0.0, 0.0), "1/s^2", 0.0, 20.0, "position integral gain")
    kp_vel: Vec3 = param((6.0, 6.0, 8.0), "1/s", 0.0, 50.0, "velocity -> acceleration gain")
    ki_vel: Vec3 = param((10.0, 10.0, 10.0), "1/s^2", 0.0, 50.0, "velocity integral gain")
    kd_vel: Vec3 = param((0.0, 0.0, 0.0), "", 0.0, 5.0, "velocity derivative gain")
    vel_int_limit_mps2: float = param(2.0, "m/s^2", 0.0, 10.0,
                                      "clamp of the velocity integrator's acceleration")
    max_vel_mps: float = param(1.5, "m/s", 0.05, 10.0, "limit of the commanded velocity")
    max_accel_mps2: float = param(4.0, "m/s^2", 0.1, 20.0, "limit of the horizontal command")
    max_tilt_deg: float = param(30.0, "deg", 1.0, 60.0, "tilt limit of the attitude setpoint")
    att_lead_s: float = param(0.14, "s", 0.0, 1.0,
                              "lead on the horizontal force to cancel PX4's attitude lag "
                              "(about 1/MC_ROLL_P); 0 = off")
    att_lead2_s: float = param(0.04, "s", 0.0, 1.0,
                               "a second lead stage, for the rate loop and motor lag; 0 = off")
    att_lead_ratio: float = param(0.15, "", 0.05, 1.0,
                                  "pole/zero ratio of that lead (its high-frequency gain is 1/x)")
    rotor_drag_n_per_mps: float = param(0.3, "N/(m/s)", 0.0, 5.0,
                                        "nominal rotor drag compensated as feed-forward")
    compensate_arm: bool = param(True, "", desc="subtract the arm reaction force (eq. 14) and "
                                 "feed its torque forward (control/torque_ff.py); off: the arm "
                                 "is taken as a rigid mass")
    compensate_arm_torque: bool = param(True, "", desc="with compensate_arm: also the torque")


@config
class ThrustModelConfig:
    """Newtons <-> PX4's normalised thrust, with an online hover-thrust estimate."""

    hover_thrust_init: float = param(0.0, "", 0.0, 0.95,
                                     "initial hover thrust; 0 = from the nominal model")
    learn: bool = param(True, "", desc="learn the thrust scale online (as PX4's mc_hover_thrust)")
    process_noise: float = param(0.01, "1/sqrt(s)", 0.0, 1.0,
                                 "random walk of the thrust scale (battery sag, rotor wear)")
    accel_noise_mps2: float = param(0.6, "m/s^2", 0.01, 10.0,
                                    "vertical accel noise seen by the estimator")
    min_scale: float = param(0.7, "", 0.1, 1.0, "lowest thrust scale accepted")
    max_scale: float = param(1.3, "", 1.0, 3.0, "highest thrust scale accepted")
    min_thrust: float = param(0.05, "", 0.0, 0.5, "lowest normalised thrust sent in flight")
    max_thrust: float = param(0.9, "", 0.5, 1.0, "highest normalised thrust sent")


@config
class ReferenceConfig:
    max_speed_mps: float = param(0.6, "m/s", 0.01, 5.0, "speed limit of generated trajectories")
    max_accel_mps2: float = param(0.2, "m/s^2", 0.01, 10.0, "acceleration limit")


@config
class Task:
    """One step of a mission. kind: hover (hold `target_w` for `duration_s`), goto (straight line
    to `target_w`), circle (radius `radius_m` about `center_w` in the plane normal to `axis_w`)."""

    kind: str = param("hover", "", choices=("hover", "goto", "circle", "attach", "detach"),
                      desc="what to do; attach: fly to `target_w` (the contact point on "
                      "`surface`), approach along the normal until the wheels touch; detach: "
                      "back off along the normal to the approach standoff")
    target_w: Vec3 = param((0.0, 0.0, 1.0), "m", -100.0, 100.0, "goal position")
    yaw_deg: float = param(0.0, "deg", -360.0, 360.0, "yaw to hold")
    duration_s: float = param(0.0, "s", 0.0, 3600.0, "hold time (hover) or extra dwell at the end")
    center_w: Vec3 = param((0.0, 0.0, 1.0), "m", -100.0, 100.0, "circle centre")
    radius_m: float = param(0.15, "m", 0.0, 20.0, "circle radius")
    axis_w: Vec3 = param((0.0, 0.0, 1.0), "", -1.0, 1.0, "circle plane normal")
    speed_mps: float = param(0.0, "m/s", 0.0, 5.0, "cruise speed; 0 = the reference limit")
    turns: float = param(1.0, "", 0.0, 100.0, "circle turns")
    arm_q_rad: tuple[float, ...] = param((), "rad", -6.3, 6.3,
                                         "arm joint goal taken when the task starts (empty: keep)")
    arm_tip_b_m: tuple[float, ...] = param((), "m", -1.0, 1.0,
                                           "arm tip goal in the body frame, through the IK "
                                           "(empty: keep)")
    arm_tip_w_m: tuple[float, ...] = param((), "m", -100.0, 100.0,
                                           "arm tip goal in the world, through the IK for the "
                                           "task's own pose (target_w, level, yaw_deg)")
    gripper: str = param("keep", "", choices=("keep", "open", "close"),
                         desc="gripper command when the task starts")
    payload_kg: float = param(-1.0, "kg", -1.0, 1.0,
                              "mass now held in the gripper (e.g. after a grasp); -1: keep")
    surface: str = param("", "", desc="name of the surface (`surfaces`) the task works on: "
                         "attach/detach, and a drawing task's pen")
    tip: bool = param(False, "", desc="the task's path is the tool tip's (a pen drawing on "
                      "`surface`: a circle or arc, or with goto a line from `center_w` to "
                      "`target_w`); the vehicle's path and the arm's share follow from it")


@config
class SurfaceConfig:
    """A flat surface the companion knows of (issue 5: told; the MHE estimates the inclination).
    Frames as the simulator's planes: outward normal n = R_z(azimuth) R_y(inclination) e_z."""

    name: str = param("surface", "", desc="what tasks call it")
    point_w: Vec3 = param((0.0, 0.0, 0.0), "m", -100.0, 100.0, "a point on the surface, world")
    inclination_deg: float = param(0.0, "deg", 0.0, 90.0,
                                   "gamma: 0 floor, 90 wall (a prior when not known)")
    inclination_known: bool = param(True, "", desc="false: the inclination above is only a "
                                    "prior; on the surface the MHE's estimate replaces it once "
                                    "converged (issue 6)")
    azimuth_deg: float = param(0.0, "deg", -180.0, 180.0,
                               "heading of the normal's horizontal part about z_w")


@config
class LogConfig:
    chunk_size_bytes: int = param(262144, "B", 4096, 64 * 1024 * 1024, "MCAP chunk size")
    flush_period_s: float = param(1.0, "s", 0.05, 10.0, "at most this much data lost on a crash")
    compression: str = param("zstd", "", choices=("zstd", "lz4", "none"), desc="chunk compression")
    rotate_size_bytes: int = param(0, "B", 0, 1 << 40, "start a new file (NAME.0001.mcap, ...) "
                                   "once one reaches this size; 0: never")
    rotate_period_s: float = param(0.0, "s", 0.0, 1e6, "start a new file after this much log "
                                   "time; 0: never")
    min_free_bytes: int = param(64 << 20, "B", 0, 1 << 40, "finish the file and stop logging "
                                "(loudly) when the disk has less free space than this")


@config
class CompanionConfig:
    tick_hz: float = param(250.0, "Hz", 50.0, 1000.0, "control tick rate")
    require_offboard: bool = param(False, "", desc="fly the mission only while PX4 reports "
                                   "offboard and armed (live and HIL: true)")
    vehicle: VehicleModel = section(VehicleModel, "nominal vehicle model")
    arm: ArmModelConfig = section(ArmModelConfig, "arm model (D-H, inertial parameters)")
    arm_control: ArmControlConfig = section(ArmControlConfig, "arm motion and safe poses")
    px4: Px4LoopModel = section(Px4LoopModel, "PX4's loops as the companion assumes them")
    ekf: EkfConfig = section(EkfConfig, "state estimator")
    aerial: AerialConfig = section(AerialConfig, "aerial-mode controller")
    thrust: ThrustModelConfig = section(ThrustModelConfig, "thrust model")
    reference: ReferenceConfig = section(ReferenceConfig, "trajectory limits")
    terrestrial: TerrestrialConfig = section(TerrestrialConfig, "terrestrial-mode controller")
    contact: ContactConfig = section(ContactConfig, "approach, contact detection, detach")
    tip: TipConfig = section(TipConfig, "whole-body tool-tip tracking (drawing)")
    mhe: MheConfig = section(MheConfig, "contact-force MHE (paper IV-C)")
    mhe_every_ticks: int = param(5, "", 1, 100, "the MHE solves every this many ticks while "
                                 "on or near a surface; its solution is used from the next tick")
    surfaces: tuple[SurfaceConfig, ...] = items(SurfaceConfig, desc="known surfaces")
    mission: tuple[Task, ...] = items(Task, desc="the tasks to fly, in order")
    log: LogConfig = section(LogConfig, "MCAP log")
    live: LiveConfig = section(LiveConfig, "the live service's links and lifecycle")

    @property
    def tick_period_ns(self) -> int:
        return round(1e9 / self.tick_hz)
