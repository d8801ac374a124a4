"""The simulator realism profile (shared/design/sim-profile.md) as typed parameters.

`configs/sim/reference.yaml` holds the profile's values; scenarios may only add to it (planes,
initial state, scripted faults), never weaken it. Ranges are "nominal ± fraction": each seed draws
the truth once, uniformly within them (see `sim/truth.py`).
"""

from __future__ import annotations

from pathlib import Path

from companion.config.schema import config, items, load_file, param, section

Vec3 = tuple[float, float, float]
PROFILE_PATH = Path(__file__).resolve().parent.parent / "configs" / "sim" / "reference.yaml"


@config
class VehicleTruth:
    mass_kg: float = param(2.22, "kg", 0.5, 10.0, "nominal chassis mass without the arm")
    mass_frac: float = param(0.03, "", 0.0, 0.5, "truth = nominal x (1 +- frac)")
    inertia_kgm2: Vec3 = param((0.025, 0.025, 0.045), "kg m^2", 1e-4, 1.0, "chassis inertia")
    inertia_frac: float = param(0.10, "", 0.0, 0.5, "per-axis spread")
    com_offset_max_m: float = param(0.005, "m", 0.0, 0.05, "centre-of-mass offset, any direction")
    diagonal_m: float = param(0.330, "m", 0.1, 2.0, "diagonal wheelbase (motor to motor)")
    rotor_max_thrust_n: float = param(11.0, "N", 1.0, 50.0, "maximum thrust per rotor")
    kt_frac: float = param(0.03, "", 0.0, 0.3, "thrust coefficient spread per vehicle")
    battery_sag_frac: float = param(0.02, "", 0.0, 0.2, "thrust lost linearly over the sag time")
    battery_sag_time_s: float = param(300.0, "s", 1.0, 36000.0, "time over which the sag happens")
    motor_tau_s: float = param(0.030, "s", 0.001, 0.5, "motor time constant")
    motor_tau_frac: float = param(0.20, "", 0.0, 0.9, "motor time constant spread")
    yaw_moment_m: float = param(0.016, "m", 0.0, 0.1, "rotor drag torque per newton of thrust")
    rotor_drag_n_per_mps: float = param(0.3, "N/(m/s)", 0.0, 5.0, "horizontal rotor drag")
    rotor_drag_frac: float = param(0.30, "", 0.0, 0.9, "rotor drag spread")
    dist_sigma_n: float = param(0.1, "N", 0.0, 10.0, "Ornstein-Uhlenbeck disturbance, per axis")
    dist_tau_s: float = param(1.0, "s", 0.01, 100.0, "disturbance correlation time")
    gravity_mps2: float = param(9.80665, "m/s^2", 9.7, 9.9, "gravity")


@config
class FcuProfile:
    """PX4's attitude and rate loops and mixer, as the profile sets them."""

    att_p: Vec3 = param((6.5, 6.5, 2.8), "1/s", 0.0, 20.0, "MC_ROLL_P, MC_PITCH_P, MC_YAW_P")
    yaw_weight: float = param(0.4, "", 0.0, 1.0, "MC_YAW_WEIGHT (reduced-attitude priority)")
    rate_p: Vec3 = param((0.15, 0.15, 0.2), "", 0.0, 2.0, "MC_*RATE_P")
    rate_i: Vec3 = param((0.2, 0.2, 0.1), "", 0.0, 2.0, "MC_*RATE_I")
    rate_d: Vec3 = param((0.003, 0.003, 0.0), "", 0.0, 0.1, "MC_*RATE_D")
    rate_int_lim: float = param(0.3, "", 0.0, 1.0, "MC_*_INT_LIM")
    rate_max_dps: Vec3 = param((220.0, 220.0, 200.0), "deg/s", 1.0, 2000.0, "rate limits")
    loop_hz: float = param(400.0, "Hz", 50.0, 2000.0, "rate loop (IMU_GYRO_RATEMAX)")
    gyro_cutoff_hz: float = param(40.0, "Hz", 1.0, 500.0, "IMU_GYRO_CUTOFF (2nd order)")
    dgyro_cutoff_hz: float = param(20.0, "Hz", 1.0, 500.0, "IMU_DGYRO_CUTOFF")
    offboard_loss_s: float = param(1.0, "s", 0.1, 60.0, "COM_OF_LOSS_T")


