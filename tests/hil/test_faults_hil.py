"""The fault matrix in the HIL dry run: the real service (`companion run`) against `sim serve`,
each fault injected by a simulator peer on the wire (`sim serve --fault`), never by patching
the service. Each test checks that the service stayed up (a clean exit at the mission's end),
the safe behaviour as the peers saw it (setpoints and modes at the PX4 peer, joint angles at
the servo peer: `sim serve --truth`), and that the MCAP log says what happened.

One flight carries four faults far enough apart for each to settle (mocap dark 0.4 s and
0.5 s, a dead servo, an IMU stall): the tests share it, one assertion set per fault. SIGTERM
(once and twice) and the full disk fly their own short missions.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from companion.logging.reader import is_complete, read_log
from sim.hil_metrics import skip_unless_real_time
from sim.peers import start_serve

ARM_Q = (1.0, 0.6, -0.5, 0.4)  # the mission's arm goal (start and safe pose: 1.5708, 0, 0, 0)
SAFE_Q = (1.5708, 0.0, 0.0, 0.0)
# the faults' start, s after PX4 enters offboard (the mission's clock starts within a tick)
DARK_SHORT, DARK_TIMEOUT, SERVO_DEAD, IMU_STALL = 2.0, 12.0, (3.5, 3.0), 7.5
FAULTS = (f"mocap-dark:{DARK_SHORT}:0.4", f"servo-dead:{SERVO_DEAD[0]}:{SERVO_DEAD[1]}:2",
          f"imu-stall:{IMU_STALL}:0.5", f"mocap-dark:{DARK_TIMEOUT}:0.5")
MISSION = ("mission=[{kind: hover, target_w: [0, 0, 1], duration_s: 4}, "
           "{kind: hover, target_w: [0, 0, 1], duration_s: 12, "
           f"arm_q_rad: [{', '.join(map(str, ARM_Q))}]}}]")
SHORT = ("mission=[{kind: hover, target_w: [0, 0, 1], duration_s: 12, "
         f"arm_q_rad: [{', '.join(map(str, ARM_Q))}]}}]")


@dataclass
class Flight:
    returncode: int | None
    text: str  # the service's stdout + stderr
    sim_out: str
    log: Path
    truth: dict  # `sim serve --truth`: the plant and the peers' view

    def events(self, kind: str | None = None):
        return [m for _t, _s, m in read_log(self.log, topics={"/service/event"})
                if kind is None or m.kind == kind]

    def diags(self, kind: str):
        return [m for _t, _s, m in read_log(self.log, topics={"/out/diag"}) if m.kind == kind]

    def modes(self):
        return [(m.header.stamp_ns, m.previous, m.mode, m.reason)
                for _t, _s, m in read_log(self.log, topics={"/out/mode_event"})]

    def fault(self, kind: str) -> list[tuple[int, int]]:
        """(on, off) monotonic ns of each window of that fault, as the simulator applied it."""
        t, k, on = self.truth["fault_t_ns"], self.truth["fault_kind"], self.truth["fault_on"]
        starts = [int(a) for a, b, c in zip(t, k, on, strict=True) if b == kind and c]
        ends = [int(a) for a, b, c in zip(t, k, on, strict=True) if b == kind and not c]
        return list(zip(starts, ends, strict=True))

    def px4_at(self, t_ns: int) -> tuple[int, int, bool]:
        """PX4 peer's (main mode, sub mode, armed) at t_ns."""
        i = int(np.searchsorted(self.truth["px4_t_ns"], t_ns, side="right")) - 1
        tr = self.truth
        return int(tr["px4_main_mode"][i]), int(tr["px4_sub_mode"][i]), bool(tr["px4_armed"][i])

    def arm_q_at(self, t_ns: int) -> np.ndarray:
        i = int(np.searchsorted(self.truth["t_ns"], t_ns))
        return self.truth["arm_q"][min(i, len(self.truth["t_ns"]) - 1)]


