"""The simulated vehicle in real time behind a PX4-like MAVLink endpoint.

`RealtimePx4Sim` owns the plant (truth drawn from the profile, `Vehicle`, `Fcu`, the IMU and
attitude models) and a `Px4Peer`, and steps the physics against the monotonic clock at the
profile's physics rate: every wake-up it handles what arrived (`peer.poll`), then runs the
physics steps that are due, with the FCU rate loop and the telemetry streams on their own
schedules inside them. Simulation time = monotonic time since start = PX4's boot clock.

Until the peer is armed the vehicle is held at its start pose (the plant has no ground), so a
test can take its time connecting. A host stall is not caught up in a burst beyond
`max_catchup_s`: the lost time is skipped and counted (`skipped_steps`), as a real-time
simulator must.

`run_px4_peer(url, ...)` starts one in a background thread and returns it; it is a context
manager. `python -m sim.peers.realtime --url udpout:127.0.0.1:14540` runs one standalone.
"""

from __future__ import annotations

import argparse
import math
import threading
import time

import numpy as np

from sim.fcu import Fcu
from sim.noise import Normals, Uniforms
from sim.peers.px4_peer import Px4Peer
from sim.profile import SimProfile, load_profile
from sim.sensors import Imu, Link, Px4Attitude
from sim.truth import draw_truth
from sim.vehicle import Vehicle


class RealtimePx4Sim:
    def __init__(self, url: str, profile: SimProfile | None = None, seed: int = 0,
                 start_p_w=(0.0, 0.0, 1.0), yaw: float = 0.0, carried_kg: float = 0.0,
                 params: dict[str, float] | None = None, wake_period_s: float = 0.001,
                 max_catchup_s: float = 0.05):
        prof = profile or load_profile()
        self.profile = prof
        ss = np.random.SeedSequence(seed)
        r_truth, r_veh, r_imu, r_att, r_link, r_fcu = (np.random.default_rng(s)
                                                        for s in ss.spawn(6))
        self.truth = draw_truth(prof, r_truth)
        self.vehicle = Vehicle(self.truth, prof.vehicle, Normals(r_veh), start_p_w, yaw,
                               carried_kg=carried_kg)
        g = prof.vehicle.gravity_mps2
        hover = (self.truth.mass_kg + carried_kg) * g / (4 * self.truth.rotor_max_thrust_n)
        self.fcu = Fcu(prof.fcu, hover)
        link = Link(prof.link, Uniforms(r_link))  # recv times of the models are unused here
        self.imu = Imu(prof.imu, self.truth, Normals(r_imu), link)
        self.att = Px4Attitude(prof.attitude, Normals(r_att), link)
        self._fcu_noise = Normals(r_fcu)
        self.peer = Px4Peer(url, self.fcu, self.imu, self.att, prof, hover, params=params)
        self.dt_ns = round(1e9 / prof.physics_hz)
        self.fcu_period_ns = 1e9 / prof.fcu.loop_hz
        self.wake_ns = round(wake_period_s * 1e9)
        self.max_catchup = max(1, round(max_catchup_s * 1e9 / self.dt_ns))
        self.lock = threading.Lock()  # held while stepping: take it to read a consistent state
        self.t0_ns: int | None = None  # monotonic time of sim time 0
        self.sim_ns = 0
        self.steps = 0
        self.skipped_steps = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None

    # ------------------------------------------------------------------ stepping
    def _step(self, t: int) -> None:
        veh, fcu, peer = self.vehicle, self.fcu, self.peer
        peer.emit(t, veh)
        if not peer.armed:  # held on the stand, motors off
            return
        if t >= self._next_fcu:
            w, n, s = veh.w, self._fcu_noise, self.imu.g_sigma
            fcu.update(t * 1e-9, self.att.q_est(veh), (w[0] + s * n(), w[1] + s * n(),
                                                      w[2] + s * n()))
            self._next_fcu += self.fcu_period_ns
        veh.step(self.dt_ns * 1e-9, fcu.u)

    def run(self, duration_s: float | None = None) -> None:
        """Step in real time until `stop()` (or for `duration_s`)."""
        mono = time.monotonic_ns
        self.t0_ns = t0 = mono()
        self._next_fcu = 0.0
        end = None if duration_s is None else round(duration_s * 1e9)
        dt = self.dt_ns
        k = 0
        while not self._stop.is_set():
            now = mono() - t0
            if end is not None and now >= end:
                break
            due = now // dt + 1 - k
            if due > self.max_catchup:
                self.skipped_steps += due - self.max_catchup
                k += due - self.max_catchup
                due = self.max_catchup
            with self.lock:
                self.peer.poll(now)
                for _ in range(due):
                    self._step(k * dt)
                    k += 1
                self.sim_ns = k * dt
                self.steps = k
            left = (k * dt + self.wake_ns - dt) - (mono() - t0)
            if left > 0:
                time.sleep(left * 1e-9)

    # ------------------------------------------------------------------ thread helpers
    def start(self) -> RealtimePx4Sim:
        def target():
            try:
                self.run()
            except BaseException as e:  # surfaced to the test through .error
                self.error = e
                raise

        self._thread = threading.Thread(target=target, name="px4-peer-sim", daemon=True)
        self._thread.start()
        while self.t0_ns is None and self._thread.is_alive():
            time.sleep(0.001)
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
        self.peer.close()

    def __enter__(self) -> RealtimePx4Sim:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def sim_to_monotonic_ns(self, sim_ns: int) -> int:
        return self.t0_ns + sim_ns


def run_px4_peer(url: str, **kwargs) -> RealtimePx4Sim:
    """Build a `RealtimePx4Sim` (keyword arguments as its constructor) and start its thread."""
    return RealtimePx4Sim(url, **kwargs).start()


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--url", default="udpout:127.0.0.1:14540")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=None, help="s; default: until Ctrl-C")
    ap.add_argument("--yaw-deg", type=float, default=0.0)
    a = ap.parse_args(argv)
    sim = RealtimePx4Sim(a.url, seed=a.seed, yaw=math.radians(a.yaw_deg))
    try:
        sim.run(a.duration)
    except KeyboardInterrupt:
        pass
    finally:
        sim.peer.close()
    print(f"steps {sim.steps} skipped {sim.skipped_steps} commands {list(sim.peer.commands)}")


if __name__ == "__main__":
    main()
