"""Link loss in the HIL dry run: the real service (`companion run`) against `sim serve`, with the
peer really going silent on the wire (`sim serve --fault`), not a mock.

- PX4 silent 2 s: the service reports the loss, the core leaves AERIAL (claims no control)
  while PX4's own offboard-loss failsafe holds the vehicle; when the link returns the service
  reports it, asks for offboard again and finishes the mission: a clean exit.
- mocap dark 2 s: the EKF coasts and turns unhealthy, the mode manager hands over to the
  failsafe descent, and back to AERIAL once the mocap has been healthy for 1 s; the mission
  completes and the vehicle ends where the mission wanted it.
"""

import subprocess

import numpy as np
import pytest

from companion.logging.reader import read_log
from sim.hil_metrics import skip_unless_real_time
from sim.peers import start_serve

# a long hover: the faults start 4 s into the offboard flight and the mission outlives them
MISSION = "mission=[{kind: hover, target_w: [0, 0, 1], duration_s: 14}]"


def _fly(tmp_path, fault: str):
    log = tmp_path / "run.mcap"
    sim, run, truth = start_serve(tmp_path, "nominal-hover", 1, MISSION, 90, "--fault", fault)
    try:
        svc = subprocess.run(run + ["--log", str(log)], capture_output=True, text=True,
                             timeout=120)
    finally:
        sim.terminate()
        out, _ = sim.communicate(timeout=30)
    skip_unless_real_time(truth)
    events = [(m.previous, m.mode, m.reason)
              for _t, _s, m in read_log(log, topics={"/out/mode_event"})]
    return svc, svc.stdout + svc.stderr, out, events, log, truth


def _mode_times(log) -> list[tuple[int, str, str]]:
    return [(m.header.stamp_ns, m.previous, m.mode)
            for _t, _s, m in read_log(log, topics={"/out/mode_event"})]


def _in_order(text: str, *steps: str) -> None:
    pos = 0
    for step in steps:
        i = text.find(step, pos)
        assert i >= 0, f"missing {step!r} (in this order) in the service log:\n{text}"
        pos = i + len(step)


def _health_changes(log) -> list[tuple[int, bool]]:
    """(tick time, healthy) at each change of the estimate's health flag, the first included."""
    out = []
    for _t, _s, m in read_log(log, topics={"/out/estimate"}):
        if not out or out[-1][1] != m.healthy:
            out.append((m.header.stamp_ns, m.healthy))
    return out


def _imu_starved(log, a_ns: int, b_ns: int, limit_ns: int = 50_000_000) -> bool:
    """The IMU's samples reached the companion more than `ekf.max_extrapolation_s` apart in
    [a, b]: a starved host (its estimate rightly unhealthy then), not the estimator's doing."""
    recv = [m.header.recv_ns for _t, _s, m in read_log(log, topics={"/in/imu"})
            if a_ns <= m.header.recv_ns <= b_ns]
    return any(y - x > limit_ns for x, y in zip(recv, recv[1:], strict=False))


def _final_hover_error(log, truth) -> float:
    """Truth against the reference over the mission's last second: where it ended up."""
    t_ref, p_ref = [], []
    for _t, _s, m in read_log(log, topics={"/out/control"}):
        if m.mode == "aerial":
            t_ref.append(m.header.stamp_ns)
            p_ref.append(m.p_ref_w)
    t_ref, p_ref = np.asarray(t_ref), np.asarray(p_ref)
    tr = np.load(truth)
    last = t_ref >= t_ref[-1] - 1_000_000_000
    p = np.column_stack([np.interp(t_ref[last], tr["t_ns"], tr["p_w"][:, i]) for i in range(3)])
    return float(np.linalg.norm(p - p_ref[last], axis=1).max())


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_px4_link_silent_2s_reported_control_released_and_resumed(tmp_path):
    svc, text, sim_out, events, log, truth = _fly(tmp_path, "px4-silent:4:2")
    assert svc.returncode == 0, text
    assert "fault px4-silent on" in sim_out and "fault px4-silent off" in sim_out, sim_out
    _in_order(text, "offboard: flying the mission", "PX4 link lost", "PX4 link restored",
              "PX4 back in offboard: resuming the mission", "mission done", "mission complete")
    # the core claimed no control while PX4 was gone (the IMU went with the link: the
    # estimator's failsafe first), came back healthy into READY, not AERIAL, while PX4 was
    # out of offboard, and flew again once PX4 was back in offboard
    modes = [(a, b) for a, b, _ in events]
    i = modes.index(("ready", "aerial"))
    assert modes[i + 1:] == [("aerial", "failsafe_descend"), ("failsafe_descend", "ready"),
                             ("ready", "aerial"), ("aerial", "landing")], events
    assert "not in offboard" in events[i + 2][2]
    # the estimator's health: no flapping. Healthy from its first healthy tick to the
    # offboard (it used to be healthy on the first pose before any IMU sample, then not);
    # in flight exactly one unhealthy episode, the link's (the IMU's restart from the next
    # pose after the gap), healthy to the end after it. Extra changes are judged only where
    # the host delivered the IMU in time
    t_mode = [t for t, _a, _b in _mode_times(log)]
    t_off, t_land = t_mode[i], t_mode[-1]
    health = _health_changes(log)
    first = next(k for k, (_t, ok) in enumerate(health) if ok)
    before = [h for h in health[first:] if h[0] < t_off]
    if len(before) > 1 and not _imu_starved(log, before[0][0], t_off):
        raise AssertionError(f"health flapped before the flight: {before}")
    during = [ok for t, ok in health if t_off <= t < t_land]
    if during != [False, True]:
        gone = [t for t, ok in health if t_off <= t < t_land and not ok]
        back = [t for t, ok in health if t_off <= t < t_land and ok]
        assert gone and back, health
        if not (_imu_starved(log, t_off, gone[0] - 1) or _imu_starved(log, back[0], t_land)):
            raise AssertionError(f"health flapped in flight: {health}")
        pytest.skip("host too loaded: the IMU reached the companion late outside the fault")
    # PX4's status as logged: the link went down and came back
    link = [m.link_ok for _t, _s, m in read_log(log, topics={"/in/fcu_status"})]
    k = link.index(False)
    assert any(link[k:])  # up again after it went down
    # resumed cleanly: the mission's end holds its point as a normal flight does
    assert _final_hover_error(log, truth) < 0.1


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_mocap_dark_2s_ekf_coasts_failsafe_then_hands_back(tmp_path):
    svc, text, sim_out, events, log, truth = _fly(tmp_path, "mocap-dark:4:2")
    assert svc.returncode == 0, text
    assert "fault mocap-dark on" in sim_out and "fault mocap-dark off" in sim_out, sim_out
    _in_order(text, "offboard: flying the mission", "mission done", "mission complete")
    modes = [(a, b) for a, b, _ in events]
    i = modes.index(("aerial", "failsafe_descend"))  # the estimator turned unhealthy
    assert "estimator unhealthy" in events[i][2]
    assert modes[i + 1] == ("failsafe_descend", "aerial"), events  # healthy 1 s: handed back
    assert ("aerial", "ready") not in modes, events  # PX4 stayed in offboard throughout
    assert _final_hover_error(log, truth) < 0.1