def _finish(sim, truth: Path) -> tuple[str, dict]:
    sim.terminate()
    out, _ = sim.communicate(timeout=30)
    assert truth.exists(), out
    skip_unless_real_time(truth)  # a starved simulator flies a broken plant: nothing to judge
    with np.load(truth) as z:
        return out, dict(z)


def fly(tmp_path: Path, mission: str, faults=(), *, log: Path | None = None,
        service_set=(), signals: tuple[float, ...] = (), actions=()) -> Flight:
    """One dry run. `signals`: SIGTERMs sent that many s after the service says it flies;
    `actions`: (s after that, callable) run then."""
    extra = [a for f in faults for a in ("--fault", f)]
    sim, cmd, truth = start_serve(tmp_path, "nominal-hover", 2, mission, 120, *extra)
    log = log or tmp_path / "run.mcap"
    cmd += [a for s in service_set for a in ("--set", s)] + ["--log", str(log)]
    try:
        svc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        lines: list[str] = []
        flying = threading.Event()

        def read():
            for line in svc.stdout:
                lines.append(line)
                if "offboard: flying the mission" in line:
                    flying.set()

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        todo = sorted([(at, lambda: svc.send_signal(signal.SIGTERM)) for at in signals]
                      + list(actions), key=lambda a: a[0])
        if todo:
            assert flying.wait(60), "".join(lines)
            t0 = time.monotonic()
            for at, act in todo:
                time.sleep(max(0.0, t0 + at - time.monotonic()))
                act()
        try:
            svc.wait(timeout=150)
        except subprocess.TimeoutExpired:
            svc.kill()
            svc.wait()
        reader.join(10)
    finally:
        sim_out, tr = _finish(sim, truth)
    return Flight(svc.returncode, "".join(lines), sim_out, log, tr)


def _in_order(text: str, *steps: str) -> None:
    pos = 0
    for step in steps:
        i = text.find(step, pos)
        assert i >= 0, f"missing {step!r} (in this order) in the service log:\n{text}"
        pos = i + len(step)


def _tilt_deg(q) -> np.ndarray:
    """Angle between the body z axis and the world's up, of w-first quaternions (N, 4)."""
    q = np.atleast_2d(q)
    x, y = q[:, 1], q[:, 2]
    return np.degrees(np.arccos(np.clip(1.0 - 2.0 * (x * x + y * y), -1.0, 1.0)))


@pytest.fixture(scope="module")
def faulty(tmp_path_factory) -> Flight:
    f = fly(tmp_path_factory.mktemp("faults"), MISSION, FAULTS)
    assert f.returncode == 0, f.text  # the service stayed up through all four
    _in_order(f.text, "offboard: flying the mission", "mission done", "mission complete")
    for kind in ("mocap-dark", "servo-dead id 2", "imu-stall"):
        assert f"fault {kind} on" in f.sim_out and f"fault {kind} off" in f.sim_out, f.sim_out
    return f


def _host_quiet(f: Flight, a_ns: int, b_ns: int) -> None:
    """Skip unless the companion's host kept it running in [a, b]: a process starved for
    50 ms meets its next tick without the IMU samples still in its socket, an IMU stall of
    its own (`imu_stale`, a real failsafe: but not the injected fault's to judge)."""
    stall = f.fault("imu-stall")
    foreign = [d.header.stamp_ns for d in f.diags("imu_stale") if a_ns <= d.header.stamp_ns
               <= b_ns and not any(x <= d.header.stamp_ns <= y for x, y in stall)]
    if foreign:
        pytest.skip(f"host too loaded: the companion starved of its IMU {len(foreign)} times "
                    "in the fault's window")


