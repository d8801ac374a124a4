"""The HIL dry run's simulator: the plant in real time behind the robot's real wire protocols.

`sim serve --scenario NAME` runs what `LockstepSim` runs (vehicle, PX4 inner loops, sensors, the
arm and its servos, the realism profile, truth drawn per seed), but against the monotonic clock,
and talks to the companion only through the protocols the robot uses:
- a PX4-like MAVLink endpoint on UDP (`sim/peers/px4_peer.py`): telemetry out, setpoints and
  commands in, offboard-loss failsafe;
- an OptiTrack NatNet server on UDP (`sim/peers/natnet_server.py`) with the mocap model's rate,
  latency, loss and occlusions, in Motive's y-up axes;
- the arm's servo bus on a pseudo-terminal (`sim/peers/servo_peer.py`), byte for byte.
The companion's live service (`companion run --config configs/hil.yaml`) connects to these as to
the robot. Simulation time is monotonic time since start, so the truth it records (`--truth`)
lines up with the companion's log stamps for the metrics.

Faults (`--fault KIND:START:DURATION[:ID]`, seconds after PX4 first enters offboard, i.e. into
the flight), each a real silence on the wire: `px4-silent` cuts the PX4 peer's wire both ways
(nothing sent, everything received dropped: PX4's own offboard-loss failsafe runs), `mocap-dark`
stops the NatNet frames (Motive stopped or its network down), `imu-stall` stops HIGHRES_IMU
while every other stream (heartbeats, attitude) goes on, `servo-dead` makes the servo with bus
id ID (default: joint 2's) neither answer nor act on anything (its power or cable gone).

What the companion did, as this side saw it, is recorded with the truth (`--truth`): every
SET_ATTITUDE_TARGET received (`sp_*`), PX4's mode, arming and failsafe changes (`px4_*`), the
commands answered (`cmd_*`), the servos' joint angles (`arm_q`, on the truth's clock).

One asyncio loop: the physics runs in steps due by the clock (catching up at most
`MAX_CATCHUP_S` after a host stall, the rest skipped and counted; the largest lag behind the
wall clock is saved with the truth, `lag_max_ns`), the NatNet command port on the same loop,
the servo emulator in its own thread.
"""

from __future__ import annotations

import asyncio
import gc
import math
import signal
import sys
import time
from pathlib import Path

import numpy as np

from companion.dynamics.frames import qrotate
from servo_driver.servos import Joint
from sim.arm import SimArm
from sim.contact import Contact
from sim.faults import Faults
from sim.fcu import Fcu
from sim.noise import Normals, Uniforms
from sim.peers.natnet_server import MocapStreamer, NatNetServer
from sim.peers.px4_peer import MAIN_OFFBOARD, Px4Peer
from sim.peers.servo_peer import ServoPeer
from sim.scenario import Scenario
from sim.sensors import Imu, Link, Mocap, Px4Attitude
from sim.truth import draw_truth
from sim.vehicle import Vehicle

MAX_CATCHUP_S = 0.05
FAULT_KINDS = ("px4-silent", "mocap-dark", "imu-stall", "servo-dead")
ARM_EVERY = 4  # physics steps per arm step: the servo bus rate, as in the lockstep engine
TRUTH_EVERY = 4  # physics steps per recorded truth sample


