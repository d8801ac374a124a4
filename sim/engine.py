"""The lockstep engine: physics at a fixed step, the companion's `Pipeline.step` at its tick, no
wall clock anywhere in the loop, so a scenario and a seed give the same run bit for bit.

Per physics step at time t: sensors due at t sample the truth and post their messages (with
their modelled arrival time) to the mailbox; a tick due at t drains what has arrived and steps
the pipeline; setpoints travel the MAVLink latency to the FCU; the FCU's rate loop runs when due;
then the plant integrates to t + dt. The companion sees only the sensor messages and its own
nominal parameters; the truth is read only by the recorder that feeds the metrics.
"""

from __future__ import annotations

import gc
import heapq
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields

import numpy as np

from companion.core.mailbox import Mailbox
from companion.core.pipeline import Pipeline
from companion.dynamics.frames import qrotate, rotmat
from companion.msgs import Header, InputMsg, Outputs, ServiceEvent
from sim.arm import SimArm
from sim.contact import Contact
from sim.faults import Faults
from sim.fcu import Fcu
from sim.noise import Normals, Uniforms
from sim.scenario import Scenario
from sim.sensors import Imu, Link, Mocap, Px4Attitude
from sim.truth import Truth, draw_truth
from sim.vehicle import Vehicle
from sim.world import Grasp

ARM_HZ = 250.0


@dataclass
class Trace:
    """Per-tick record of truth, estimate and reference, for metrics and plots."""

    t: list[float] = field(default_factory=list)
    p_true: list[tuple] = field(default_factory=list)
    v_true: list[tuple] = field(default_factory=list)
    q_true: list[tuple] = field(default_factory=list)
    p_est: list[tuple] = field(default_factory=list)
    v_est: list[tuple] = field(default_factory=list)
    q_est: list[tuple] = field(default_factory=list)
    p_ref: list[tuple] = field(default_factory=list)
    mode: list[str] = field(default_factory=list)
    thrust_scale: list[float] = field(default_factory=list)
    tip_true: list[tuple] = field(default_factory=list)  # the pen's tip, truth
    tip_ref: list[tuple] = field(default_factory=list)  # its reference on a drawing task
    task: list[int] = field(default_factory=list)
    pen_force_n: list[float] = field(default_factory=list)  # the surface's push on the pen
    incl_est: list[float] = field(default_factory=list)  # the MHE's inclination, rad
    incl_conf: list[float] = field(default_factory=list)
    arm_speed: list[float] = field(default_factory=list)  # fastest joint, truth, rad/s

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in self.__dict__.items() if k != "mode"}




@dataclass
class RunResult:
    scenario: Scenario
    seed: int
    truth: Truth
    trace: Trace
    occlusions_s: list[tuple[float, float]]
    events: list
    wall_s: float
    tick_compute_ns: list[int]
    fcu_failsafe: bool
    counters: dict
    objects: list = field(default_factory=list)


