"""Messages: the contract between the pure core and everything around it.

Every message is a frozen, slotted, keyword-only dataclass with a `Header`. SI units everywhere,
the frame in the field name (`p_w`: position in world, `q_wb`: body-to-world quaternion, w first,
`omega_b`: body rates in the body frame). World is z up, body is x forward, y left, z along thrust.
`None` means "not commanded" / "not available".

Vectors are tuples of floats, not numpy arrays: they are immutable, hashable, compare exactly and
serialise to JSON without loss (orjson writes the shortest round-tripping repr of every float),
which is what makes logs deterministic and replay bit exact.
"""

from __future__ import annotations

from dataclasses import field

from companion.core.frozen import frozen_slots

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]  # w, x, y, z

_msg = frozen_slots(kw_only=True)
NAN = float("nan")


@_msg
class Header:
    stamp_ns: int  # when the quantity was sampled (sensor time, on our clock)
    recv_ns: int  # when it reached the companion
    seq: int  # per-source counter
    source: str  # e.g. "px4.imu", "mocap", "servo", "mhe", "core"


# ---------------------------------------------------------------- inputs (sources -> core)
@_msg
class ImuSample:
    """PX4 HIGHRES_IMU, already converted to FLU body axes."""

    header: Header
    gyro_b: Vec3  # rad/s
    accel_b: Vec3  # specific force, m/s^2 (reads +g on z when level and still)


@_msg
class AttitudeSample:
    """PX4's own attitude estimate (ATTITUDE_QUATERNION), FLU body -> ENU world."""

    header: Header
    q_wb: Quat
    omega_b: Vec3  # rad/s


@_msg
class MocapPose:
    """One rigid body from the motion-capture system, world z up."""

    header: Header
    body_id: int
    p_w: Vec3  # m
    q_wb: Quat
    valid: bool  # tracking valid flag of the mocap system


@_msg
class ServoState:
    """Arm joint feedback from the servo bus (joint order of the arm model)."""

    header: Header
    q: tuple[float, ...]  # rad
    qd: tuple[float, ...]  # rad/s
    fresh: tuple[bool, ...]  # per joint: the reading came from this cycle


@_msg
class FcuStatus:
    """PX4 heartbeat / status summary."""

    header: Header
    armed: bool
    offboard: bool
    link_ok: bool
    battery_v: float | None = None


@_msg
class ModeRequest:
    """An operator's or the service's request to the mode manager (e.g. "land": PX4 takes over
    the descent and the companion stops flying the mission)."""

    header: Header
    request: str  # "land"
    reason: str = ""


@_msg
class MissionCommand:
    """Mission tasks from the ground (already checked against the flight envelope by the link):
    replace the rest of the mission, or append to it. Each task is the JSON text of a config
    `Task` (companion.config.params; the contract does not import it, it pulls in the arm
    model): the core parses and bounds-checks it again, and takes the mission only in a mode
    where a new mission is safe to start (`companion/modes/manager.py`, `accepts_mission`)."""

    header: Header
    tasks: tuple[str, ...]  # one JSON object per task, keys as in a config's `mission:` list
    append: bool = False
    command_id: str = ""


# ---------------------------------------------------------------- outputs (core -> sinks)
@_msg
class AttitudeSetpoint:
    """What the companion sends to PX4: attitude + normalised collective thrust."""

    header: Header
    q_wb: Quat  # desired body -> world attitude (FLU -> ENU; the PX4 adapter converts)
    thrust: float  # normalised collective thrust command in [0, 1]
    thrust_n: float  # the collective thrust in newtons this command is meant to produce


@_msg
class JointGoals:
    header: Header
    q: tuple[float, ...]  # rad, arm joints 1..4
    qd: tuple[float, ...]  # rad/s of the reference (feed-forward; 0 at rest)
    gripper: float | None = None  # rad; None: no gripper servo


@_msg
class StateEstimate:
    """EKF output at the tick time (latency-compensated)."""

    header: Header
    p_w: Vec3
    v_w: Vec3
    q_wb: Quat
    omega_b: Vec3
    bias_gyro_b: Vec3
    bias_accel_b: Vec3
    pos_std_m: float  # sqrt of the largest position variance
    healthy: bool
    mocap_age_s: float  # time since the last accepted mocap sample


