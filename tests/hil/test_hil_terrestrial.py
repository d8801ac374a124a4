"""The HIL dry run on a surface: `circle-terrestrial-90` shortened (approach, attach, half the
circle rolled and drawn on the wall, detach), the real service (`companion run`) against
`sim serve` in real time, judged against the lockstep run of the same mission and seed.

The pen's error (avg, max) must stay within 1.5x of lockstep (plus 0.5 mm: real-time timing
differs from run to run). The drawing is the most timing-sensitive flight there is: a host
that starves the simulator or the service (the plant lagging the wall clock, the IMU reaching
the service late) is not a run of this software in real time, and is skipped, saying so.
"""

import subprocess

import pytest

from companion.app import run_sim
from companion.logging.reader import read_log
from sim.hil_metrics import hil_tip_error, skip_unless_real_time
from sim.peers import start_serve
from sim.scenario import load_scenario

SCENARIO, SEED = "circle-terrestrial-90", 7  # finishes without a failsafe in lockstep
SHORT = ("mission=[{kind: hover, target_w: [0, 0, 1], duration_s: 1}, "
         "{kind: attach, surface: whiteboard, target_w: [1.0, 0.0, 1.15], "
         "arm_tip_b_m: [0.15, 0.0, 0.0]}, "
         "{kind: circle, tip: true, surface: whiteboard, center_w: [1.0, 0.0, 1.0], "
         "radius_m: 0.15, speed_mps: 0.1, turns: 0.5, duration_s: 0.5}, "
         "{kind: detach, surface: whiteboard, arm_tip_b_m: [0.12, 0.0, 0.0]}, "
         "{kind: hover, target_w: [0.6, 0.0, 1.15], duration_s: 1.5}]")
LAG_NS = 25_000_000  # half the EKF's IMU extrapolation limit: the IMU late beyond is the host


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_hil_draws_on_the_wall_like_lockstep(tmp_path):
    log = tmp_path / "run.mcap"
    sim, run, truth = start_serve(tmp_path, SCENARIO, SEED, SHORT, 90)
    try:
        svc = subprocess.run(run + ["--log", str(log)], capture_output=True, text=True,
                             timeout=150)
    finally:
        sim.terminate()
        sim.communicate(timeout=30)
    text = svc.stdout + svc.stderr
    skip_unless_real_time(truth, log_path=log, max_lag_ns=LAG_NS)
    assert svc.returncode == 0, text
    modes = [m.mode for _t, _s, m in read_log(log, topics={"/out/mode_event"})]
    assert modes == ["ready", "aerial", "approach", "contact", "terrestrial", "detach",
                     "aerial", "landing"], modes
    assert "mission complete" in text, text
    hil = hil_tip_error(log, truth, load_scenario(SCENARIO, [SHORT]).profile.planes)
    lock = run_sim(SCENARIO, SEED, [SHORT]).metrics
    assert not lock["failsafe_hold"] and lock["strokes_drawn"] == 1
    # the half circle drawn: as many drawing ticks as lockstep, give or take overruns
    assert hil["drawing_ticks"] > 0.8 * lock["drawing_s"] * 250, (hil, lock["drawing_s"])
    for key in ("tip_error_avg_m", "tip_error_max_m"):
        assert hil[key] <= 1.5 * lock[key] + 0.0005, (key, hil, lock[key])