@config
class ImuProfile:
    rate_hz: float = param(250.0, "Hz", 10.0, 2000.0, "HIGHRES_IMU rate")
    gyro_density: float = param(2.4e-4, "rad/s/sqrt(Hz)", 0.0, 1.0, "gyro white noise density")
    gyro_vibration: float = param(0.02, "rad/s", 0.0, 1.0, "gyro vibration (white, per sample)")
    accel_density: float = param(2e-3, "m/s^2/sqrt(Hz)", 0.0, 1.0, "accel noise density")
    accel_vibration: float = param(0.3, "m/s^2", 0.0, 5.0, "accel vibration per sample")
    gyro_bias_max_dps: float = param(0.5, "deg/s", 0.0, 10.0, "turn-on gyro bias per axis")
    accel_bias_max: float = param(0.05, "m/s^2", 0.0, 1.0, "turn-on accel bias per axis")
    gyro_bias_rw: float = param(1e-5, "rad/s^2/sqrt(Hz)", 0.0, 1.0, "gyro bias random walk")
    accel_bias_rw: float = param(1e-4, "m/s^3/sqrt(Hz)", 0.0, 1.0, "accel bias random walk")


@config
class AttitudeProfile:
    rate_hz: float = param(250.0, "Hz", 10.0, 2000.0, "ATTITUDE_QUATERNION rate")
    error_deg: float = param(0.3, "deg", 0.0, 10.0, "PX4 attitude error (slowly varying)")
    error_tau_s: float = param(5.0, "s", 0.1, 1000.0, "correlation time of that error")


@config
class MocapProfile:
    rate_hz: float = param(240.0, "Hz", 10.0, 2000.0, "rigid-body rate")
    pos_sigma_m: float = param(0.0002, "m", 0.0, 0.1, "position noise")
    att_sigma_deg: float = param(0.1, "deg", 0.0, 10.0, "orientation noise")
    latency_s: float = param(0.006, "s", 0.0, 0.5, "mean latency")
    jitter_s: float = param(0.001, "s", 0.0, 0.1, "latency jitter (uniform +-)")
    loss_frac: float = param(0.005, "", 0.0, 0.5, "frames lost at random")
    occlusion_s: float = param(0.2, "s", 0.0, 10.0, "duration of the per-minute occlusion")
    occlusions_per_min: float = param(1.0, "1/min", 0.0, 60.0, "occlusions per minute")
    scripted_occlusions: tuple[tuple[float, float], ...] = param(
        (), "s", 0.0, 3600.0, "extra occlusions a scenario scripts, (start, duration) each "
        "(failsafe scenarios; added to the profile's, never instead)")


@config
class LinkProfile:
    mavlink_latency_s: float = param(0.002, "s", 0.0, 0.5, "MAVLink latency each way")
    mavlink_jitter_s: float = param(0.001, "s", 0.0, 0.1, "latency jitter (uniform +-)")


@config
class ArmProfile:
    """Truth spreads of the arm and the servos' behaviour (profile: servo feedback row, arm mass
    and mount rows). The nominal arm itself is the companion's `ArmModelConfig`."""

    mass_frac: float = param(0.05, "", 0.0, 0.5,
                             "per-body mass spread (links 1..4 and the gripper), uniform +-")
    mount_offset_max_m: float = param(0.003, "m", 0.0, 0.05,
                                      "arm mount (S0) offset from nominal, any direction")
    servo_tau_s: float = param(0.020, "s", 0.001, 1.0, "servo position loop time constant")
    servo_speed_max_radps: float = param(6.0, "rad/s", 0.1, 50.0, "servo speed limit")
    servo_accel_max_radps2: float = param(
        0.0, "rad/s^2", 0.0, 1e5, "servo torque limit as a motor acceleration limit; 0 = none "
        "(the profile's pure first-order loop)")
    backlash_deg: float = param(0.3, "deg", 0.0, 5.0,
                                "backlash: dead band between the motor and the output shaft")
    encoder_ticks_per_rev: int = param(4096, "1/rev", 16, 1 << 20,
                                       "encoder resolution (12 bit: 0.088 deg per tick)")
    encoder_noise_ticks: int = param(1, "tick", 0, 100,
                                     "position reading noise, uniform integer within +-")
    bus_rate_hz: float = param(250.0, "Hz", 1.0, 2000.0, "servo feedback rate (bus cycle)")
    feedback_latency_s: float = param(0.001, "s", 0.0, 0.1,
                                      "servo reading to companion, mean latency")
    feedback_jitter_s: float = param(0.0005, "s", 0.0, 0.05, "latency jitter (uniform +-)")
    gripper_travel_s: float = param(0.3, "s", 0.01, 5.0,
                                    "gripper servo, fully open to fully closed; ESTIMATE")