class LockstepSim:
    def __init__(self, scenario: Scenario, seed: int,
                 log: Callable[[object, int], None] | None = None,
                 commands: Sequence[InputMsg] = ()):
        """`commands`: ground commands (mode requests, missions), each handed to the core at
        its `recv_ns` through the mailbox, as the live service's ground link does."""
        self.sc = scenario
        self.seed = seed
        self.log = log
        prof = scenario.profile
        ss = np.random.SeedSequence(seed)
        r_truth, r_veh, r_imu, r_att, r_mocap, r_link, r_fcu, r_arm, r_contact = (
            np.random.default_rng(s) for s in ss.spawn(9))
        self.truth = draw_truth(prof, r_truth)
        comp = scenario.companion
        g = prof.vehicle.gravity_mps2
        self.arm = SimArm(comp.arm, prof.arm, r_arm, g, q0=comp.arm_control.start_q_rad,
                          vehicle_com_b=self.truth.com_b)
        self.arm.attach_payload(comp.arm.payload_kg)  # what the gripper holds at start
        self.objects = [Grasp(o, prof.planes, g) for o in prof.objects]
        self.contact = Contact.from_profile(prof, self.truth, r_contact)  # wheels on the planes
        ac = comp.arm_control
        self._grip_open, self._grip_closed = ac.gripper_open, ac.gripper_closed
        st = scenario.header.start
        self.vehicle = Vehicle(self.truth, prof.vehicle, Normals(r_veh), st.p_w,
                               math.radians(st.yaw_deg), carried_kg=self.arm.mass_kg)
        link = Link(prof.link, Uniforms(r_link))
        self.link = link
        self.imu = Imu(prof.imu, self.truth, Normals(r_imu), link)
        self.att = Px4Attitude(prof.attitude, Normals(r_att), link)
        self.mocap = Mocap(prof.mocap, Normals(r_mocap), Uniforms(r_mocap),
                           scenario.header.duration_s, scenario.companion.ekf.mocap_body_id)
        hover = (self.truth.mass_kg + self.arm.mass_kg) * g / (4 * self.truth.rotor_max_thrust_n)
        self.fcu = Fcu(prof.fcu, hover)
        self._fcu_noise = Normals(r_fcu)
        self._fcu_sigma = self.imu.g_sigma
        self.pipeline = Pipeline(scenario.companion)
        self.mailbox = Mailbox()
        for msg in commands:  # the mailbox holds each back until its arrival time
            self.mailbox.put(msg)
        self.faults = Faults(prof.faults)  # scripted by the scenario; none by default
        self.faults.wrap_mhe(self.pipeline.mhe, lambda: self.pipeline.last_t_ns)
        self.tick_overruns = 0
        self.tip_b = self.arm.tip_b()
        self.pen_force_n = 0.0

    def run(self) -> RunResult:
        sc, prof = self.sc, self.sc.profile
        dt_ns = round(1e9 / prof.physics_hz)
        dt = dt_ns * 1e-9
        n_steps = round(sc.header.duration_s * 1e9 / dt_ns)
        tick_ns = sc.companion.tick_period_ns
        fcu_period = 1e9 / prof.fcu.loop_hz
        veh, fcu, imu, att, mocap, arm = (self.vehicle, self.fcu, self.imu, self.att, self.mocap,
                                          self.arm)
        veh_x = veh._x  # the vehicle's state array, read by the FCU's kernel
        veh_step, u_motors = veh.step, fcu.u  # (fcu.u: the array the FCU writes in place)
        bus_ns = arm.latency_ns
        # the arm (servo loops of 20 ms, its wrench through pinocchio) at the servo bus rate,
        # 250 Hz, is ample: a quarter of the cost at the physics rate
        arm_every = max(1, round(prof.physics_hz / ARM_HZ))
        arm_dt = arm_every * dt
        contact, has_planes = self.contact, bool(prof.planes)
        arm_f, arm_t = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        # the tool tip in body axes at the arm's rate, and its rate: the pen touches the planes
        # at the physics rate (a stiff contact), carried rigidly by the position-servoed arm
        self.tip_b = tip_b = arm.tip_b()
        tip_bd = (0.0, 0.0, 0.0)
        com = self.truth.com_b
        pipe, box, log, link = self.pipeline, self.mailbox, self.log, self.link
        fnoise, fsig = self._fcu_noise, self._fcu_sigma
        # sensor phases: IMU and attitude half a step after the tick grid, like a free-running FCU
        next_imu = imu.period_ns // 2
        next_att = att.period_ns // 2
        next_servo = arm.period_ns // 2
        next_tick = 0
        next_mocap = mocap.next_ns
        next_fcu = 0.0
        pending: list[tuple[int, int, object]] = []  # (arrival, n, setpoint) to the FCU
        n_sp = 0
        trace = Trace()
        rows: list[tuple] = []  # the trace by ticks, filled into `trace` after the run
        events = []
        compute: list[int] = []
        clock = time.perf_counter_ns
        faults = self.faults if self.faults.any else None
        objects = self.objects
        wall0 = time.perf_counter()
        # the collector paused for the run, as the replay does: the loop makes no garbage
        # cycles of note, and generation-0 passes over its growing trace cost a few per cent
        gc_was = gc.isenabled()
        gc.disable()
        try:
            for k in range(n_steps):
                t = k * dt_ns
                if t >= next_imu:
                    m = imu.sample(t, veh)
                    if faults is not None:
                        m = faults.imu(m)
                    if m is not None:
                        box.put(m)
                    next_imu += imu.period_ns
                if t >= next_att:
                    box.put(att.sample(t, veh))
                    next_att += att.period_ns
                if t >= next_mocap:
                    m = mocap.sample(t, veh)
                    next_mocap = mocap.next_ns
                    if m is not None:
                        box.put(m if faults is None else faults.mocap(m))
                if t >= next_servo:
                    box.put(arm.sample(t))
                    next_servo += arm.period_ns
                if t >= next_tick and not (faults is not None and faults.tick_stalled(t)):
                    inputs = box.drain(t)
                    c0 = clock()
                    out = pipe.step(t, inputs)
                    compute.append(clock() - c0)
                    if log is not None:
                        for msg in inputs:
                            log(msg, msg.header.recv_ns)
                        _log_outputs(log, out, t)
                    if out.joint_goals is not None:  # written on the bus's next cycle
                        jg = out.joint_goals
                        arm.set_goals(jg.q, (t + bus_ns) * 1e-9)
                        if jg.gripper is not None:
                            closed = abs(jg.gripper - self._grip_closed) < abs(
                                jg.gripper - self._grip_open)
                            arm.set_gripper(closed, (t + bus_ns) * 1e-9)
                    if objects:
                        tip = arm.tip_w(veh.body_origin_w(), rotmat(veh.q))
                        for obj in objects:
                            obj.update(t * 1e-9, tip, arm.gripper_closed, arm)
                    if out.setpoint is not None:
                        n_sp += 1
                        heapq.heappush(pending, (t + link.delay_ns(), n_sp, out.setpoint))
                    events.extend(out.events)
                    self._record(rows, t, out)
                    next_tick += tick_ns
                    if next_tick <= t:  # the host stalled: count it, restart the schedule from now
                        self._overrun(t, t - next_tick + tick_ns, log)
                        next_tick = t + tick_ns
                while pending and pending[0][0] <= t:
                    sp = heapq.heappop(pending)[2]
                    fcu.set_setpoint(sp.q_wb, sp.thrust, t * 1e-9)
                if t >= next_fcu:
                    n0, n1, n2 = fnoise.take(3)  # the same draws as three calls, in one
                    # fcu.update(t, att.q_est(veh), veh.w + fsig * n), from the state array
                    fcu.update_plant(t * 1e-9, veh_x, att._q_err, fsig, n0, n1, n2)
                    next_fcu += fcu_period
                if k % arm_every == 0:
                    arm_f, arm_t = arm.step_q(arm_dt, veh.q, veh.w, veh.domega_b,
                                              veh.specific_force_b)
                    if has_planes:
                        prev, tip_b = tip_b, arm.tip_b()
                        tip_bd = tuple((a - b) / arm_dt for a, b in zip(tip_b, prev, strict=True))
                        self.tip_b = tip_b
                    else:  # the arm's is the only external wrench: set when it changes
                        veh.ext_force_w, veh.ext_torque_b = arm_f, arm_t
                if has_planes:
                    cf, ct, _wheels = contact.step_forces(veh.p, veh.v, veh.q, veh.w)
                    pf_w, pt_b = self._pen(tip_b, tip_bd, com)
                    veh.ext_force_w = (arm_f[0] + cf[0] + pf_w[0], arm_f[1] + cf[1] + pf_w[1],
                                       arm_f[2] + cf[2] + pf_w[2])
                    veh.ext_torque_b = (arm_t[0] + ct[0] + pt_b[0], arm_t[1] + ct[1] + pt_b[1],
                                        arm_t[2] + ct[2] + pt_b[2])
                veh_step(dt, u_motors)
            for name, column in zip(_TRACE_FIELDS, zip(*rows, strict=True), strict=False):
                getattr(trace, name).extend(column)
        finally:
            if gc_was:
                gc.enable()
        wall = time.perf_counter() - wall0
        occl = [(a * 1e-9, b * 1e-9) for a, b in mocap.occlusions]
        counters = {"ekf": self.pipeline.ekf.counters.as_dict(),
                    "tick_overruns": self.tick_overruns, "faults": dict(self.faults.injected),
                    "inputs_rejected": pipe.diags.per_source("input_rejected"),
                    "mhe_failures": pipe.mhe_failures,
                    "mailbox_dropped": box.dropped,
                    "thrust_accepted": pipe.thrust.accepted,
                    "thrust_rejected": pipe.thrust.rejected}
        return RunResult(sc, self.seed, self.truth, trace, occl, events, wall, compute,
                         fcu.failsafe, counters, self.objects)

    def _overrun(self, t_ns: int, late_ns: int, log) -> None:
        """As the live service's tick loop does: counted, logged, never caught up in a burst."""
        self.tick_overruns += 1
        if log is not None:
            log(ServiceEvent(header=Header(stamp_ns=t_ns, recv_ns=t_ns, seq=self.tick_overruns,
                                           source="sim"),
                             kind="tick_overrun", detail=f"tick {late_ns * 1e-6:.1f} ms late: "
                             "the missed ticks are not run", count=self.tick_overruns), t_ns)

    def _pen(self, tip_b, tip_bd, com) -> tuple[tuple, tuple]:
        """The planes' force on the tool tip (world) and its torque about the CoM (body)."""
        f_w, tau_b, info = self.contact.tip_wrench(self.vehicle, tip_b, tip_bd, com)
        self.pen_force_n = info.normal_force_n
        return f_w, tau_b

    def _record(self, rows: list[tuple], t_ns: int, out: Outputs) -> None:
        """One tick's row of the trace (its fields in `Trace`'s order; see `_TRACE_FIELDS`):
        one tuple appended per tick, the columns filled once at the end of the run."""
        veh = self.vehicle
        est = out.estimate
        dbg = out.debug
        pipe = self.pipeline
        o, vo, q = veh.origin_state()
        nan3 = _NAN3
        if self.sc.profile.planes:  # the tip is followed only where there is a surface
            r = qrotate(q, self.tip_b)
            tip = (o[0] + r[0], o[1] + r[1], o[2] + r[2])
        else:
            tip = nan3
        if est is not None:
            p_est, v_est, q_est = est.p_w, est.v_w, est.q_wb
        else:
            p_est, v_est, q_est = nan3, nan3, (math.nan,) * 4
        if dbg:
            p_ref, tip_ref, incl, conf = (dbg.p_ref_w, dbg.tip_ref_w, dbg.inclination_est_rad,
                                          dbg.inclination_conf)
        else:
            p_ref, tip_ref, incl, conf = nan3, nan3, math.nan, math.nan
        rows.append((t_ns * 1e-9, o, vo, q, p_est, v_est, q_est,
                     p_ref, pipe.modes.mode, pipe.thrust.scale, tip, tip_ref, pipe.task_index,
                     self.pen_force_n, incl, conf,
                     max([abs(s.qd) for s in self.arm.servos])))


_NAN3 = (math.nan,) * 3
_TRACE_FIELDS = ("t", "p_true", "v_true", "q_true", "p_est", "v_est", "q_est", "p_ref", "mode",
                 "thrust_scale", "tip_true", "tip_ref", "task", "pen_force_n", "incl_est",
                 "incl_conf", "arm_speed")
assert set(_TRACE_FIELDS) == {f.name for f in fields(Trace)}


def _log_outputs(log: Callable[[object, int], None], out: Outputs, t_ns: int) -> None:
    log(out.record, t_ns)
    for msg in (out.estimate, out.setpoint, out.joint_goals, out.debug):
        if msg is not None:
            log(msg, t_ns)
    for ev in out.events:
        log(ev, t_ns)
    for d in out.diagnostics:
        log(d, t_ns)