def _truth_error(f: Flight, a_ns: int, b_ns: int) -> float:
    """Largest distance of the true body from the hover point [0, 0, 1] in [a, b]."""
    t, p = f.truth["t_ns"], f.truth["p_w"]
    sel = (t >= a_ns) & (t <= b_ns)
    return float(np.linalg.norm(p[sel] - (0.0, 0.0, 1.0), axis=1).max())


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_mocap_dark_0_4s_the_ekf_coasts_without_a_mode_change(faulty):
    (a, b), _ = faulty.fault("mocap-dark")
    _host_quiet(faulty, a - 1_500_000_000, b + 1_000_000_000)
    # no mode event from the gap to 1 s after it (the 1 s of the failsafe's hysteresis)
    assert not [m for m in faulty.modes() if a <= m[0] <= b + 1_000_000_000], faulty.modes()
    est = [m for _t, _s, m in read_log(faulty.log, topics={"/out/estimate"})
           if a <= m.header.stamp_ns <= b + 50_000_000]
    assert all(e.healthy for e in est)
    # the log shows the coast: the estimate's mocap age ran up to the gap's length
    assert 0.3 < max(e.mocap_age_s for e in est) < 0.5
    # PX4 flew our setpoints throughout, and the vehicle stayed on its point
    sp_t = faulty.truth["sp_t_ns"]
    in_gap = (sp_t >= a) & (sp_t < b)
    assert faulty.truth["sp_offboard"][in_gap].all() and in_gap.sum() > 50
    assert _truth_error(faulty, a, b + 500_000_000) < 0.05


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_mocap_dark_0_5s_coasts_to_the_timeout_then_resumes(faulty):
    """0.5 s is `ekf.mocap_timeout_s`: the EKF coasts on the IMU up to it; the estimate turns
    unhealthy at the timeout at the earliest (whether a tick falls between the timeout and the
    first new pose's arrival, ~10 ms, is real-time luck: in the lockstep run it does), and the
    mission resumes on its point."""
    _, (a, b) = faulty.fault("mocap-dark")
    _host_quiet(faulty, a - 1_500_000_000, b + 2_500_000_000)
    est = [m for _t, _s, m in read_log(faulty.log, topics={"/out/estimate"})
           if a <= m.header.stamp_ns <= b + 100_000_000]
    unhealthy = [e.header.stamp_ns for e in est if not e.healthy]
    assert all(t >= a + 450_000_000 for t in unhealthy), (a, unhealthy[:3])
    after = [m for m in faulty.modes() if a <= m[0] <= b + 2_500_000_000]
    if unhealthy:  # handed over, then back (judged: those two; a later episode is not the gap's)
        after = after[:2]
        from companion.core.pipeline import FAILSAFE_DESCENT_MPS

        assert [(p, n) for _t, p, n, _r in after] == [("aerial", "failsafe_descend"),
                                                      ("failsafe_descend", "aerial")], after
        t, p = faulty.truth["t_ns"], faulty.truth["p_w"]
        sel = (t >= a) & (t <= after[1][0])  # level, no lower than the descent took it
        assert np.linalg.norm(p[sel, :2], axis=1).max() < 0.08
        assert p[sel, 2].min() > 1.0 - FAILSAFE_DESCENT_MPS * (after[1][0] - a) * 1e-9 - 0.05
    else:  # coasted through: on its point
        assert after == [], after
        assert _truth_error(faulty, a, b + 1_000_000_000) < 0.05


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_a_dead_servo_is_reported_and_the_other_joints_keep_going(faulty):
    (a, b), = faulty.fault("servo-dead id 2")
    _host_quiet(faulty, a - 1_500_000_000, b)
    ev = [e for e in faulty.events() if e.kind in ("servo_lost", "servo_back")
          and "j2" in e.detail.split(";")[0] and a <= e.header.stamp_ns <= b + 500_000_000]
    # j2 reported lost once silent for live.servo.lost_after_s (50 ms of requests, 3 cycles at
    # least), and back after 3 fresh readings in a row (the margin is the host's scheduling,
    # not the bus); a host loaded enough to silence a live joint that long reports it the same
    # way
    assert [e.kind for e in ev][:2] == ["servo_lost", "servo_back"], ev
    assert ev[0].header.stamp_ns <= a + 200_000_000, ev
    assert b <= ev[1].header.stamp_ns <= b + 200_000_000, ev
    # the bus said which joint: j2 stale throughout, the others fresh, in the dead window
    states = [m.fresh for _t, _s, m in read_log(faulty.log, topics={"/in/servo"})
              if a + 100_000_000 <= m.header.stamp_ns <= b - 10_000_000]
    assert len(states) > 250 and not any(f[1] for f in states)
    assert sum(f[0] and f[2] and f[3] for f in states) > 0.5 * len(states)  # (a loaded bus)
    # the servo peer's arm: the arm's task started in the window; j2 never moved while dead,
    # the other joints reached their goals; once back, j2 reached its goal too
    q_end = faulty.arm_q_at(b - 10_000_000)
    assert abs(q_end[1] - SAFE_Q[1]) < 0.02, q_end
    for i in (0, 2, 3):
        assert abs(q_end[i] - ARM_Q[i]) < 0.05, q_end
    assert abs(faulty.arm_q_at(b + 1_500_000_000)[1] - ARM_Q[1]) < 0.05
    # no mode change for it: the flight went on on its point
    assert not [m for m in faulty.modes() if a <= m[0] <= b], faulty.modes()
    assert _truth_error(faulty, a, b) < 0.05


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_imu_stall_level_blind_hold_then_descent_then_the_mission(faulty):
    """HIGHRES_IMU stops for 0.5 s while heartbeats and attitude go on."""
    (a, b), = faulty.fault("imu-stall")
    _host_quiet(faulty, a - 1_500_000_000, a)
    stale = [d for d in faulty.diags("imu_stale") if a <= d.header.stamp_ns <= b]
    again = [d for d in faulty.diags("imu_back") if a <= d.header.stamp_ns <= b + 500_000_000]
    assert len(stale) == 1 and len(again) == 1, (stale, again)
    assert a < stale[0].header.stamp_ns < a + 200_000_000  # 50 ms of extrapolation, + jitter
    assert b < again[0].header.stamp_ns < b + 200_000_000
    modes = [m for m in faulty.modes() if a <= m[0] <= b + 3_000_000_000][:2]
    assert [(p, n) for _t, p, n, _r in modes] == [("aerial", "failsafe_descend"),
                                                  ("failsafe_descend", "aerial")], modes
    assert "estimator unhealthy" in modes[0][3]
    # the PX4 peer: still offboard (setpoints kept coming), and while blind they were level
    # at the learnt hover thrust (no loop closed on the frozen estimate)
    tr = faulty.truth
    blind = (tr["sp_t_ns"] >= stale[0].header.stamp_ns + 10_000_000) & (tr["sp_t_ns"] < b)
    assert blind.sum() > 50 and tr["sp_offboard"][blind].all()
    assert _tilt_deg(tr["sp_q_wb"][blind]).max() < 0.5
    thrust = tr["sp_thrust"][blind]
    assert thrust.max() - thrust.min() < 1e-6  # one constant hover thrust
    fly_before = (tr["sp_t_ns"] > a - 1_000_000_000) & (tr["sp_t_ns"] < a)
    assert abs(thrust[0] - np.median(tr["sp_thrust"][fly_before])) < 0.05
    # the truth until handed back: level (within 8 cm sideways), no lower than the descent
    from companion.core.pipeline import FAILSAFE_DESCENT_MPS

    back = modes[1][0]
    t, p = tr["t_ns"], tr["p_w"]
    sel = (t >= a) & (t <= back)
    assert np.linalg.norm(p[sel, :2], axis=1).max() < 0.08
    assert p[sel, 2].min() > 1.0 - FAILSAFE_DESCENT_MPS * (back - a) * 1e-9 - 0.05