@_msg
class ControlDebug:
    """What the active controller wanted: the reference and the force it asked for."""

    header: Header
    mode: str
    p_ref_w: Vec3
    v_ref_w: Vec3
    a_ref_w: Vec3
    yaw_ref: float  # rad
    force_w: Vec3  # desired total rotor force in world, N
    arm_force_w: Vec3  # force of the arm on the vehicle (eq. 13, ^0f_0 in world), N
    arm_torque_b: Vec3  # torque of the arm on the vehicle about the body origin, body axes, N m
    hover_thrust: float  # learnt normalised hover thrust
    thrust_scale: float  # learnt newtons-per-unit-thrust correction (1.0 = nominal map)
    tip_ref_w: Vec3 = (NAN, NAN, NAN)  # the pen's reference on a drawing task, m (else NaN)
    tip_goal_b: Vec3 = (NAN, NAN, NAN)  # tip target sent to the arm, body frame, m
    rim_gap_m: float = NAN  # the wheel rims' distance from the task's surface (estimate), m
    contact_push_n: float = NAN  # the surface's push along its normal, force balance, N
    normal_force_n: float = NAN  # terrestrial: the normal force the controller plans, N
    heading_rad: float = NAN  # terrestrial: heading on the surface (alpha), rad
    heading_sp_rad: float = NAN  # terrestrial: its setpoint (eq. 17), rad
    thrust_shortfall_n: float = NAN  # terrestrial: x_r force it could not produce, N
    inclination_est_rad: float = NAN  # the MHE's surface inclination (NaN: no solution), rad
    inclination_conf: float = NAN  # its confidence, 0..1 (1 once converged)
    contact_force_est_n: float = NAN  # |F| of the MHE's contact force, N


@_msg
class ModeEvent:
    header: Header
    previous: str
    mode: str
    reason: str


@_msg
class Diagnostic:
    """Something the core noticed that is not a mode change: an input it refused (non-finite or
    absurd values), an output it would not send, the IMU going stale and back, an MHE solve
    that failed, a ground mission taken or refused. Logged, so the log says what happened."""

    header: Header
    kind: str  # e.g. "input_rejected", "imu_stale", "mission_rejected"
    source: str  # whose: the input's header.source, "mhe", "ground", "core"
    detail: str
    count: int  # how many of this kind from this source so far (this one included)


@_msg
class ServiceEvent:
    """The live service's own record of a fault around the core (a tick overrun, the previous
    run's log recovered at startup): not a pipeline output, so replay does not compare it."""

    header: Header
    kind: str  # "tick_overrun", "log_recovered", ...
    detail: str
    count: int


@_msg
class TickRecord:
    """Which inputs a tick consumed, so that a replay can hand it exactly the same ones."""

    header: Header
    tick: int
    consumed: tuple[tuple[str, int], ...]  # (source, seq) in the order they were applied


@_msg
class Outputs:
    """Everything one `Pipeline.step` returns."""

    setpoint: AttitudeSetpoint | None
    joint_goals: JointGoals | None
    estimate: StateEstimate | None
    debug: ControlDebug | None
    record: TickRecord
    events: tuple[ModeEvent, ...] = field(default=())
    diagnostics: tuple[Diagnostic, ...] = field(default=())


InputMsg = (ImuSample | AttitudeSample | MocapPose | ServoState | FcuStatus | ModeRequest
            | MissionCommand)

#: topic of every message type in the log
TOPIC = {
    ImuSample: "/in/imu",
    AttitudeSample: "/in/attitude",
    MocapPose: "/in/mocap",
    ServoState: "/in/servo",
    FcuStatus: "/in/fcu_status",
    ModeRequest: "/in/mode_request",
    MissionCommand: "/in/mission",
    AttitudeSetpoint: "/out/setpoint",
    JointGoals: "/out/joint_goals",
    StateEstimate: "/out/estimate",
    ControlDebug: "/out/control",
    ModeEvent: "/out/mode_event",
    Diagnostic: "/out/diag",
    TickRecord: "/tick",
    ServiceEvent: "/service/event",
}
