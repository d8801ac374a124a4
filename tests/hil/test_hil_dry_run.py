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
import sys
import threading
import time

import pytest

from companion.app import run_sim
from sim.hil_metrics import hil_track_error, skip_unless_real_time
from sim.peers import free_udp_ports

MISSION = ("mission=[{kind: hover, target_w: [0, 0, 1], duration_s: 3.5}, "
           "{kind: goto, target_w: [0.6, 0.3, 1.1]}, "
           "{kind: hover, target_w: [0.6, 0.3, 1.1], duration_s: 1.5}]")


@pytest.mark.timeout(180)
def test_hil_dry_run_flies_like_lockstep(tmp_path):
    px4, cmd, data = free_udp_ports(3)
    link = str(tmp_path / "servo")
    truth = tmp_path / "truth.npz"
    log = tmp_path / "run.mcap"
    sim = subprocess.Popen(
        [sys.executable, "-m", "sim", "serve", "--scenario", "waypoint-box", "--seed", "3",
         "--set", MISSION, "--px4-url", f"udpout:127.0.0.1:{px4}",
         "--natnet-command-port", str(cmd), "--natnet-data-port", str(data),
         "--servo-link", link, "--duration", "60", "--truth", str(truth)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 30
        while not (tmp_path / "servo").exists():  # the peer is up once its pty link exists
            assert sim.poll() is None, sim.stdout.read()
            assert time.monotonic() < deadline, "sim serve did not come up"
            time.sleep(0.1)
        notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)  # as systemd listens
        notify.bind(str(tmp_path / "notify"))
        notify.settimeout(0.2)
        notes = []

        def listen():
            while not done.is_set():
                with contextlib.suppress(TimeoutError):
                    notes.append(notify.recv(512).decode())

        done = threading.Event()
        listener = threading.Thread(target=listen, daemon=True)
        listener.start()
        env = dict(os.environ, NOTIFY_SOCKET=str(tmp_path / "notify"), WATCHDOG_USEC="1000000")
        svc = subprocess.run(
            [sys.executable, "-m", "companion.cli", "run", "--config", "configs/hil.yaml",
             "--set", MISSION, "--set", f"live.px4.url=udpin:127.0.0.1:{px4}",
             "--set", f"live.mocap.command_port={cmd}", "--set", f"live.mocap.data_port={data}",
             "--set", f"live.servo.port={link}", "--set", "live.land_wait_s=0.5",
             "--log", str(log)],
            capture_output=True, text=True, timeout=120, env=env)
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


def _sim_serve(tmp_path, px4, cmd, data, name, *extra):
    link = str(tmp_path / f"servo-{name}")
    sim = subprocess.Popen(
        [sys.executable, "-m", "sim", "serve", "--scenario", "waypoint-box", "--seed", "3",
         "--set", MISSION, *extra, "--px4-url", f"udpout:127.0.0.1:{px4}",
         "--natnet-command-port", str(cmd), "--natnet-data-port", str(data),
         "--servo-link", link, "--duration", "90"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 30
    while not os.path.exists(link):
        assert sim.poll() is None, sim.stdout.read()
        assert time.monotonic() < deadline, "sim serve did not come up"
        time.sleep(0.1)
    return sim, link


def _companion(px4, cmd, data, link, log):
    return [sys.executable, "-m", "companion.cli", "run", "--config", "configs/hil.yaml",
            "--set", MISSION, "--set", f"live.px4.url=udpin:127.0.0.1:{px4}",
            "--set", f"live.mocap.command_port={cmd}", "--set", f"live.mocap.data_port={data}",
            "--set", f"live.servo.port={link}", "--set", "live.land_wait_s=0.5",
            "--log", str(log)]


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_kill_9_in_flight_then_the_restarted_service_recovers_its_log_and_flies(tmp_path):
    """SIGKILL mid-mission, then the service started again on the same log directory, as
    systemd's Restart=on-failure would (here against a fresh `sim serve`: the simulated PX4
    has no land detector, so the killed flight's vehicle is not reusable). The new run
    recovers the torn log before it flies, says so in its log, and completes the mission."""
    from companion.logging.reader import is_complete, read_log

    px4, cmd, data = free_udp_ports(3)
    first, second = tmp_path / "flight-1.mcap", tmp_path / "flight-2.mcap"
    sim, link = _sim_serve(tmp_path, px4, cmd, data, "a")
    try:
        # its own process group: the kill takes the logger process with it, as a power loss,
        # the OOM killer or systemd's final SIGKILL of the unit's cgroup does (the service alone
        # killed, its logger process still finishes the file)
        svc = subprocess.Popen(_companion(px4, cmd, data, link, first), stdout=subprocess.PIPE,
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

    sim, link = _sim_serve(tmp_path, px4, cmd, data, "b")
    try:
        again = subprocess.run(_companion(px4, cmd, data, link, second), capture_output=True,
                               text=True, timeout=150)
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

    px4, cmd, data = free_udp_ports(3)
    windows = ",".join(f"[{t},0.03]" for t in range(2, 120))
    log = tmp_path / "nan.mcap"
    sim, link = _sim_serve(tmp_path, px4, cmd, data, "nan",
                           "--set", f"sim.faults.imu_corrupt=[{windows}]")
    try:
        run = subprocess.run(_companion(px4, cmd, data, link, log), capture_output=True,
                             text=True, timeout=150)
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