# --------------------------------------------------------------------------- SIGTERM
def _safe_pose_at_end(f: Flight) -> None:
    """The servo peer's arm ended at the safe pose (it had moved to the mission's pose)."""
    assert np.abs(f.truth["arm_q"] - ARM_Q).max(axis=1).min() < 0.05  # it got there first
    assert np.abs(f.truth["arm_q"][-1] - SAFE_Q).max() < 0.05, f.truth["arm_q"][-1]


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_sigterm_lands_sends_the_arm_to_its_safe_pose_and_flushes_the_log(tmp_path):
    from sim.peers.px4_peer import MAIN_AUTO, MAIN_OFFBOARD, SUB_LAND

    f = fly(tmp_path, SHORT, signals=(3.0,))
    assert f.returncode == 0, f.text
    _in_order(f.text, "offboard: flying the mission", "SIGTERM: ending the flight",
              "flight stopped by signal")
    assert "mission complete" not in f.text
    assert is_complete(f.log)  # flushed and finished: no recovery needed
    ev = f.events("stop_requested")
    assert len(ev) == 1 and "SIGTERM" in ev[0].detail and not f.events("forced_exit")
    assert f.modes()[-1][2] == "landing"
    # PX4's view: offboard, then handed AUTO.LAND, then disarmed
    tr = f.truth
    seq = list(zip(tr["px4_main_mode"], tr["px4_sub_mode"], tr["px4_armed"], strict=True))
    i = seq.index((MAIN_OFFBOARD, 0, True))
    j = seq.index((MAIN_AUTO, SUB_LAND, True), i)
    assert not seq[-1][2] and j < len(seq) - 1
    _safe_pose_at_end(f)


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_a_second_sigterm_forces_the_exit(tmp_path):
    f = fly(tmp_path, SHORT, signals=(3.0, 3.3))
    assert f.returncode == 130, f.text
    _in_order(f.text, "SIGTERM: ending the flight", "second signal (SIGTERM): exiting now")
    assert "mission complete" not in f.text
    # the log process finished what it was handed: a valid file that says both
    assert is_complete(f.log)
    assert [e.kind for e in f.events() if e.kind in ("stop_requested", "forced_exit")] == [
        "stop_requested", "forced_exit"]