@config
class GraspObject:
    """An object a scenario puts in the world for the gripper to pick up."""

    name: str = param("object", "", desc="label in the metrics")
    p_w: Vec3 = param((0.0, 0.0, 0.0), "m", -100.0, 100.0, "where its grasp point rests")
    mass_kg: float = param(0.03, "kg", 0.0, 2.0, "its mass")
    grasp_radius_m: float = param(0.015, "m", 0.001, 0.2,
                                  "the closing gripper takes it if the tip is this close")
    rest_height_m: float = param(0.06, "m", 0.0, 1.0,
                                 "its grasp point above its base (where it rests on a surface)")
    half_size_m: float = param(0.02, "m", 0.0, 1.0,
                               "half its footprint: resting on a face means this far inside")
    friction: float = param(0.5, "", 0.05, 2.0,
                            "friction against the surfaces it lands on (slope it stays on, "
                            "sliding on landing)")
    place_on: str = param("", "", desc="the plane the scenario wants it placed on (metrics: "
                          "object_on_box); empty: none")


@config
class ContactProfile:
    """The two passive wheels and the surfaces (profile: "Surfaces and contact"; paper III-B).

    The stiffness and damping are the simulator's, not the profile's: chosen so that the weight
    pressing sinks a wheel well under 1 mm and the vertical mode of a drop is at least critically
    damped (see sim/contact.py for the numbers)."""

    wheel_radius_m: float = param(0.17, "m", 0.01, 1.0, "passive wheel radius r_wh")
    wheel_inertia_kgm2: float = param(4e-4, "kg m^2", 1e-7, 1.0,
                                      "each wheel's inertia about its axle I_wh (eq. 10, 11)")
    half_track_m: float = param(0.24, "m", 0.01, 1.0, "half track l: wheel centres at +-l on y_b")
    axle_offset_b: Vec3 = param((0.0, 0.0, 0.0), "m", -0.5, 0.5,
                                "axle midpoint from the body origin, body FLU axes")
    rolling_friction: float = param(0.03, "", 0.0, 1.0, "nominal rolling friction mu_r (eq. 9)")
    rolling_friction_frac: float = param(0.30, "", 0.0, 0.9, "truth = nominal x (1 +- frac)")
    static_friction: float = param(0.6, "", 0.0, 5.0,
                                   "static friction limit mu_s: no lateral slip while "
                                   "|F_lat| <= mu_s F_n (eq. 12), sliding beyond")
    normal_stiffness_n_per_m: float = param(1.0e5, "N/m", 1e2, 1e8, "per wheel, along the normal")
    normal_damping_ns_per_m: float = param(750.0, "N s/m", 0.0, 1e6,
                                           "per wheel; >= sqrt(2 k m) for m <= 2.8 kg: the "
                                           "drop's vertical mode is at least critically damped")
    lateral_stiffness_n_per_m: float = param(5.0e4, "N/m", 1e2, 1e8,
                                             "per wheel, stick spring along the axle")
    lateral_damping_ns_per_m: float = param(250.0, "N s/m", 0.0, 1e6,
                                            "per wheel, along the axle while sticking")
    rolling_stiffness_n_per_m: float = param(
        5.0e4, "N/m", 1e2, 1e8, "per wheel, stick spring of the rim along the rolling direction "
        "(holds the wheel still where the rolling resistance stops it)")
    rolling_damping_ns_per_m: float = param(
        1.0e4, "N s/m", 1.0, 1e8, "per wheel, ties the rim speed to the hub speed (the no-slip "
        "rolling constraint, stiff: the wheel's spin is integrated implicitly)")
    max_depth_m: float = param(0.05, "m", 0.001, 1.0,
                               "a point deeper than this below a plane is behind it: no contact")
    tip_stiffness_n_per_m: float = param(1.0e3, "N/m", 1e2, 1e7,
                                         "tool tip (pen) normal stiffness: a spring-loaded pen "
                                         "holder, 1 N/mm; ESTIMATE")
    tip_damping_ns_per_m: float = param(100.0, "N s/m", 0.0, 1e5, "tool tip normal damping")
    tip_friction: float = param(0.3, "", 0.0, 5.0,
                                "tool tip Coulomb friction; ESTIMATE (felt pen on a whiteboard)")
    tip_tangent_damping_ns_per_m: float = param(
        100.0, "N s/m", 1.0, 1e5, "tool tip friction is viscous below mu F_n / this speed "
        "(regularised Coulomb; explicit, so bounded by the tip's effective mass)")