class HilSim:
    def __init__(self, sc: Scenario, seed: int, *, px4_url: str, natnet_host: str = "127.0.0.1",
                 natnet_command_port: int = 1510, natnet_data_port: int = 1511,
                 servo_joints: tuple[Joint, ...] | None = None, servo_gripper: Joint | None = None,
                 servo_link: str | None = None,
                 faults: tuple[tuple, ...] = ()):
        """`faults`: (kind, start_s, duration_s[, servo id]) each."""
        for kind, start, dur, *_ in faults:
            if kind not in FAULT_KINDS or start < 0 or dur <= 0:
                raise ValueError(f"bad fault {kind}:{start}:{dur} (kinds {FAULT_KINDS}, "
                                 "start >= 0 and duration > 0 s after offboard)")
        dead_default = sc.companion.arm.joint_servo_ids[1]
        self.faults = tuple((f[0], round(f[1] * 1e9), round((f[1] + f[2]) * 1e9),
                             int(f[3]) if len(f) > 3 else dead_default) for f in faults)
        self.offboard_at_ns: int | None = None  # sim time PX4 first entered offboard
        self.fault_log: list[tuple[int, str, bool]] = []  # (sim ns, kind, on)
        prof, comp = sc.profile, sc.companion
        self.sc = sc
        ss = np.random.SeedSequence(seed)
        # the lockstep engine's streams, in its order: the same seed draws the same world
        r_truth, r_veh, r_imu, r_att, r_mocap, r_link, r_fcu, r_arm, r_contact = (
            np.random.default_rng(s) for s in ss.spawn(9))
        self.truth = draw_truth(prof, r_truth)
        g = prof.vehicle.gravity_mps2
        self.arm = SimArm(comp.arm, prof.arm, r_arm, g, q0=comp.arm_control.start_q_rad,
                          vehicle_com_b=self.truth.com_b)
        self.arm.attach_payload(comp.arm.payload_kg)
        st = sc.header.start
        self.vehicle = Vehicle(self.truth, prof.vehicle, Normals(r_veh), st.p_w,
                               math.radians(st.yaw_deg), carried_kg=self.arm.mass_kg)
        # the scenario's planes: the wheels and the pen against them, as in the lockstep engine
        self.contact = Contact.from_profile(prof, self.truth, r_contact) if prof.planes else None
        self._tip_b = self.arm.tip_b()
        self._tip_bd = (0.0, 0.0, 0.0)
        self.truth_tip: list[tuple] = []
        hover = (self.truth.mass_kg + self.arm.mass_kg) * g / (4 * self.truth.rotor_max_thrust_n)
        self.fcu = Fcu(prof.fcu, hover)
        link = Link(prof.link, Uniforms(r_link))
        self.imu = Imu(prof.imu, self.truth, Normals(r_imu), link)
        self.att = Px4Attitude(prof.attitude, Normals(r_att), link)
        self._fcu_noise = Normals(r_fcu)
        self.px4 = Px4Peer(px4_url, self.fcu, self.imu, self.att, prof, hover)
        body = comp.ekf.mocap_body_id
        self.natnet = NatNetServer({body: "chat-pm"}, host=natnet_host,
                                   command_port=natnet_command_port, data_port=natnet_data_port)
        # far more than any run lasts: the mocap model places its per-minute occlusions over it
        self.mocap = Mocap(prof.mocap, Normals(r_mocap), Uniforms(r_mocap), 24 * 3600.0, body)
        self.streamer = MocapStreamer(self.natnet, self.mocap)
        Faults(prof.faults).wrap_sensors(self.imu, self.mocap)  # scripted faults, if any
        self.servo = (ServoPeer(self.arm, servo_joints, servo_gripper,
                                gripper_open_rad=comp.arm_control.gripper_open,
                                gripper_closed_rad=comp.arm_control.gripper_closed,
                                seed=seed, link_path=servo_link)
                      if servo_joints is not None else None)
        self.dt_ns = round(1e9 / prof.physics_hz)
        self.fcu_period_ns = 1e9 / prof.fcu.loop_hz
        self.t0_ns: int | None = None
        self.steps = 0
        self.skipped_steps = 0
        self._arm_wrench = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        self.truth_t: list[int] = []  # monotonic ns
        self.truth_p: list[tuple] = []
        self.truth_q: list[tuple] = []
        self.truth_arm_q: list[tuple] = []
        self.lag_max_ns = 0  # the plant's largest lag behind the wall clock (see run)
        self.px4.setpoints = []  # the peer's view, for the fault tests (see the docstring)
        self.px4_states: list[tuple] = []  # (sim ns, main mode, sub mode, armed, failsafe)

    # ------------------------------------------------------------------ one physics step
    def _step(self, k: int) -> None:
        t = k * self.dt_ns
        veh, fcu, px4 = self.vehicle, self.fcu, self.px4
        if self.faults:
            self._inject(t)
        st = (px4.main_mode, px4.sub_mode, px4.armed, px4.failsafe)
        if not self.px4_states or self.px4_states[-1][1:] != st:
            self.px4_states.append((t, *st))
        px4.emit(t, veh)
        self.streamer.step(t, veh)
        # before arming the vehicle stands still (the plant has no ground)
        if px4.armed and t >= self._next_fcu:
            w, n, s = veh.w, self._fcu_noise, self.imu.g_sigma
            fcu.update(t * 1e-9, self.att.q_est(veh),
                       (w[0] + s * n(), w[1] + s * n(), w[2] + s * n()))
            self._next_fcu += self.fcu_period_ns
        if k % ARM_EVERY == 0:
            arm_dt = ARM_EVERY * self.dt_ns * 1e-9
            f, n_b = self.arm.step_q(arm_dt, veh.q, veh.w, veh.domega_b, veh.specific_force_b)
            self._arm_wrench = (f, n_b)
            if self.contact is not None:
                prev, self._tip_b = self._tip_b, self.arm.tip_b()
                self._tip_bd = tuple((a - b) / arm_dt for a, b in
                                     zip(self._tip_b, prev, strict=True))
            if self.servo is not None:
                self.servo.sync()
        if px4.armed:
            f, n_b = self._arm_wrench
            if self.contact is not None:
                cf, ct, _wheels = self.contact.step_forces(veh.p, veh.v, veh.q, veh.w)
                pf, pt = self._pen()
                f = (f[0] + cf[0] + pf[0], f[1] + cf[1] + pf[1], f[2] + cf[2] + pf[2])
                n_b = (n_b[0] + ct[0] + pt[0], n_b[1] + ct[1] + pt[1], n_b[2] + ct[2] + pt[2])
            veh.ext_force_w, veh.ext_torque_b = f, n_b
            veh.step(self.dt_ns * 1e-9, fcu.u)
        else:
            veh.hold_still()
        if k % TRUTH_EVERY == 0:
            self.truth_t.append(self.t0_ns + t)
            self.truth_p.append(o := veh.body_origin_w())
            self.truth_q.append(veh.q)
            self.truth_arm_q.append(self.arm.q)
            r = qrotate(veh.q, self._tip_b)
            self.truth_tip.append((o[0] + r[0], o[1] + r[1], o[2] + r[2]))

    def _pen(self) -> tuple[tuple, tuple]:
        """The planes' force on the pen's tip (world) and its torque about the CoM (body): the
        lockstep engine's model, the arm carrying the tip rigidly."""
        f_w, tau_b, _ = self.contact.tip_wrench(self.vehicle, self._tip_b, self._tip_bd,
                                                self.truth.com_b)
        return f_w, tau_b

    def _inject(self, t: int) -> None:
        px4 = self.px4
        if self.offboard_at_ns is None:
            if px4.main_mode != MAIN_OFFBOARD:
                return
            self.offboard_at_ns = t
        rel = t - self.offboard_at_ns
        on = {k: False for k in FAULT_KINDS}
        dead: set[int] = set()
        for kind, a, b, sid in self.faults:
            active = a <= rel < b
            on[kind] = on[kind] or active
            if kind == "servo-dead" and active:
                dead.add(sid)
        for kind, state in on.items():
            if kind == "px4-silent" and state != px4.link_down:
                px4.link_down = state
                self.fault_log.append((t, kind, state))
            elif kind == "mocap-dark" and state != self.streamer.dark:
                self.streamer.dark = state
                self.fault_log.append((t, kind, state))
            elif kind == "imu-stall" and state != px4.imu_stalled:
                px4.imu_stalled = state
                self.fault_log.append((t, kind, state))
        if self.servo is not None and dead != self.servo.emulator.faults.dead_ids:
            for sid in dead ^ self.servo.emulator.faults.dead_ids:
                self.fault_log.append((t, f"servo-dead id {sid}", sid in dead))
            # one reference swapped: the emulator's thread reads either set, never a half one
            self.servo.emulator.faults.dead_ids = dead

    async def run(self, duration_s: float | None = None, stop: asyncio.Event | None = None,
                  ready=None) -> None:
        stop = stop or asyncio.Event()
        await self.natnet.start()
        if self.servo is not None:
            self.servo.start()
        # setup is done: keep the collector off what lives for the whole run (numba's objects,
        # ~90k since the plant's kernels are compiled, made a full collection a 30-70 ms stall
        # of the real-time loop), as the service does (companion/service/runtime.py)
        gc.collect()
        gc.freeze()
        # the servo emulator answers from its own thread: with the default 5 ms GIL switch
        # interval a burst of physics steps holds its replies past the bus's ~3 ms deadline
        # (real servos answer in their own time), as the service does for its bus thread
        switch = sys.getswitchinterval()
        sys.setswitchinterval(0.0005)
        mono = time.monotonic_ns
        self.t0_ns = t0 = mono()
        self._next_fcu = 0.0
        if ready is not None:
            ready(self)
        dt = self.dt_ns
        max_due = max(1, round(MAX_CATCHUP_S * 1e9 / dt))
        end = None if duration_s is None else round(duration_s * 1e9)
        k = 0
        try:
            while not stop.is_set():
                now = mono() - t0
                if end is not None and now >= end:
                    break
                self.px4.poll(now)
                due = now // dt + 1 - k
                if due > max_due:
                    self.skipped_steps += due - max_due
                    k += due - max_due
                    due = max_due
                lag = now - k * dt  # how far the plant is behind the wall clock
                if lag > self.lag_max_ns:
                    self.lag_max_ns = lag
                for _ in range(due):
                    self._step(k)
                    k += 1
                self.streamer.flush(mono() - t0)
                self.steps = k
                await asyncio.sleep(max(0.0, (k * dt - (mono() - t0)) * 1e-9))
        finally:
            sys.setswitchinterval(switch)
            self.natnet.close()
            self.px4.close()
            if self.servo is not None:
                self.servo.stop()

    def save_truth(self, path: str | Path) -> None:
        np.savez(path, t_ns=np.asarray(self.truth_t, dtype=np.int64),
                 p_w=np.asarray(self.truth_p), q_wb=np.asarray(self.truth_q),
                 tip_w=np.asarray(self.truth_tip), arm_q=np.asarray(self.truth_arm_q),
                 skipped_steps=self.skipped_steps, steps=self.steps, lag_max_ns=self.lag_max_ns,
                 **self.peer_view())

    def peer_view(self) -> dict[str, np.ndarray]:
        """What the companion did, as the peers saw it, on the truth's (monotonic) clock."""
        t0 = self.t0_ns or 0
        sp = self.px4.setpoints
        st = self.px4_states
        cmds = list(self.px4.commands)
        return {
            "sp_t_ns": np.asarray([t0 + s[0] for s in sp], dtype=np.int64),
            "sp_q_wb": np.asarray([s[1] for s in sp]).reshape(-1, 4),
            "sp_thrust": np.asarray([s[2] for s in sp]),
            "sp_offboard": np.asarray([s[3] for s in sp], dtype=bool),
            "px4_t_ns": np.asarray([t0 + s[0] for s in st], dtype=np.int64),
            "px4_main_mode": np.asarray([s[1] for s in st], dtype=np.int64),
            "px4_sub_mode": np.asarray([s[2] for s in st], dtype=np.int64),
            "px4_armed": np.asarray([s[3] for s in st], dtype=bool),
            "px4_failsafe": np.asarray([s[4] for s in st], dtype=bool),
            "cmd_command": np.asarray([c[0] for c in cmds], dtype=np.int64),
            "cmd_result": np.asarray([c[1] for c in cmds], dtype=np.int64),
            "fault_t_ns": np.asarray([t0 + f[0] for f in self.fault_log], dtype=np.int64),
            "fault_kind": np.asarray([f[1] for f in self.fault_log], dtype=str),
            "fault_on": np.asarray([f[2] for f in self.fault_log], dtype=bool),
        }