# --------------------------------------------------------------------------- disk full
@pytest.fixture
def small_disk(tmp_path):
    """A real 64 MiB file system of its own (tmpfs; mounting needs CAP_SYS_ADMIN: root, as in
    CI), so that filling it fills nobody else's disk."""
    d = tmp_path / "disk"
    d.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64m", "tmpfs", str(d)],
                       capture_output=True, text=True) if shutil.which("mount") else None
    if r is None or r.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here: {r.stderr.strip() if r else 'no mount'}")
    try:
        yield d
    finally:
        subprocess.run(["umount", "-l", str(d)], check=False)


def _fill(directory: Path) -> None:
    """Another writer fills the file system to its last byte (ENOSPC)."""
    fd = os.open(directory / "ballast", os.O_WRONLY | os.O_CREAT)
    try:
        for size in (1 << 20, 4096, 1):
            with contextlib.suppress(OSError):
                while os.write(fd, bytes(size)) > 0:
                    pass
    finally:
        os.close(fd)


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_a_full_disk_stops_the_log_loudly_and_the_flight_goes_on(tmp_path, small_disk):
    """The log on its own file system, the free-space guard off (`log.min_free_bytes=0`);
    2 s into the flight another writer fills the disk: the log writer meets ENOSPC. Logging
    stops, loudly; the mission flies to its end; the torn file recovers into a valid one
    holding the flight up to the full disk."""
    from companion.logging.reader import recover

    log = small_disk / "run.mcap"
    f = fly(tmp_path, SHORT, log=log, service_set=("log.min_free_bytes=0",),
            actions=((2.0, lambda: _fill(small_disk)),))
    assert f.returncode == 0, f.text
    assert "No space left on device" in f.text, f.text
    _in_order(f.text, "offboard: flying the mission", "MCAP log stopped", "mission done",
              "mission complete")
    # PX4's view: our setpoints came the whole mission long, landed and disarmed at its end
    tr = f.truth
    sp = tr["sp_t_ns"][tr["sp_offboard"]]
    assert (sp[-1] - sp[0]) * 1e-9 > 11.5
    assert np.diff(sp).max() < 100_000_000  # no hole: the loop never waited on the disk
    assert not tr["px4_armed"][-1]
    assert not is_complete(log)
    fixed = tmp_path / "fixed.mcap"
    recover(log, fixed)
    ticks = [m.header.stamp_ns for _t, _s, m in read_log(fixed, topics={"/tick"})]
    modes = [m.mode for _t, _s, m in read_log(fixed, topics={"/out/mode_event"})]
    # the flight's head, up to the full disk: in the air, not its end
    assert "aerial" in modes and "landing" not in modes and len(ticks) > 250
    assert ticks[-1] < sp[-1] - 5_000_000_000