@config
class Plane:
    """A flat rectangle a scenario puts in the world. Frames as paper-notes.md: normal
    n = R_z(azimuth) R_y(inclination) e_z (out of the surface, toward the free side), in-plane
    axes u = R_z(az) R_y(incl) e_x (downhill when inclined) and v = R_z(az) e_y (horizontal)."""

    name: str = param("plane", "", desc="label in the contact info and the metrics")
    point_w: Vec3 = param((0.0, 0.0, 0.0), "m", -100.0, 100.0, "centre of the rectangle, world")
    inclination_deg: float = param(0.0, "deg", 0.0, 180.0,
                                   "gamma: 0 floor, 90 wall, 180 ceiling")
    azimuth_deg: float = param(0.0, "deg", -180.0, 180.0,
                               "heading of the normal's horizontal part about z_w")
    half_extent_m: tuple[float, float] = param((100.0, 100.0), "m", 0.0, 1000.0,
                                               "half sizes along u and v; contact ends beyond")


Windows = tuple[tuple[float, float], ...]


@config
class FaultProfile:
    """Faults a scenario scripts (`sim: {faults: {...}}`, or `--set sim.faults.KEY=...`), on top of
    the profile's random ones; none by default. Each is a list of (start, duration) windows in
    seconds of simulated time (`sim/faults.py` applies them). A dry run of a fault: e.g.
    `companion sim --set 'sim.faults.imu_stalls=[[5,0.5]]'`."""

    imu_stalls: Windows = param((), "s", 0.0, 3600.0, "the IMU stream stops (no HIGHRES_IMU "
                                "reaches the companion; PX4's own loops go on)")
    imu_corrupt: Windows = param((), "s", 0.0, 3600.0, "IMU samples carry a corrupt value")
    mocap_corrupt: Windows = param((), "s", 0.0, 3600.0, "mocap poses carry a corrupt value "
                                   "(flagged valid)")
    corrupt_value: str = param("nan", "", choices=("nan", "inf", "absurd"),
                               desc="what a corrupt sample holds: NaN, +inf, or a finite "
                               "absurdity (1e4 m, 1e3 m/s^2)")
    tick_stalls: Windows = param((), "s", 0.0, 3600.0, "the companion's host stalls: no tick "
                                 "runs; the next runs late, once (never a burst)")
    mhe_raises: Windows = param((), "s", 0.0, 3600.0, "every MHE solve raises")


@config
class SimProfile:
    physics_hz: float = param(1000.0, "Hz", 100.0, 10000.0, "fixed physics step")
    vehicle: VehicleTruth = section(VehicleTruth)
    fcu: FcuProfile = section(FcuProfile)
    imu: ImuProfile = section(ImuProfile)
    attitude: AttitudeProfile = section(AttitudeProfile)
    mocap: MocapProfile = section(MocapProfile)
    link: LinkProfile = section(LinkProfile)
    arm: ArmProfile = section(ArmProfile)
    contact: ContactProfile = section(ContactProfile)
    objects: tuple[GraspObject, ...] = items(GraspObject, desc="graspable objects (scenarios)")
    planes: tuple[Plane, ...] = items(Plane, desc="contact surfaces (scenarios)")
    faults: FaultProfile = section(FaultProfile)


def load_profile(path: str | Path = PROFILE_PATH, overrides: list[str] = ()) -> SimProfile:
    return load_file(SimProfile, path, list(overrides))
