"""The pure, synchronous core: `Pipeline.step(t_ns, inputs) -> Outputs`.

It is handed the time and the messages that arrived since the last tick and returns what to send.
It never reads a clock, a socket or a file, never awaits, and draws no random numbers, so the
live service, the lockstep simulator and the log replay all drive exactly the same code.
Order inside a tick: estimator (predict on each IMU sample, update on mocap, in arrival order)
-> thrust model -> mode manager -> reference -> active controller -> outputs.
"""

from __future__ import annotations

from collections.abc import Sequence

from companion.config.params import CompanionConfig
from companion.control.aerial import AerialController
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
    MocapPose,
    ModeEvent,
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
        self.thrust = ThrustModel(cfg.thrust, cfg.vehicle)
        self.aerial = AerialController(cfg.aerial, cfg.vehicle)
        self.modes = modes.ModeManager()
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
        event = self.modes.update(t_ns, est is not None and est.healthy)
        events: tuple[ModeEvent, ...] = (event,) if event else ()
        mode = self.modes.mode
        if est is None or mode == modes.WAIT:
            return Outputs(setpoint=None, joint_goals=None, estimate=est, debug=None,
                           record=record, events=events)

        if mode == modes.AERIAL:
            self._learn_thrust(imu, est.bias_accel_b[2])
        if self.trajectory is None:  # the mission starts where the estimator finds us
            self.trajectory = Trajectory(self.cfg.mission, self.cfg.reference, est.p_w)
            self.mission_t0_ns = t_ns
        if mode == modes.FAILSAFE:
            ref = RefSample(est.p_w, (0.0, 0.0, -FAILSAFE_DESCENT_MPS), (0.0, 0.0, 0.0),
                            self.ref_yaw, -1)
            if event:
                self.aerial.reset()
        else:
            ref = self.trajectory.sample((t_ns - self.mission_t0_ns) * 1e-9)
            self.ref_yaw = ref.yaw
        q_sp, thrust_n, force_w = self.aerial.update(dt, est.p_w, est.v_w, ref)
        u = self.thrust.to_normalized(thrust_n)
        self.thrust.command(u, dt)
        setpoint = AttitudeSetpoint(header=hdr, q_wb=q_sp, thrust=u, thrust_n=thrust_n)
        debug = ControlDebug(header=hdr, mode=mode, p_ref_w=ref.p_w, v_ref_w=ref.v_w,
                             a_ref_w=ref.a_w, yaw_ref=ref.yaw, force_w=force_w,
                             arm_force_w=(0.0, 0.0, 0.0), hover_thrust=self.thrust.hover_thrust,
                             thrust_scale=self.thrust.scale)
        return Outputs(setpoint=setpoint, joint_goals=None, estimate=est, debug=debug,
                       record=record, events=events)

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
        else:
            self.ignored += 1
