"""The pure, synchronous core: `Pipeline.step(t_ns, inputs) -> Outputs`.

It is handed the time and the messages that arrived since the last tick and returns what to send.
It never reads a clock, a socket or a file, never awaits, and draws no random numbers, so the
live service, the lockstep simulator and the log replay all drive exactly the same code.
Order inside a tick: estimator (predict on each IMU sample, update on mocap, in arrival order)
-> contact-force MHE (near a surface) -> contact monitor -> mode manager -> mission (tasks
planned as they start) -> reference -> arm wrench and tip tracking -> active controller (aerial
or terrestrial) -> thrust model -> outputs.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

from companion.config.params import CompanionConfig, Task
from companion.config.schema import ConfigError
from companion.control.aerial import AerialController
from companion.control.arm import ArmController
from companion.control.terrestrial import TerrestrialController
from companion.control.tip import TipTracker
from companion.control.torque_ff import TorqueFeedForward
from companion.core.guard import Diagnostics, admit, joint_goals_ok, setpoint_ok
from companion.core.missions import parse_tasks
from companion.dynamics.arm import ArmModel
from companion.dynamics.frames import qexp, qmul, qrotate, qrotate_inv, yaw_of
from companion.dynamics.rolling import Surface
from companion.estimation.ekf import Ekf
from companion.estimation.mhe import ContactMhe, MheSolution
from companion.estimation.thrust import ThrustModel
from companion.modes import manager as modes
from companion.modes.contact import ContactMonitor
from companion.modes.pause import RESUME, Pause, Ramp, refuses_resume
from companion.msgs import (
    AttitudeSample,
    AttitudeSetpoint,
    ControlDebug,
    FcuStatus,
    Header,
    ImuSample,
    InputMsg,
    JointGoals,
    MissionCommand,
    MocapPose,
    ModeEvent,
    ModeRequest,
    Outputs,
    ServoState,
    TickRecord,
)
from companion.reference.mission import KnownSurface, Mission, MissionSample
from companion.reference.trajectory import RefSample

FAILSAFE_DESCENT_MPS = 0.3
_ZERO = (0.0, 0.0, 0.0)
_NAN3 = (math.nan,) * 3


_MISSION_PAUSED = (modes.READY, modes.FAILSAFE)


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
        self.terrestrial = TerrestrialController(cfg.terrestrial, cfg.vehicle)
        self.tip = TipTracker(cfg.tip, self.arm_model, cfg.tick_period_ns * 1e-9)
        tc = cfg.terrestrial
        self.contact = ContactMonitor(cfg.contact, tc.wheel_radius_m, tc.half_track_m)
        self.modes = modes.ModeManager(cfg.require_offboard)
        self.mission = Mission(cfg)  # one naming an unknown surface is refused here, at start
        self.mission_t0_ns: int | None = None
        self._surface_attached: KnownSurface | None = None
        self._entered: ModeEvent | None = None  # the last mode change
        self._short_since: int | None = None  # the terrestrial x_r force has fallen short since
        self._thrust_n = 0.0  # last tick's commanded thrust and arm force, for the force balance
        self._arm_force_w: tuple[float, float, float] = _ZERO
        self._pressing_n = 0.0  # the normal force the terrestrial controller presses with
        # the contact-force MHE, solved in the tick every `mhe_every_ticks` near a surface; a
        # solution is used from the next tick on (a fixed latency: runs stay reproducible)
        self.mhe = ContactMhe(cfg.mhe, cfg.vehicle.mass_kg, g)
        self.mhe_solution: MheSolution | None = None
        self._mhe_next: MheSolution | None = None
        self._mocap: list[MocapPose] = []
        self.mhe_failures = 0
        self._adopted_std = math.inf  # the inclination std of the surface adopted last
        # surfaces the companion is not told the inclination of (asked every tick on a surface)
        self._unknown_incl = frozenset(s.name for s in cfg.surfaces if not s.inclination_known)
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
        self.diags = Diagnostics()  # what the core noticed, logged as /out/diag
        self._imu_stale = False
        self._last_sp: AttitudeSetpoint | None = None  # the last setpoint that passed the guard
        self._last_jg: JointGoals | None = None
        self._commands = False  # this tick's inputs hold a mode request or mission command
        self._pause: Pause | None = None  # what the current hold interrupted (modes/pause.py)
        self._ramp: Ramp | None = None  # a resumed task's clock coming up to speed
        self._healthy = False  # the last tick's estimate was healthy

    # ------------------------------------------------------------------------------ the tick
    def step(self, t_ns: int, inputs: Sequence[InputMsg]) -> Outputs:
        self.tick += 1
        dt = self.cfg.tick_period_ns * 1e-9 if self.last_t_ns is None else (
            (t_ns - self.last_t_ns) * 1e-9)
        if self.mission_t0_ns is not None and self.modes.mode in _MISSION_PAUSED:
            # not flying the mission (PX4 out of offboard, the link down; the estimator's
            # failsafe): its clock stops, so it resumes where it was, not ahead
            self.mission_t0_ns += t_ns - self.last_t_ns
        self.last_t_ns = t_ns
        consumed = tuple([(m.header.source, m.header.seq) for m in inputs])
        inputs = admit(t_ns, inputs, self.diags)  # non-finite or absurd: counted, logged
        imu = [m for m in inputs if isinstance(m, ImuSample)]
        self._commands = False  # set by _apply on a mode request or a mission command
        for msg in inputs:
            self._apply(msg)
        commands = self._commands

        hdr = Header.make(stamp_ns=t_ns, recv_ns=t_ns, seq=self.tick, source="core")
        record = TickRecord.make(header=hdr, tick=self.tick, consumed=consumed)
        est = self.ekf.estimate(t_ns, hdr)
        healthy = est is not None and est.healthy
        self._healthy = healthy
        self._watch_imu(t_ns)
        t_m = 0.0 if self.mission_t0_ns is None else (t_ns - self.mission_t0_ns) * 1e-9
        events: list[ModeEvent] = [] if not commands else [
            e for e in (self.modes.request(t_ns, m.request, m.reason)
                        for m in inputs if isinstance(m, ModeRequest) and m.request != RESUME)
            if e is not None]
        for ev in events:
            self._mark_pause(ev)
        self._run_mhe(est)
        surf = self._surface
        touch = None
        if est is not None and surf is not None:
            touch = self.contact.update(t_ns, dt, est.p_w, est.q_wb, surf.n_w, surf.point_w,
                                        self._specific_force_b(est), self.cfg.vehicle.mass_kg,
                                        self._thrust_n, self._arm_force_w,
                                        # settling, the push lags the pitch into the plan
                                        self._pressing_n if self.modes.mode == modes.TERRESTRIAL
                                        else 0.0,
                                        geometry_ok=healthy,
                                        gap_slack_m=0.0 if self._surface_trusted(surf)
                                        else self.cfg.contact.prior_gap_slack_m)
        self._note(events, self.modes.update(
            t_ns, healthy, self.last_fcu, in_contact=touch is not None and touch.in_contact,
            thrust_exhausted=self._exhausted(t_ns), settle_s=self.cfg.contact.settle_s))
        for m in inputs if commands else ():
            if isinstance(m, MissionCommand):
                self._take_mission(t_ns, t_m, est, healthy, m, events)
            elif isinstance(m, ModeRequest) and m.request == RESUME:
                self._resume(t_ns, t_m, est, healthy, m, events)
        if est is None or self.modes.mode in (modes.WAIT, modes.LANDING):
            return self._outputs(hdr, None, self._joint_goals(hdr, t_m), est, None, record,
                                 events)
        if self.modes.mode == modes.AERIAL:
            task = self.mission.task
            if task is None or not task.tip:  # free flight only: a pen pushes back
                self._learn_thrust(imu, est.bias_accel_b[2])
            if self.mission_t0_ns is None:  # the mission starts where the estimator finds us
                self.mission_t0_ns = t_ns
                t_m = 0.0
                self._next_task(t_m, est.p_w, events)
        s_ramp = self._ramp_clock(t_m)
        sample = self._sequence(t_ns, t_m, est, events)
        if (s_ramp < 1.0 and sample is not None and self._ramp is not None
                and sample.task == self._ramp.task):
            sample = self._ramped(sample, s_ramp)
        mode = self.modes.mode
        ref, tip = self._reference(mode, est, sample, t_m, events)

        f0_w, n0_b = self._arm_wrench(est, t_m)
        arm_only_w = f0_w  # the force balance counts the pen's push as the surface's
        tip_goal_b = tip_ref = _NAN3
        if tip is not None and mode in (modes.AERIAL, modes.TERRESTRIAL):
            tip_ref = tip[0] if sample.drawing else tip_ref
            f0_w, n0_b, tip_goal_b = self._track_tip(t_m, est, ref, sample, f0_w, n0_b)
        if self.cfg.aerial.compensate_arm:
            mass, arm_force_w = self.cfg.vehicle.mass_kg, f0_w
        else:  # the arm as a rigid mass: its weight, none of its dynamics
            mass, arm_force_w = self.total_mass_kg, (0.0, 0.0, 0.0)
        info = None
        if mode in modes.ON_SURFACE:
            # drawing: the pen's drag must not slide the wheels; an unknown surface:
            # pressed hard enough for the MHE to read it
            press = self.cfg.tip.drawing_normal_force_n if sample.drawing else 0.0
            if not self._known_inclination(surf.name):
                press = max(press, self.cfg.contact.unknown_press_n)
            q_sp, thrust_n, info = self.terrestrial.update(
                dt, est.p_w, est.v_w, est.q_wb, ref, surf.surface, arm_force_w, n0_b, mass,
                press, est.omega_b)
            force_w, torque_b = info.force_w, info.arm_torque_ff_b
            self._pressing_n = info.normal_force_n
            thrust_n = self._thrust_on_surface(thrust_n, est.q_wb, info)
            self._shortfall(t_ns, info.shortfall_n)
        else:
            q_sp, thrust_n, force_w = self.aerial.update(dt, est.p_w, est.v_w, ref, mass,
                                                         arm_force_w)
            torque_b, self._pressing_n = n0_b, 0.0
        if self.cfg.aerial.compensate_arm and self.cfg.aerial.compensate_arm_torque:
            ox, oy, oz = self.torque_ff.update(dt, torque_b)
            q_sp = qmul(q_sp, qexp(ox, oy, oz))
        u = self.thrust.to_normalized(thrust_n)
        self.thrust.command(u, dt)
        self._thrust_n, self._arm_force_w = self.thrust.to_newtons(u), arm_only_w
        setpoint = AttitudeSetpoint.make(header=hdr, q_wb=q_sp, thrust=u, thrust_n=thrust_n)
        if self._imu_stale:  # the loop above ran on a frozen estimate: not that
            setpoint = self._blind_setpoint(hdr, mode)
        nan = math.nan
        incl, conf, force_n = self._mhe_debug()
        debug = ControlDebug.make(
            header=hdr, mode=mode, p_ref_w=ref.p_w, v_ref_w=ref.v_w, a_ref_w=ref.a_w,
            yaw_ref=ref.yaw, force_w=force_w, arm_force_w=f0_w, arm_torque_b=n0_b,
            hover_thrust=self.thrust.hover_thrust, thrust_scale=self.thrust.scale,
            tip_ref_w=tip_ref, tip_goal_b=tip_goal_b,
            rim_gap_m=touch.gap_m if touch else nan, contact_push_n=touch.push_n if touch else nan,
            normal_force_n=info.normal_force_n if info else nan,
            heading_rad=info.alpha_rad if info else nan,
            heading_sp_rad=info.alpha_sp_rad if info else nan,
            thrust_shortfall_n=info.shortfall_n if info else nan,
            # by name, through `make` (a class call would pack the arguments into a dict)
            inclination_est_rad=incl, inclination_conf=conf, contact_force_est_n=force_n)
        return self._outputs(hdr, setpoint, self._joint_goals(hdr, t_m), est, debug, record,
                             events)

    # ------------------------------------------------------------------------------ the mission
    def _note(self, events: list[ModeEvent], ev: ModeEvent | None) -> None:
        """Keep a mode event; a mode's entry resets what must start afresh in it."""
        if ev is None:
            return
        events.append(ev)
        self._mark_pause(ev)
        if ev.mode in (modes.CONTACT, modes.FAILSAFE_ATTACHED):
            self.terrestrial.reset()
            self.torque_ff.reset()
        if ev.mode == modes.FAILSAFE_HOLD or (ev.mode in modes.FLYING
                                              and ev.previous in modes.ON_SURFACE):
            self.aerial.reset()
            self.torque_ff.reset()
        self._entered = ev
        self._hold = None

    def _request(self, t_ns: int, events: list[ModeEvent], what: str, reason: str = "") -> None:
        self._note(events, self.modes.request(t_ns, what, reason))

    def _next_task(self, t_m: float, p_w, events: list[ModeEvent]) -> None:
        task = self.mission.start_next(t_m, p_w)
        if task is None:
            return
        self._start_task(task, t_m)
        if task.kind == "attach":
            self._request(self.last_t_ns, events, "attach",
                          f"task {self.mission.index}: attach to {task.surface}")
            self._surface_attached = self.mission.surface_of()
        elif task.kind == "detach":
            self._request(self.last_t_ns, events, "detach",
                          f"task {self.mission.index}: detach from {task.surface}")
        if task.kind == "attach":
            self.contact.reset()

    def _sequence(self, t_ns: int, t_m: float, est, events: list[ModeEvent]):
        """Advance the mission on its tasks' ends: time, or the contact the modes report."""
        m = self.mission
        if self.mission_t0_ns is None:
            return None
        mode = self.modes.mode
        if mode == modes.FAILSAFE_HOLD:
            return m.sample(t_m)
        task = m.task
        s = m.sample(t_m)
        if task is not None and task.kind == "attach":
            if mode == modes.TERRESTRIAL:  # settled on the surface: plan from here
                self._next_task(t_m, est.p_w, events)
                return m.sample(t_m)
            timeout = m.t0 + m.t_end + self.cfg.contact.approach_timeout_s
            if mode == modes.APPROACH and t_m >= timeout:
                self._request(t_ns, events, "attach_failed")
            return s
        if task is not None and task.kind == "detach" and s.task_over and mode == modes.DETACH:
            self._request(t_ns, events, "detached", "backed off the surface")
        if s.task_over and not m.done and mode not in (modes.CONTACT, modes.FAILSAFE_ATTACHED,
                                                       modes.DETACH):
            self._next_task(t_m, m.end_w, events)
            s = m.sample(t_m)
        return s

    def _reference(self, mode: str, est, sample, t_m: float, events):
        """The vehicle's reference for the mode, and the tip's on a drawing task."""
        if mode == modes.READY:
            # hold where the estimator first found us, with no integrator winding up while PX4
            # is not yet (or no longer) flying our setpoints
            if self._hold is None:
                self._hold = RefSample(est.p_w, _ZERO, _ZERO,
                                       self.ref_yaw if self.mission_t0_ns is not None
                                       else yaw_of(est.q_wb), -1)
            self.aerial.reset()
            self.torque_ff.reset()
            return self._hold, None
        if mode == modes.FAILSAFE:
            if self._hold is None:  # on entry
                self._hold = est.p_w
                self.aerial.reset()
                self.arm.go(t_m, self.cfg.arm_control.failsafe_q_rad, self._q_now(t_m))
            return RefSample(est.p_w, (0.0, 0.0, -FAILSAFE_DESCENT_MPS), _ZERO,
                             self.ref_yaw, -1), None
        if mode == modes.FAILSAFE_ATTACHED:  # the estimate drifts: no position to hold
            return RefSample(est.p_w, _ZERO, _ZERO, self.ref_yaw, -1), None
        if mode in (modes.FAILSAFE_HOLD, modes.CONTACT):
            if self._hold is None:  # on entry: where we are (clear of the surface if off it)
                p = est.p_w
                surf = self._surface_attached
                if mode == modes.FAILSAFE_HOLD:
                    if surf is not None:
                        p = tuple(p[i] + self.cfg.contact.standoff_m * surf.n_w[i]
                                  for i in range(3))
                    self.arm.go(t_m, self.cfg.arm_control.failsafe_q_rad, self._q_now(t_m))
                self._hold = RefSample(p, _ZERO, _ZERO, self.ref_yaw, -1)
            return self._hold, None
        self.ref_yaw = sample.ref.yaw
        return sample.ref, sample.tip

    @property
    def _surface(self):
        """The surface the vehicle works on now: the task's, or the one it is attached to."""
        if self.modes.mode in modes.ON_SURFACE or self.modes.mode in (
                modes.DETACH, modes.FAILSAFE_HOLD):
            return self._surface_attached
        return self.mission.surface_of()

    # ------------------------------------------------------------------------------ the MHE
    def _run_mhe(self, est) -> None:
        """Near a surface: one node per mocap pose, a solve every `mhe_every_ticks`, the
        previous tick's solution released; an estimated surface replaces its prior once the
        MHE has converged on it. Elsewhere the MHE is reset."""
        poses, self._mocap = self._mocap, []
        if self._mhe_next is not None:  # last tick's solve, released now; else the last good
            self.mhe_solution, self._mhe_next = self._mhe_next, None
        near = self.modes.mode in (modes.APPROACH, *modes.ON_SURFACE, modes.DETACH)
        if est is None or not near:
            if self.mhe.buf.n:
                self.mhe.reset()
                self._adopted_std = math.inf
            self.mhe_solution = None
            return
        u = self.thrust.to_newtons(self.thrust.u_lagged)
        for m in poses:
            if m.valid:  # a lost frame carries no position (the sim's is zeros)
                self.mhe.push(m.header.stamp_ns, m.p_w, est.q_wb, u, self._arm_force_w)
        if self.tick % self.cfg.mhe_every_ticks or self.mhe.buf.n == 0:
            return
        try:
            sol = self.mhe.solve()
        except Exception as e:  # noqa: BLE001 -- a failed solve must never take the tick down
            self.mhe_failures += 1
            self.diags.note(self.last_t_ns, "mhe_failed", "mhe",
                            f"solve raised {type(e).__name__}: {e}; last good estimate kept")
            return
        if not sol.ok:
            self.mhe_failures += 1
            self.diags.note(self.last_t_ns, "mhe_failed", "mhe",
                            "no solution (iteration limit or infeasible); last good estimate "
                            "kept")
            return
        self._mhe_next = sol
        self._adopt_surface(sol)

    def _adopt_surface(self, sol: MheSolution) -> None:
        """An estimated surface replaces its prior (or the last estimate). While settling on it
        after contact: once converged (the MHE's force normal averages over the settle). While
        rolling, the force alone is tilted by degrees (the pen's and the wheels' friction at
        ~10 N of pressing), so the estimate is only replaced by one of smaller std that the
        contact's plane fit improves (geometry.py, not in the paper), or by the first converged
        one if the settle had none (a wall pressed lightly on a wrong prior): the controller's
        K(gamma), |F|(gamma), theta_d, the tip tracker and the next tasks follow it."""
        surf = self._surface_attached
        mode = self.modes.mode
        if surf is None or not sol.converged or self._known_inclination(surf.name):
            return
        better_rolling = (mode == modes.TERRESTRIAL and sol.inclination_std_rad < self._adopted_std
                          and (math.isfinite(sol.plane_span_m) or self._adopted_std == math.inf))
        if mode != modes.CONTACT and not better_rolling:
            return
        self._adopted_std = sol.inclination_std_rad
        n = sol.normal_w
        if n[2] < 0.0:  # a wall estimated a fraction past vertical: surfaces do not overhang
            h = math.hypot(n[0], n[1])
            n = (n[0] / h, n[1] / h, 0.0)
        est = KnownSurface(surf.name, surf.point_w, Surface.from_normal(n))
        self._surface_attached = est
        self.mission.surfaces[surf.name] = est  # the next tasks are planned on it

    def _surface_trusted(self, surf: KnownSurface) -> bool:
        """Told, or estimated by the MHE (a prior plane places the gap within centimetres)."""
        return self._known_inclination(surf.name) or self.mission.surfaces[surf.name] is not \
            self.mission.priors[surf.name]

    def _known_inclination(self, name: str) -> bool:
        return name not in self._unknown_incl

    def _mhe_debug(self) -> tuple[float, float, float]:
        """(inclination_est_rad, inclination_conf, contact_force_est_n): NaN without a
        solution, as ControlDebug's defaults."""
        sol = self.mhe_solution
        if sol is None:
            return math.nan, math.nan, math.nan
        return (sol.inclination_rad, 1.0 if sol.converged else sol.confidence,
                math.sqrt(sum(f * f for f in sol.force_w)))

    def _exhausted(self, t_ns: int) -> bool:
        return (self._short_since is not None and
                t_ns - self._short_since >= self.cfg.contact.shortfall_s * 1e9)

    def _shortfall(self, t_ns: int, shortfall_n: float) -> None:
        if shortfall_n > self.cfg.contact.shortfall_n and self.modes.mode == modes.TERRESTRIAL:
            if self._short_since is None:
                self._short_since = t_ns
        else:
            self._short_since = None

    def _thrust_on_surface(self, thrust_n: float, q_wb, info) -> float:
        """Eqs. 18-19 give the thrust for the pitch they ask for; PX4 takes ~0.15 s to pitch
        there. Meanwhile the planned magnitude along the body z the vehicle has *now* would
        give the wrong x_r force (a heading change on a wall raises F_n by tens of newtons and
        the pitch by tens of degrees: the surplus drives the vehicle up the wall). The x_r
        force is what moves it, and the surface takes any surplus along the normal, so the
        thrust is set for the planned F_x along the present z_b, within the cap; the pressing
        catches up with the pitch."""
        z_b = qrotate(q_wb, (0.0, 0.0, 1.0))
        x_r = tuple(info.force_w[i] - info.force_r[2] * self._surface_attached.n_w[i]
                    for i in range(3))
        f_x = info.force_r[0]
        along = sum(z_b[i] * x_r[i] for i in range(3)) / f_x if abs(f_x) > 1e-6 else 0.0
        if along <= 0.2:  # z_b nearly normal to the surface: x_r needs little thrust
            return thrust_n
        return min(max(0.0, f_x / along), self.terrestrial.u_max)

    def _specific_force_b(self, est):
        a = self.last_imu.accel_b if self.last_imu is not None else (0.0, 0.0, 0.0)
        b = est.bias_accel_b
        return (a[0] - b[0], a[1] - b[1], a[2] - b[2])

    def _track_tip(self, t_m: float, est, ref, sample, f0_w, n0_b):
        """Arm goals that put the pen on the figure for the estimated vehicle, and the pen's
        push fed to the vehicle's controllers with the arm's reaction."""
        tc = self.cfg.tip
        ahead = self.mission.sample(t_m + tc.lead_s).tip or sample.tip
        n = sample.surface.n_w
        if tc.correct:
            goal = self.tip.update(est.p_w, est.v_w, est.q_wb, est.omega_b, ahead[0], n,
                                   self._q_now(t_m), ref.p_w)
        else:  # the vehicle's reference in place of its estimate: the arm does not correct
            goal = self.tip.update(ref.p_w, ref.v_w, est.q_wb, (0.0, 0.0, 0.0), ahead[0], n,
                                   self._q_now(t_m), ref.p_w)
        self.arm.stream(t_m, goal.q)
        f = tc.pen_force_n
        pen_w = (f * n[0], f * n[1], f * n[2])
        pen_b = qrotate_inv(est.q_wb, pen_w)
        r = goal.p_b
        n_pen = (r[1] * pen_b[2] - r[2] * pen_b[1], r[2] * pen_b[0] - r[0] * pen_b[2],
                 r[0] * pen_b[1] - r[1] * pen_b[0])
        return ((f0_w[0] + pen_w[0], f0_w[1] + pen_w[1], f0_w[2] + pen_w[2]),
                (n0_b[0] + n_pen[0], n0_b[1] + n_pen[1], n0_b[2] + n_pen[2]), goal.p_b)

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
        fx, fy, fz, nx, ny, nz = self.arm_model.wrench_b_origin(q, qd, jref.qdd, est.omega_b,
                                                                _ZERO, a_app_b)
        return qrotate(est.q_wb, (fx, fy, fz)), (nx, ny, nz)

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
        return JointGoals.make(header=hdr, q=j.q, qd=j.qd, gripper=grip)

    @property
    def task_index(self) -> int:
        return self.mission.index

    @property
    def mission_done(self) -> bool:
        """Flown to its end. A hold (FAILSAFE_HOLD) is not an end: it waits for the ground to
        send a mission (the live service lands after `live.hold_wait_s`), see `holding`."""
        return self.mission_t0_ns is not None and self.mission.done

    @property
    def resume_refusal(self) -> str | None:
        """Why a ground `resume` would be refused after the last tick (None: it would be
        taken), for the ground link to answer with (the core checks it again)."""
        return refuses_resume(self.modes.mode, self._pause, self._healthy,
                              self.mission_t0_ns is not None)

    @property
    def holding(self) -> bool:
        """In FAILSAFE_HOLD: the mission abandoned, holding clear of any surface."""
        return self.modes.mode == modes.FAILSAFE_HOLD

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
                self._mocap.append(msg)
            else:
                self.ignored += 1
        elif isinstance(msg, AttitudeSample):
            self.last_attitude = msg
        elif isinstance(msg, ServoState):
            self.last_servo = msg
        elif isinstance(msg, FcuStatus):
            self.last_fcu = msg
        elif isinstance(msg, ModeRequest | MissionCommand):
            self._commands = True  # handled with the mode manager, after the estimator
        else:
            self.ignored += 1

    # ------------------------------------------------------------------------------ faults
    def _outputs(self, hdr: Header, sp, jg, est, debug, record, events) -> Outputs:
        """The tick's outputs through the exit guard: nothing non-finite or out of range goes
        to PX4 or the servos (the last good command is repeated instead, and it is logged)."""
        if sp is not None:
            if setpoint_ok(sp):
                self._last_sp = sp
            else:
                self.diags.note(hdr.stamp_ns, "output_guarded", "setpoint",
                                f"refused q_wb={list(sp.q_wb)} thrust={sp.thrust}")
                sp = self._level_setpoint(hdr)
        if jg is not None:
            last = self._last_jg  # the same (immutable) reference as last tick's passed
            if (last is not None and jg.q is last.q and jg.qd is last.qd
                    and jg.gripper == last.gripper) or joint_goals_ok(jg):
                self._last_jg = jg
            else:
                self.diags.note(hdr.stamp_ns, "output_guarded", "joint_goals",
                                f"refused q={list(jg.q)}")
                last = self._last_jg
                jg = None if last is None else JointGoals(header=hdr, q=last.q,
                                                          qd=(0.0,) * len(last.q),
                                                          gripper=last.gripper)
        return Outputs.make(setpoint=sp, joint_goals=jg, estimate=est, debug=debug,
                            record=record, events=tuple(events), diagnostics=self.diags.take())

    def _watch_imu(self, t_ns: int) -> None:
        """An IMU stall: the EKF cannot predict, its estimate freezes (and is flagged
        unhealthy), so no loop may be closed on it: see `_blind_setpoint`."""
        stale = self.ekf.imu_stale(t_ns)
        if stale == self._imu_stale:
            return
        self._imu_stale = stale
        if stale:
            self.diags.note(t_ns, "imu_stale", "px4.imu", "no IMU sample for more than "
                            f"{self.cfg.ekf.max_extrapolation_s:.3g} s: estimate frozen, "
                            "flying blind (in the air level at the hover thrust, on a surface "
                            "the last setpoint)", always=True)
        else:
            self.aerial.reset()  # its integrators ran on the frozen estimate
            self.diags.note(t_ns, "imu_back", "px4.imu", "IMU samples again (after a gap of "
                            "over 0.2 s the estimator restarts from the next mocap pose)",
                            always=True)

    def _blind_setpoint(self, hdr: Header, mode: str) -> AttitudeSetpoint:
        """Without the IMU the companion knows neither its attitude rates nor its velocity, but
        PX4's attitude loop runs on its own IMU. In the air: level at the reference's yaw and
        the learnt hover thrust (ask for no acceleration, rather than for a correction computed
        from a frozen state; PX4 falls back on its own failsafe if the setpoints stop). On a
        surface: the last good setpoint, pressing and holding still on the wheels' friction."""
        if mode in modes.ON_SURFACE and self._last_sp is not None:
            last = self._last_sp
            return AttitudeSetpoint(header=hdr, q_wb=last.q_wb, thrust=last.thrust,
                                    thrust_n=last.thrust_n)
        return self._level_setpoint(hdr)

    def _level_setpoint(self, hdr: Header) -> AttitudeSetpoint:
        u = min(max(self.thrust.hover_thrust, 0.0), 1.0)
        h = 0.5 * self.ref_yaw
        return AttitudeSetpoint(header=hdr, q_wb=(math.cos(h), 0.0, 0.0, math.sin(h)), thrust=u,
                                thrust_n=self.thrust.to_newtons(u))

    # ------------------------------------------------------------------------------ ground
    def _take_mission(self, t_ns: int, t_m: float, est, healthy: bool, cmd: MissionCommand,
                      events: list[ModeEvent]) -> None:
        """A ground mission: parsed and checked again (the link's envelope check is not the
        core's only defence), taken only in a mode where starting a mission is safe, and
        started from where the vehicle is. The outcome is logged as a diagnostic."""
        mode = self.modes.mode
        why = modes.refuses_mission(mode, started=self.mission_t0_ns is not None)
        if why is None and not healthy:
            why = "the estimator is not healthy"
        tasks = None
        if why is None:
            tasks, why = parse_tasks(cmd.tasks)
        mission = None
        if why is None:
            try:
                if cmd.append and mode != modes.FAILSAFE_HOLD:  # a hold abandoned the old one
                    mission = self.mission.extended(tasks)
                else:
                    mission = Mission(dataclasses.replace(self.cfg, mission=tasks))
                    mission.surfaces.update(self.mission.surfaces)  # what the MHE learnt
            except ConfigError as e:
                why = "; ".join(e.problems)
        cid = f" {cmd.command_id!r}" if cmd.command_id else ""
        if why is not None:
            self.diags.note(t_ns, "mission_rejected", cmd.header.source,
                            f"mission{cid} refused: {why}", always=True)
            return
        was_done = self.mission.done
        self.mission = mission
        if not cmd.append or mode == modes.FAILSAFE_HOLD:  # a resumed task replaced
            self._ramp = None
        # flying: a new mission starts from here, now; appended tasks start now if the old
        # mission was over, else when the task being flown ends
        if self.mission_t0_ns is not None and (not cmd.append or was_done
                                               or mode == modes.FAILSAFE_HOLD):
            if mode == modes.FAILSAFE_HOLD:
                self._request(t_ns, events, "mission", f"ground mission{cid} accepted")
            self._next_task(t_m, est.p_w, events)
        self.diags.note(t_ns, "mission_accepted", cmd.header.source,
                        f"mission{cid}: {len(tasks)} task(s) "
                        f"{'appended' if cmd.append else 'replace the mission'} in {mode}",
                        always=True)

    # ------------------------------------------------------------------------------ resume
    def _mark_pause(self, ev: ModeEvent) -> None:
        """Entering failsafe_hold: keep what it interrupts (a ground `resume` continues from
        there); leaving it, by any way, forgets it."""
        if ev.mode != modes.FAILSAFE_HOLD:
            if ev.previous == modes.FAILSAFE_HOLD:
                self._pause = None
            return
        t0 = self.mission_t0_ns
        t_m = 0.0 if t0 is None else (ev.header.stamp_ns - t0) * 1e-9
        mv, surf = self.arm.move, self._surface_attached
        self._ramp = None
        self._pause = Pause(
            tau_s=t_m - self.mission.t0, previous=ev.previous, task=self.mission.index,
            mission_done=t0 is None or self.mission.done,
            arm_goal=tuple(mv.q1) if mv is not None else self.arm.ref(t_m).q,
            surface=surf.name if surf is not None and ev.previous != modes.AERIAL else "")

    def _resume(self, t_ns: int, t_m: float, est, healthy: bool, req: ModeRequest,
                events: list[ModeEvent]) -> None:
        """A ground `resume` in a hold: checked again here (the link checked the last tick's
        state), then the mission continued as `modes/pause.py` says. Logged as a diagnostic."""
        p = self._pause
        why = refuses_resume(self.modes.mode, p, healthy, self.mission_t0_ns is not None)
        if why is not None:
            self.diags.note(t_ns, "resume_rejected", req.header.source,
                            f"resume refused: {why}", always=True)
            return
        reason = req.reason or "resume requested from the ground"
        m = self.mission
        self.arm.go(t_m, p.arm_goal, self._q_now(t_m))  # back from the hold's safe pose
        if p.previous == modes.AERIAL:
            what = f"task {p.task} ({m.task.kind}) from where it stopped"
            self._request(t_ns, events, RESUME, f"{reason}: {what}")
            m.t0 = t_m - p.tau_s  # the task's clock set back by the hold
            v = m.sample(t_m).ref.v_w
            ramp_s = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) / (
                self.cfg.reference.max_accel_mps2)
            if ramp_s > 1e-3:
                self._ramp = Ramp(t_m, p.tau_s, ramp_s, m.index)
        elif p.previous == modes.APPROACH:
            what = f"the attach (task {p.task}) again from the hold"
            self._request(t_ns, events, RESUME, f"{reason}: {what}")
            m.index = p.task - 1
            self._next_task(t_m, est.p_w, events)
        else:  # detach: the hold point is clear of the surface already
            what = f"the detach (task {p.task}) done, held clear of the surface: the next task"
            self._request(t_ns, events, RESUME, f"{reason}: {what}")
            self._next_task(t_m, est.p_w, events)
        self.diags.note(t_ns, "resume_accepted", req.header.source,
                        f"resumed after a hold of {p.previous}: {what}", always=True)

    def _ramp_clock(self, t_m: float) -> float:
        """Set a resumed task's clock on its ramp; the ramp's rate s (1.0: none)."""
        r = self._ramp
        if r is None:
            return 1.0
        if self.mission.index != r.task:  # the task ended (or was replaced) meanwhile
            self._ramp = None
            return 1.0
        tau, s, over = r.tau(t_m)
        if over:
            self.mission.t0 = r.t_r - r.tau_p + 0.5 * r.T  # at full rate from here on
            self._ramp = None
            return 1.0
        self.mission.t0 = t_m - tau
        return s

    def _ramped(self, sample: MissionSample, s: float) -> MissionSample:
        r = self._ramp
        ref = sample.ref
        _p, v, a = r.scale((ref.p_w, ref.v_w, ref.a_w), s)
        return MissionSample.make(RefSample.make(ref.p_w, v, a, ref.yaw, ref.task),
                                  None if sample.tip is None else r.scale(sample.tip, s),
                                  sample.drawing, sample.task, sample.surface,
                                  sample.task_over)
