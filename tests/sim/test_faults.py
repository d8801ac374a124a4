"""The fault matrix in the lockstep simulator: each scripted fault (`sim.faults`, `sim.mocap`)
ends in its defined safe behaviour, the run goes on to its end (the process stays up), and the
MCAP log, read back, says what happened. Faults are scripted in a scenario file exactly as a
user would dry-run them."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from companion.app import run_sim
from companion.logging.reader import read_log
from companion.msgs import AttitudeSetpoint, Diagnostic, JointGoals, StateEstimate
from companion.replay import replay


def scenario(tmp_path, name: str, duration_s: float, sim: dict, mission=None, base=None) -> str:
    path = tmp_path / f"{name}.yaml"
    doc = {"name": name, "duration_s": duration_s, "metrics_from_s": 3,
           "start": {"p_w": [0, 0, 1]}, "sim": sim,
           "companion": {"mission": mission or [{"kind": "hover", "target_w": [0, 0, 1],
                                                 "duration_s": duration_s}]}}
    path.write_text(yaml.safe_dump(doc))
    return str(path)


def fly(tmp_path, name, duration_s, sim, overrides=(), **kw):
    log = tmp_path / f"{name}.mcap"
    out = run_sim(scenario(tmp_path, name, duration_s, sim, **kw), 1, list(overrides),
                  log_path=log)
    return out, log


def logged(log, *topics):
    return [(t, m) for t, _topic, m in _read(log, topics)]


def _read(log, topics):
    for a, b, m in read_log(log, topics=set(topics)):
        yield (a, b, m) if isinstance(a, int) else (b, a, m)


def modes_of(out):
    return [(e.previous, e.mode) for e in out.result.events]


def diags(log, kind=None):
    return [m for _t, m in logged(log, "/out/diag") if kind is None or m.kind == kind]


def finite(v) -> bool:
    return all(math.isfinite(x) for x in v)


# ------------------------------------------------------------------------------ the IMU
def test_imu_stall_flies_blind_then_restarts_the_estimator(tmp_path):
    """0.5 s without HIGHRES_IMU: the EKF cannot predict. Within `max_extrapolation_s` the
    estimate is flagged unhealthy; the core stops closing its loop on the frozen state and sends
    level attitude at the learnt hover thrust (PX4 holds attitude on its own IMU); when the
    samples return the EKF restarts from the next mocap pose instead of integrating across the
    gap, the failsafe descent runs until it is healthy for 1 s, and the mission resumes."""
    out, log = fly(tmp_path, "imu-stall", 10, {"faults": {"imu_stalls": [[5.0, 0.5]]}})
    c = out.result.counters
    assert c["faults"]["imu_dropped"] == 125 and c["ekf"]["imu_stalls"] == 1
    assert ("aerial", "failsafe_descend") in modes_of(out)
    assert ("failsafe_descend", "aerial") in modes_of(out)
    stale, back = diags(log, "imu_stale"), diags(log, "imu_back")
    assert len(stale) == len(back) == 1
    assert 5.04 < stale[0].header.stamp_ns * 1e-9 < 5.06  # 50 ms, the extrapolation limit
    assert 5.5 <= back[0].header.stamp_ns * 1e-9 < 5.52
    # blind while stale: every setpoint level, at one thrust (no loop on a frozen estimate)
    blind = [m for t, m in logged(log, "/out/setpoint")
             if stale[0].header.stamp_ns < t < back[0].header.stamp_ns]
    assert len(blind) > 100
    assert {m.thrust for m in blind} == {blind[0].thrust}
    assert all(abs(m.q_wb[1]) < 1e-12 and abs(m.q_wb[2]) < 1e-12 for m in blind)
    tr = out.result.trace.arrays()
    z = tr["p_true"][:, 2]
    assert z.min() > 0.6  # the stall and the 1 s descent after it cost at most 0.4 m
    t = tr["t"]
    late = t > 8.0  # the mission is flown again, and the estimate is right again
    assert np.abs(tr["p_true"][late] - tr["p_est"][late]).max() < 0.01
    assert np.abs(tr["p_true"][late] - np.array([0, 0, 1])).max() < 0.1
    rep = replay(log)  # the log holds what the core saw: the stall replays exactly
    assert rep.mismatches == 0 and rep.missing_inputs == 0, rep.first


@pytest.mark.slow
def test_imu_stall_on_a_wall_presses_and_holds_still_then_leaves_it(tmp_path):
    """Rolling on the 90 deg whiteboard when the IMU stalls for 0.5 s: the last setpoint is
    repeated (pressing), the contact is never lost, and once the estimator is healthy for 1 s
    the vehicle leaves the wall and holds clear of it, as with mocap dark on the wall. Along the
    rolling direction only thrust holds the vehicle (the wheels roll), so the repeated setpoint
    is an open-loop balance: it drifts (4 cm in the 0.5 s here, the stall hitting a roll
    reversal, where the last setpoint was accelerating)."""
    log = tmp_path / "wall-stall.mcap"
    out = run_sim("wall-roll-90", 1, ["sim.faults.imu_stalls=[[11,0.5]]"], log_path=log)
    seq = modes_of(out)
    i = seq.index(("terrestrial", "failsafe_attached"))
    assert seq[i + 1] == ("failsafe_attached", "failsafe_hold")
    assert "healthy again" in out.result.events[i + 1].reason  # not a contact loss
    stale, back = diags(log, "imu_stale")[0], diags(log, "imu_back")[0]
    held = [m for t, m in logged(log, "/out/setpoint")
            if stale.header.stamp_ns < t < back.header.stamp_ns]
    assert len(held) > 100 and len({(m.q_wb, m.thrust) for m in held}) == 1
    tr = out.result.trace.arrays()
    t = tr["t"]
    during = (t > 11.0) & (t < 11.5)
    p = tr["p_true"][during]
    assert np.linalg.norm(p - p[0], axis=1).max() < 0.08
    assert np.abs(p[:, 0] - p[0, 0]).max() < 0.005  # pressed on the wall (x: its normal)


# ------------------------------------------------------------------------------ bad values
@pytest.mark.parametrize("value", ["nan", "inf", "absurd"])
def test_corrupt_inputs_are_refused_counted_per_source_and_never_reach_the_outputs(
        tmp_path, value):
    """NaN, inf or an absurd finite value in the IMU (0.2 s) and later in mocap (0.3 s): refused
    at the core's entrance, counted per source, logged; nothing non-finite in any estimate,
    setpoint or joint goal. Refused IMU samples are an IMU stall (blind, as above); refused mocap
    poses a short dropout that the EKF coasts through."""
    out, log = fly(tmp_path, f"corrupt-{value}", 10,
                   {"faults": {"imu_corrupt": [[4.0, 0.2]], "mocap_corrupt": [[7.0, 0.3]],
                               "corrupt_value": value}})
    c = out.result.counters
    assert c["inputs_rejected"] == {"px4.imu": c["faults"]["imu_corrupted"],
                                    "mocap": c["faults"]["mocap_corrupted"]}
    assert c["faults"]["imu_corrupted"] == 50 and c["faults"]["mocap_corrupted"] > 60
    rejected = diags(log, "input_rejected")
    assert {d.source for d in rejected} == {"px4.imu", "mocap"}
    assert any("ImuSample" in d.detail for d in rejected)
    for _t, m in logged(log, "/out/setpoint", "/out/joint_goals", "/out/estimate"):
        if isinstance(m, AttitudeSetpoint):
            assert finite(m.q_wb) and 0.0 <= m.thrust <= 1.0
        elif isinstance(m, JointGoals):
            assert finite(m.q) and finite(m.qd)
        elif isinstance(m, StateEstimate):
            assert finite(m.p_w) and finite(m.v_w) and finite(m.q_wb)
    # the mocap window (0.3 s) is coasted through: no failsafe after the IMU's one
    after = [e for e in out.result.events if e.header.stamp_ns > 6.5e9]
    assert after == []
    tr = out.result.trace.arrays()
    assert np.isfinite(tr["p_est"][tr["t"] > 0.1]).all()
    assert tr["p_true"][:, 2].min() > 0.6
    rep = replay(log)  # the refused inputs are logged too: refused again, diagnostics equal
    assert rep.mismatches == 0 and rep.missing_inputs == 0, rep.first
    assert rep.per_topic.get("/out/diag", 0) == len(diags(log))


# ------------------------------------------------------------------------------ mocap
def test_mocap_dropout_shorter_than_the_timeout_is_coasted_through(tmp_path):
    out, log = fly(tmp_path, "dropout-04", 9, {"mocap": {"scripted_occlusions": [[5.0, 0.4]],
                                                         "occlusions_per_min": 0}})
    assert modes_of(out) == [("wait_estimator", "ready"), ("ready", "aerial")]
    tr = out.result.trace.arrays()
    assert np.abs(tr["p_true"] - tr["p_est"])[tr["t"] > 3].max() < 0.02
    assert out.metrics["track_error_max_m"] < 0.05


def test_mocap_dropout_of_half_a_second_reaches_the_timeout_and_recovers(tmp_path):
    """0.5 s is `ekf.mocap_timeout_s`: with the mocap latency the estimate turns unhealthy just
    before the poses return, so the failsafe descent runs for the 1 s of hysteresis, no more."""
    out, log = fly(tmp_path, "dropout-05", 9, {"mocap": {"scripted_occlusions": [[5.0, 0.5]],
                                                         "occlusions_per_min": 0}})
    events = out.result.events
    assert [(e.previous, e.mode) for e in events][2:] == [("aerial", "failsafe_descend"),
                                                          ("failsafe_descend", "aerial")]
    fs, back = events[2], events[3]
    assert 5.49 < fs.header.stamp_ns * 1e-9 < 5.51
    assert 6.5 < back.header.stamp_ns * 1e-9 < 6.55
    logged_modes = [m.mode for _t, m in logged(log, "/out/mode_event")]
    assert logged_modes == ["ready", "aerial", "failsafe_descend", "aerial"]
    tr = out.result.trace.arrays()
    assert tr["p_true"][:, 2].min() > 0.6
    assert not out.metrics["fcu_offboard_failsafe"]


# ------------------------------------------------------------------------------ the tick
def test_tick_stalls_are_counted_logged_and_never_caught_up(tmp_path):
    """The companion's host stalls for 200 ms and 50 ms: no tick runs meanwhile (PX4 flies the
    last setpoint), the late tick runs once, the schedule restarts from it."""
    out, log = fly(tmp_path, "tick-stall", 9,
                   {"faults": {"tick_stalls": [[5.0, 0.2], [7.0, 0.05]]}})
    assert out.result.counters["tick_overruns"] == 2
    events = [m for _t, m in logged(log, "/service/event")]
    assert [(e.kind, e.count) for e in events] == [("tick_overrun", 1), ("tick_overrun", 2)]
    ticks = [m.header.stamp_ns for _t, m in logged(log, "/tick")]
    gaps = np.diff(ticks)
    period = 4_000_000
    assert gaps.min() >= period  # never a burst
    long = sorted(g for g in gaps if g > period)
    assert len(long) == 2 and 50_000_000 <= long[0] < 60_000_000 and long[1] >= 200_000_000
    assert out.metrics["track_error_max_m"] < 0.05
    assert modes_of(out) == [("wait_estimator", "ready"), ("ready", "aerial")]


# ------------------------------------------------------------------------------ the MHE
def _surface_run(tmp_path, name, overrides):
    log = tmp_path / f"{name}.mcap"
    return run_sim("slope-roll-30", 1, overrides, log_path=log), log


def _mission_completed(out):
    seq = modes_of(out)
    assert ("terrestrial", "detach") in seq and ("detach", "aerial") in seq
    assert not any(m.startswith("failsafe") for _p, m in seq)


@pytest.mark.slow
def test_mhe_raising_keeps_the_last_good_estimate_and_the_mission_goes_on(tmp_path):
    """Every solve raises for 2 s while rolling: counted, logged, the last good solution kept
    (the estimate does not go NaN or move), and the terrestrial sequence finishes."""
    out, log = _surface_run(tmp_path, "mhe-raise", ["sim.faults.mhe_raises=[[10,2]]"])
    c = out.result.counters
    assert c["faults"]["mhe_raised"] == 100 and c["mhe_failures"] >= 100
    failed = diags(log, "mhe_failed")
    assert failed and "MheFault" in failed[0].detail and failed[-1].count >= 100
    _mission_completed(out)
    tr = out.result.trace.arrays()
    t, incl = tr["t"], tr["incl_est"]
    during = incl[(t > 10.03) & (t < 12.0)]  # (a solve at 10.0 s is released a tick later)
    assert math.isfinite(during[0]) and np.all(during == during[0])  # kept, not dropped
    assert np.isfinite(incl[(t > 12.1) & (t < 14.5)]).all()  # solving again


@pytest.mark.slow
def test_mhe_at_its_iteration_limit_is_a_timeout_counted_and_ridden_out(tmp_path):
    """The tick's MHE has a deterministic time budget, its iteration limit (a wall-clock
    deadline would make replay inexact): at 1 iteration every solve that needs the QP solver
    fails (the unconstrained window and the cone-only path need none: most solves on a
    surface); the surface's told inclination stands, the sequence finishes, the log says why."""
    out, log = _surface_run(tmp_path, "mhe-limit", ["mhe.max_iter=1"])
    failed = diags(log, "mhe_failed")
    assert out.result.counters["mhe_failures"] >= 1
    assert failed and "iteration limit" in failed[0].detail
    _mission_completed(out)