def serve(sc: Scenario, seed: int, *, px4_url: str, servo_link: str | None, duration_s=None,
          truth_path: str | None = None, natnet_command_port: int = 1510,
          natnet_data_port: int = 1511, faults=()) -> HilSim:
    """Run until SIGINT/SIGTERM (or `duration_s`); the servo bus appears at `servo_link`."""
    from companion.adapters.servo import ServoBusConfig, servo_joints

    joints, gripper = servo_joints(ServoBusConfig(), sc.companion.arm)
    sim = HilSim(sc, seed, px4_url=px4_url, servo_joints=joints, servo_gripper=gripper,
                 servo_link=servo_link, natnet_command_port=natnet_command_port,
                 natnet_data_port=natnet_data_port, faults=faults)

    async def main() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)

        def ready(s: HilSim) -> None:
            link = s.servo.path if s.servo is not None else "-"
            print(f"sim serve: {sc.header.name} seed {seed}; PX4 at {px4_url}, NatNet on "
                  f"{natnet_command_port}/{natnet_data_port}, servo bus at {link}", flush=True)

        await sim.run(duration_s, stop, ready)

    asyncio.run(main())
    for t, kind, on in sim.fault_log:
        print(f"sim serve: fault {kind} {'on' if on else 'off'} at {t * 1e-9:.2f} s", flush=True)
    if truth_path:
        sim.save_truth(truth_path)
    return sim
