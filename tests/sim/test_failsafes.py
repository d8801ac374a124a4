"""Faults in the lockstep simulator: each ends in a defined safe behaviour, logged, no crash."""

from companion.app import run_sim
from companion.logging.reader import read_log


def test_mocap_lost_ekf_coasts_then_failsafe_then_recovers(tmp_path):
    # one 2 s occlusion instead of the profile's 0.2 s: the EKF coasts, the estimate goes
    # unhealthy after ekf.mocap_timeout_s, the mode manager descends, and takes the mission
    # back once the mocap has been healthy for 1 s
    out = run_sim("nominal-hover", 2, ["sim.mocap.occlusion_s=2.0"], log_path=tmp_path / "f.mcap")
    events = [m for _t, _s, m in read_log(tmp_path / "f.mcap", topics={"/out/mode_event"})]
    modes = [(e.previous, e.mode) for e in events]
    assert ("aerial", "failsafe_descend") in modes
    assert ("failsafe_descend", "aerial") in modes
    fs = next(e for e in events if e.mode == "failsafe_descend")
    back = next(e for e in events if e.previous == "failsafe_descend")
    assert "unhealthy" in fs.reason
    t0, t1 = out.result.occlusions_s[0]
    assert t0 + 0.4 < fs.header.stamp_ns * 1e-9 < t0 + 0.7  # the 0.5 s timeout, not before
    assert back.header.stamp_ns * 1e-9 > t1 + 1.0  # healthy for 1 s first
    assert not out.metrics["fcu_offboard_failsafe"]  # setpoints never stopped


def test_the_mission_resumes_where_the_failsafe_interrupted_it():
    # mocap dark for 2 s while the box's first leg is flown at ~0.5 m/s: the mission's clock
    # stops while the failsafe descends, so it takes the reference back where it left it
    # (a running clock would have the reference ~1.5 m further on, and the vehicle chase it)
    out = run_sim("waypoint-box", 0, ["sim.mocap.scripted_occlusions=[[5.0, 2.0]]",
                                      "sim.mocap.occlusion_s=0.0"])
    modes = out.result.trace.mode
    p_ref = out.result.trace.arrays()["p_ref"]
    i_fs = modes.index("failsafe_descend")
    i_back = next(i for i in range(i_fs, len(modes)) if modes[i] == "aerial")
    left, resumed = p_ref[i_fs - 1], p_ref[i_back]
    assert 0.3 < left[0] < 1.7  # interrupted mid-leg
    assert abs(resumed[0] - left[0]) < 0.02 and abs(resumed[1] - left[1]) < 0.02
    p_true = out.result.trace.arrays()["p_true"]
    assert ((p_true[-1] - p_ref[-1]) ** 2).sum() ** 0.5 < 0.05  # and flown to its end