# --------------------------------------------------------------------------- restart
@pytest.mark.slow
@pytest.mark.timeout(240)
def test_a_service_restarted_mid_air_leaves_px4s_failsafe_alone_and_lands_it(tmp_path):
    """SIGKILL in flight, against the same `sim serve`: PX4's offboard-loss failsafe holds
    the vehicle. The restarted service (systemd's Restart=on-failure) finds PX4 armed in its
    failsafe: it does not take offboard (the mission's state died with the old process),
    logs why, hands PX4 a landing and leaves the disarm to PX4's land detector."""
    from sim.peers.px4_peer import MAIN_AUTO, MAIN_OFFBOARD, SUB_LAND

    sim, cmd, truth = start_serve(tmp_path, "nominal-hover", 2, SHORT, 120)
    first, second = tmp_path / "flight-1.mcap", tmp_path / "flight-2.mcap"
    try:
        svc = subprocess.Popen(cmd + ["--log", str(first)], stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True, start_new_session=True)
        lines = []
        for line in svc.stdout:
            lines.append(line)
            if "offboard: flying the mission" in line:
                break
        assert svc.poll() is None, "".join(lines)
        time.sleep(2.0)
        os.killpg(svc.pid, signal.SIGKILL)
        svc.communicate(timeout=30)
        killed_ns = time.monotonic_ns()
        again = subprocess.run(cmd + ["--log", str(second)], capture_output=True, text=True,
                               timeout=90)
        time.sleep(5.0)  # PX4 lands (1 m at 0.7 m/s) and its land detector disarms
    finally:
        _, tr = _finish(sim, truth)
    text = again.stdout + again.stderr
    assert again.returncode == 1, text  # refused: a failure for systemd, no flight
    assert "previous run's log recovered" in text and "not taking control" in text, text
    assert "offboard: flying the mission" not in text
    ev = [m for _t, _s, m in read_log(second, topics={"/service/event"}) if m.kind == "px4_busy"]
    assert len(ev) == 1 and "failsafe active" in ev[0].detail, ev
    t, main, sub, armed = (tr["px4_t_ns"], tr["px4_main_mode"], tr["px4_sub_mode"],
                           tr["px4_armed"])
    after = t > killed_ns
    assert MAIN_OFFBOARD not in main[after]  # never offboard again after the kill
    assert tr["px4_failsafe"][after][0]  # it was in its failsafe when the new service came
    land = np.flatnonzero(after & (main == MAIN_AUTO) & (sub == SUB_LAND))
    assert land.size and armed[land[0]]  # told to land while flying
    assert not armed[-1] and (tr["p_w"][-1][2] < 0.1), tr["p_w"][-1]  # landed, then disarmed
    # the only arm/disarm command PX4 ever got was the first service's arm: the disarm was
    # PX4's own, on the ground
    assert list(tr["cmd_command"]).count(400) == 1  # MAV_CMD_COMPONENT_ARM_DISARM