def test_output_guard_never_lets_a_non_finite_command_out():
    """The exit guard in isolation: a non-finite setpoint or joint goal is replaced by a level
    hover setpoint and the last good goals, and logged."""
    from companion.config.params import CompanionConfig
    from companion.config.schema import load
    from companion.core.pipeline import Pipeline
    from companion.msgs import Header

    pipe = Pipeline(load(CompanionConfig, {}))
    h = Header(stamp_ns=1, recv_ns=1, seq=1, source="core")
    rec = pipe.step(0, []).record
    good = JointGoals(header=h, q=(0.1, 0.2, 0.3, 0.4), qd=(0.0,) * 4)
    out = pipe._outputs(h, None, good, None, None, rec, [])
    assert out.joint_goals is good
    bad_sp = AttitudeSetpoint(header=h, q_wb=(math.nan, 0.0, 0.0, 0.0), thrust=0.5, thrust_n=1)
    bad_jg = JointGoals(header=h, q=(math.inf, 0.2, 0.3, 0.4), qd=(0.0,) * 4)
    out = pipe._outputs(h, bad_sp, bad_jg, None, None, rec, [])
    assert finite(out.setpoint.q_wb) and out.setpoint.q_wb[1:3] == (0.0, 0.0)
    assert out.setpoint.thrust == pytest.approx(pipe.thrust.hover_thrust)
    assert out.joint_goals.q == good.q
    kinds = [(d.kind, d.source) for d in out.diagnostics]
    assert kinds == [("output_guarded", "setpoint"), ("output_guarded", "joint_goals")]
    assert all(isinstance(d, Diagnostic) for d in out.diagnostics)
