"""The HIL dry run, short: `sim serve` and the real service (`companion run`) as two processes,
talking MAVLink on UDP, NatNet on UDP and the servo protocol on a pty, in real time.

The flight must go through the whole lifecycle (connect, preflight, stream, arm, offboard,
mission, land, disarm, clean exit) and track within 1.5x of the lockstep run of the same
mission and seed (plus 1 mm, the lockstep error's seed-to-seed spread, since real-time timing
differs from run to run).
"""

import contextlib
import math
import os
import signal
import socket
import subprocess
import threading
import time

import pytest

from companion.app import run_sim
from sim.hil_metrics import hil_track_error, skip_unless_real_time
from sim.peers import start_serve

MISSION = ("mission=[{kind: hover, target_w: [0, 0, 1], duration_s: 3.5}, "
           "{kind: goto, target_w: [0.6, 0.3, 1.1]}, "
           "{kind: hover, target_w: [0.6, 0.3, 1.1], duration_s: 1.5}]")


@pytest.mark.timeout(180)
def test_hil_dry_run_flies_like_lockstep(tmp_path):
    log = tmp_path / "run.mcap"
    sim, run, truth = start_serve(tmp_path, "waypoint-box", 3, MISSION, 60)
    done = threading.Event()
    try:
        notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)  # as systemd listens
        notify.bind(str(tmp_path / "notify"))
        notify.settimeout(0.2)
        notes = []

        def listen():
            while not done.is_set():
                with contextlib.suppress(TimeoutError):
                    notes.append(notify.recv(512).decode())

        listener = threading.Thread(target=listen, daemon=True)
        listener.start()
        env = dict(os.environ, NOTIFY_SOCKET=str(tmp_path / "notify"), WATCHDOG_USEC="1000000")
        svc = subprocess.run(run + ["--log", str(log)], capture_output=True, text=True,
                             timeout=120, env=env)
    finally:
        done.set()
        sim.terminate()
        out, _ = sim.communicate(timeout=30)
    text = svc.stdout + svc.stderr
    assert truth.exists(), out
    skip_unless_real_time(truth)  # a starved simulator flies a broken plant: nothing to judge
    assert svc.returncode == 0, text
    for step in ("PX4 connected", "estimator healthy", "offboard: flying the mission",
                 "mission done", "mission complete"):
        assert step in text, f"missing {step!r} in the service log:\n{text}"
    listener.join(2)
    assert notes[0].startswith("READY=1")
    assert notes.count("WATCHDOG=1") >= 10  # fed by the tick loop, every 0.5 s of the flight
    assert any(n.startswith("STOPPING=1") for n in notes)  # the landing keeps feeding it
    # scored from 3 s into the mission, as the lockstep scenario (thrust and bias convergence)
    hil = hil_track_error(log, truth, from_s=3.0)
    lock = run_sim("waypoint-box", 3, [MISSION],).metrics
    assert hil["ticks_scored"] > 500
    for key in ("track_error_avg_m", "track_error_max_m"):
        assert hil[key] <= 1.5 * lock[key] + 0.001, (key, hil, lock[key])


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_kill_9_in_flight_then_the_restarted_service_recovers_its_log_and_flies(tmp_path):
    """SIGKILL mid-mission, then the service started again on the same log directory, as
    systemd's Restart=on-failure would (here against a fresh `sim serve`: the simulated PX4
    has no land detector, so the killed flight's vehicle is not reusable). The new run
    recovers the torn log before it flies, says so in its log, and completes the mission."""
    from companion.logging.reader import is_complete, read_log

    first, second = tmp_path / "flight-1.mcap", tmp_path / "flight-2.mcap"
    sim, run, _truth = start_serve(tmp_path, "waypoint-box", 3, MISSION, 90, name="a")
    try:
        # its own process group: the kill takes the logger process with it, as a power loss,
        # the OOM killer or systemd's final SIGKILL of the unit's cgroup does (the service alone
        # killed, its logger process still finishes the file)
        svc = subprocess.Popen(run + ["--log", str(first)], stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True, start_new_session=True)
        lines = []
        for line in svc.stdout:  # until it flies, then two more seconds
            lines.append(line)
            if "offboard: flying the mission" in line:
                break
        assert svc.poll() is None, "".join(lines)
        time.sleep(2.0)
        os.killpg(svc.pid, signal.SIGKILL)  # no handler, no flush, no footer
        svc.communicate(timeout=30)
        assert svc.returncode == -9
    finally:
        sim.terminate()
        sim.communicate(timeout=30)
    assert not is_complete(first)

    sim, run, _truth = start_serve(tmp_path, "waypoint-box", 3, MISSION, 90, name="b")
    try:
        again = subprocess.run(run + ["--log", str(second)], capture_output=True, text=True,
                               timeout=150)
    finally:
        sim.terminate()
        sim.communicate(timeout=30)
    text = again.stdout + again.stderr
    assert again.returncode == 0, text
    assert "previous run's log recovered" in text and "mission complete" in text, text
    fixed = tmp_path / "flight-1.recovered.mcap"
    assert is_complete(fixed) and is_complete(second)
    modes = [m.mode for _t, _s, m in read_log(fixed, topics={"/out/mode_event"})]
    assert "aerial" in modes  # the killed flight was flying when it died, and the log says so
    ev = [m for _t, _s, m in read_log(second, topics={"/service/event"})
          if m.kind == "log_recovered"]
    assert len(ev) == 1 and str(first) in ev[0].detail
    done = [m.mode for _t, _s, m in read_log(second, topics={"/out/mode_event"})]
    assert done[-1] == "landing" and "aerial" in done


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_nan_imu_over_the_wire_is_refused_and_the_flight_goes_on(tmp_path):
    """`sim serve` puts NaN in the accelerometer of HIGHRES_IMU for 30 ms of every second
    (sim.faults.imu_corrupt): the PX4 adapter counts them, the core refuses them (logged,
    per source), no NaN reaches a setpoint, and the mission completes."""
    from companion.logging.reader import read_log
    from companion.msgs import AttitudeSetpoint

    windows = ",".join(f"[{t},0.03]" for t in range(2, 120))
    log = tmp_path / "nan.mcap"
    sim, cmd, _truth = start_serve(tmp_path, "waypoint-box", 3, MISSION, 90,
                                   "--set", f"sim.faults.imu_corrupt=[{windows}]")
    try:
        run = subprocess.run(cmd + ["--log", str(log)], capture_output=True, text=True,
                             timeout=150)
    finally:
        sim.terminate()
        sim.communicate(timeout=30)
    text = run.stdout + run.stderr
    assert run.returncode == 0 and "mission complete" in text, text
    diags = [m for _t, _s, m in read_log(log, topics={"/out/diag"})]
    rejected = [d for d in diags if d.kind == "input_rejected"]
    assert rejected and {d.source for d in rejected} == {"px4.imu"}
    assert rejected[-1].count > 20 and "not three finite numbers" in rejected[0].detail
    # (a host this loaded may stretch one of the gaps past the 50 ms extrapolation limit: an
    # IMU stall then, ridden out as in the lockstep test; not asserted either way)
    for _t, _s, sp in read_log(log, topics={"/out/setpoint"}):
        assert isinstance(sp, AttitudeSetpoint)
        assert all(math.isfinite(x) for x in (*sp.q_wb, sp.thrust))
