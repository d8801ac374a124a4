"""The pure, synchronous core: `Pipeline.step(t_ns, inputs) -> Outputs`.

It is handed the time and the messages that arrived since the last tick and returns what to send.
It never reads a clock, a socket or a file, never awaits, and draws no random numbers, so the
live service, the lockstep simulator and the log replay all drive exactly the same code.
Order inside a tick: estimator (predict on each IMU sample, update on mocap, in arrival order)
-> thrust model -> mode manager -> reference -> active controller -> outputs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from companion.config.params import CompanionConfig, Task
from companion.control.aerial import AerialController
from companion.control.arm import ArmController
from companion.control.torque_ff import TorqueFeedForward
from companion.dynamics.arm import ArmModel
from companion.dynamics.frames import qexp, qmul, qrotate, qrotate_inv, yaw_of
from companion.estimation.ekf import Ekf
from companion.estimation.thrust import ThrustModel
from companion.modes import manager as modes
from companion.msgs import (
    AttitudeSample,
    AttitudeSetpoint,
    ControlDebug,
    FcuStatus,
    Header,
    ImuSample,
    InputMsg,
    JointGoals,
    MocapPose,
    ModeEvent,
    ModeRequest,
    Outputs,
    ServoState,
    TickRecord,
)
from companion.reference.trajectory import RefSample, Trajectory

FAILSAFE_DESCENT_MPS = 0.3


class Pipeline:
    def __init__(self, cfg: CompanionConfig):
        self.cfg = cfg
        g = cfg.vehicle.gravity_mps2
        self.ekf = Ekf(cfg.ekf, g)
        self.arm_model = ArmModel(cfg.arm, g)
        self.arm = ArmController(cfg.arm_control, self.arm_model)
        self.thrust = ThrustModel(cfg.thrust, cfg.vehicle, self.total_mass_kg)
        self.aerial = AerialController(cfg.aerial, cfg.vehicle)
        self.torque_ff = TorqueFeedForward(cfg.px4, cfg.vehicle.rotor_max_thrust_n)
        self.task_index = -1
        self.modes = modes.ModeManager(cfg.require_offboard)
        self.trajectory: Trajectory | None = None
        self.mission_t0_ns: int | None = None
        self.tick = 0
        self.last_t_ns: int | None = None
        self.last_imu: ImuSample | None = None
        self.last_attitude: AttitudeSample | None = None
        self.last_servo: ServoState | None = None
        self.last_fcu: FcuStatus | None = None
        self.ignored = 0  # messages of a kind or body the core does not use
        self.ref_yaw = 0.0
        self._hold: RefSample | None = None
        self._thrust_imu_ns: int | None = None

    # ------------------------------------------------------------------------------ the tick
    def step(self, t_ns: int, inputs: Sequence[InputMsg]) -> Outputs:
        self.tick += 1
        dt = self.cfg.tick_period_ns * 1e-9 if self.last_t_ns is None else (
            (t_ns - self.last_t_ns) * 1e-9)
        self.last_t_ns = t_ns
        consumed = tuple((m.header.source, m.header.seq) for m in inputs)
        imu = [m for m in inputs if isinstance(m, ImuSample)]
        for msg in inputs:
            self._apply(msg)

        hdr = Header(stamp_ns=t_ns, recv_ns=t_ns, seq=self.tick, source="core")
        record = TickRecord(header=hdr, tick=self.tick, consumed=consumed)
        est = self.ekf.estimate(t_ns, hdr)
        requested = [self.modes.request(t_ns, m.request, m.reason) for m in inputs
                     if isinstance(m, ModeRequest)]
        event = self.modes.update(t_ns, est is not None and est.healthy, self.last_fcu)
        events: tuple[ModeEvent, ...] = tuple(e for e in (*requested, event) if e is not None)
        mode = self.modes.mode
        t_m = 0.0 if self.mission_t0_ns is None else (t_ns - self.mission_t0_ns) * 1e-9
        if est is None or mode in (modes.WAIT, modes.LANDING):
            return Outputs(setpoint=None, joint_goals=self._joint_goals(hdr, t_m), estimate=est,
                           debug=None, record=record, events=events)

        if mode == modes.AERIAL:
            self._learn_thrust(imu, est.bias_accel_b[2])
            if self.trajectory is None:  # the mission starts where the estimator finds us
                self.trajectory = Trajectory(self.cfg.mission, self.cfg.reference, est.p_w)
                self.mission_t0_ns = t_ns
                t_m = 0.0
        if mode == modes.READY:
            # hold where the estimator first found us, with no integrator winding up while PX4
            # is not yet (or no longer) flying our setpoints
            if self._hold is None or event is not None:
                self._hold = RefSample(est.p_w, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                                       self.ref_yaw if self.trajectory else yaw_of(est.q_wb), -1)
            ref = self._hold
            self.aerial.reset()
            self.torque_ff.reset()
        elif mode == modes.FAILSAFE:
            ref = RefSample(est.p_w, (0.0, 0.0, -FAILSAFE_DESCENT_MPS), (0.0, 0.0, 0.0),
                            self.ref_yaw, -1)
            if event:
                self.aerial.reset()
                self.arm.go(t_m, self.cfg.arm_control.failsafe_q_rad, self._q_now(t_m))
        else:
            ref = self.trajectory.sample(t_m)
            self.ref_yaw = ref.yaw
            if ref.task != self.task_index:
                self.task_index = ref.task
                self._start_task(self.cfg.mission[ref.task], t_m)

        f0_w, n0_b = self._arm_wrench(est, t_m)
        if self.cfg.aerial.compensate_arm:
            mass, arm_force_w = self.cfg.vehicle.mass_kg, f0_w
        else:  # the arm as a rigid mass: its weight, none of its dynamics
            mass, arm_force_w = self.total_mass_kg, (0.0, 0.0, 0.0)
        q_sp, thrust_n, force_w = self.aerial.update(dt, est.p_w, est.v_w, ref, mass,
                                                     arm_force_w)
        if self.cfg.aerial.compensate_arm and self.cfg.aerial.compensate_arm_torque:
            q_sp = qmul(q_sp, qexp(*self.torque_ff.update(dt, n0_b)))
        u = self.thrust.to_normalized(thrust_n)
        self.thrust.command(u, dt)
        setpoint = AttitudeSetpoint(header=hdr, q_wb=q_sp, thrust=u, thrust_n=thrust_n)
        debug = ControlDebug(header=hdr, mode=mode, p_ref_w=ref.p_w, v_ref_w=ref.v_w,
                             a_ref_w=ref.a_w, yaw_ref=ref.yaw, force_w=force_w,
                             arm_force_w=f0_w, arm_torque_b=n0_b,
                             hover_thrust=self.thrust.hover_thrust,
                             thrust_scale=self.thrust.scale)
        return Outputs(setpoint=setpoint, joint_goals=self._joint_goals(hdr, t_m), estimate=est,
                       debug=debug, record=record, events=events)

    # ------------------------------------------------------------------------------ the arm
    @property
    def total_mass_kg(self) -> float:
        """All up: chassis, arm, and what the gripper holds."""
        return self.cfg.vehicle.mass_kg + self.arm_model.mass_kg

    def _q_now(self, t_m: float) -> tuple[float, ...]:
        """Measured joint angles when the bus delivers them, else where the arm was sent."""
        s = self.last_servo
        return s.q if s is not None and len(s.q) == 4 else self.arm.ref(t_m).q

    def _arm_wrench(self, est, t_m: float):
        """Force (world) and torque (body, about the body origin) of the arm on the vehicle,
        eq. 13 with the vehicle's own motion: measured joints, the reference's q̈, the attitude
        and rates from the estimator, the acceleration the controller asked for last tick."""
        # a first-order servo trails a smooth reference by about its time constant
        jref = self.arm.ref(t_m - self.cfg.arm_control.servo_lag_s)
        s = self.last_servo
        if s is not None and len(s.q) == 4 and all(s.fresh):
            q, qd = s.q, s.qd
        else:
            q, qd = jref.q, jref.qd
        a = self.aerial.a_cmd_w
        a_app_b = qrotate_inv(est.q_wb, (a[0], a[1], a[2] + self.cfg.vehicle.gravity_mps2))
        f0_b, n0_b = self.arm_model.base_wrench_b(q, qd, jref.qdd, est.omega_b, (0.0, 0.0, 0.0),
                                                  a_app_b, at_body_origin=True)
        f0_w = qrotate(est.q_wb, (float(f0_b[0]), float(f0_b[1]), float(f0_b[2])))
        return f0_w, (float(n0_b[0]), float(n0_b[1]), float(n0_b[2]))

    def _start_task(self, task: Task, t_m: float) -> None:
        if task.arm_q_rad:
            self.arm.go(t_m, task.arm_q_rad, self._q_now(t_m))
        elif task.arm_tip_b_m:
            self.arm.go_tip_b(t_m, task.arm_tip_b_m, self._q_now(t_m))
        elif task.arm_tip_w_m:  # for the pose the task will hold: level, at target_w, yawed
            c, s = math.cos(math.radians(task.yaw_deg)), math.sin(math.radians(task.yaw_deg))
            d = [w - p for w, p in zip(task.arm_tip_w_m, task.target_w, strict=True)]
            p_b = (c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2])
            self.arm.go_tip_b(t_m, p_b, self._q_now(t_m))
        if task.gripper != "keep":
            self.arm.set_gripper(task.gripper == "close")
        if task.payload_kg >= 0.0:
            self.arm_model.set_payload(task.payload_kg)
            self.thrust.set_mass(self.total_mass_kg)

    def _joint_goals(self, hdr: Header, t_m: float) -> JointGoals:
        j = self.arm.ref(t_m)
        grip = self.arm.gripper if self.cfg.arm.gripper_servo_id is not None else None
        return JointGoals(header=hdr, q=j.q, qd=j.qd, gripper=grip)

    @property
    def mission_done(self) -> bool:
        if self.trajectory is None or self.last_t_ns is None:
            return False
        return (self.last_t_ns - self.mission_t0_ns) * 1e-9 >= self.trajectory.t_end

    # ------------------------------------------------------------------------------ inputs
    def _learn_thrust(self, imu: list[ImuSample], bias_z: float) -> None:
        """Free flight: each accelerometer sample tells the thrust scale (bias removed)."""
        for msg in imu:
            prev, self._thrust_imu_ns = self._thrust_imu_ns, msg.header.stamp_ns
            if prev is not None:
                self.thrust.update((msg.header.stamp_ns - prev) * 1e-9, msg.accel_b[2] - bias_z)

    def _apply(self, msg: InputMsg) -> None:
        if isinstance(msg, ImuSample):
            self.ekf.on_imu(msg)
            self.last_imu = msg
        elif isinstance(msg, MocapPose):
            if msg.body_id == self.cfg.ekf.mocap_body_id:
                self.ekf.on_mocap(msg)
            else:
                self.ignored += 1
        elif isinstance(msg, AttitudeSample):
            self.last_attitude = msg
        elif isinstance(msg, ServoState):
            self.last_servo = msg
        elif isinstance(msg, FcuStatus):
            self.last_fcu = msg
        elif isinstance(msg, ModeRequest):
            pass  # handled with the mode manager, after the estimator
        else:
            self.ignored += 1
