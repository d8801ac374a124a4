"""A ground hold and resume in the lockstep simulator: the hold pauses the mission mid-leg, the
resume continues it from where it stopped and it is flown to its end; a resume with nothing to
resume is refused, saying why. The commands are logged inputs: the run replays exactly."""

import numpy as np
import pytest

from companion.app import run_sim
from companion.logging.reader import read_log
from companion.msgs import Header, ModeRequest
from companion.replay import replay

# a 2 m leg at 0.4 m/s (0.2 m/s^2: at full speed from 2 s to 5 s into it), then a climb
MISSION = ["mission=[{kind: hover, target_w: [0, 0, 1], duration_s: 2},"
           " {kind: goto, target_w: [2, 0, 1], speed_mps: 0.4},"
           " {kind: goto, target_w: [2, 1, 1.2], speed_mps: 0.4},"
           " {kind: hover, target_w: [2, 1, 1.2], duration_s: 2}]"]
SEED = 1
EARLY, HOLD, RESUME = 3.0, 6.0, 9.0  # s: flying the hover; mid-leg at full speed; 3 s later
RAMP_S = 0.4 / 0.2  # the resumed leg's clock ramp: |v| / reference.max_accel_mps2


def _req(t_s: float, what: str) -> ModeRequest:
    t = round(t_s * 1e9)
    return ModeRequest(header=Header(stamp_ns=t, recv_ns=t, seq=t, source="ground"),
                       request=what, reason=f"test {what}")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    log = tmp_path_factory.mktemp("resume") / "run.mcap"
    plain = run_sim("waypoint-box", SEED, MISSION)
    held = run_sim("waypoint-box", SEED, MISSION, log_path=log, commands=[
        _req(EARLY, "resume"), _req(HOLD, "hold"), _req(RESUME, "resume")])
    return plain, held, log


def test_the_held_mission_resumes_where_it_stopped_and_is_flown_to_its_end(runs):
    plain, held, log = runs
    tr, tp = held.result.trace, plain.result.trace
    modes = [(e.previous, e.mode) for e in held.result.events]
    i = modes.index(("aerial", "failsafe_hold"))
    assert modes[i + 1] == ("failsafe_hold", "aerial"), modes
    assert "test resume: task 1 (goto) from where it stopped" in held.result.events[i + 1].reason
    assert "failsafe" not in "".join(tp.mode)  # the plain run flies clean: a fair comparison
    t = np.asarray(tr.t)
    a, b = tr.arrays(), tp.arrays()
    k_hold, k_res = np.searchsorted(t, HOLD), np.searchsorted(t, RESUME)
    assert 0.5 < a["p_ref"][k_hold - 1][0] < 1.5  # mid-leg
    # the resumed reference starts where it stopped, and the vehicle is there
    assert np.linalg.norm(a["p_ref"][k_res] - a["p_ref"][k_hold - 1]) < 0.4 * 0.004 * 2
    assert np.linalg.norm(a["p_true"][k_res] - a["p_ref"][k_res]) < 0.05
    # up to speed, it is the unpaused flight's reference, the hold plus half the ramp later
    lag = RESUME - HOLD + RAMP_S / 2
    after = (t > RESUME + RAMP_S) & (t - lag <= tp.t[-1])
    for i in range(3):
        np.testing.assert_allclose(a["p_ref"][after, i],
                                   np.interp(t[after] - lag, tp.t, b["p_ref"][:, i]), atol=1e-6)
    # flown to its end: the last hover at its target, tracked as well as without the hold,
    # the resume included (the clock set back at full speed instead of ramped: 8 cm)
    assert held.result.trace.task[-1] == 3
    assert np.linalg.norm(a["p_true"][-1] - [2, 1, 1.2]) < 0.05
    err_held = np.linalg.norm(a["p_true"] - a["p_ref"], axis=1)[t >= RESUME]
    err_plain = np.linalg.norm(b["p_true"] - b["p_ref"], axis=1)[np.asarray(tp.t) > HOLD]
    assert err_held.max() < 1.5 * err_plain.max() + 0.01, (err_held.max(), err_plain.max())
    diags = [(d.header.stamp_ns * 1e-9, d.kind, d.detail)
             for _t, _s, d in read_log(log, topics={"/out/diag"}) if "resume" in d.kind]
    assert [(round(ts, 3), k) for ts, k, _d in diags] == [(EARLY, "resume_rejected"),
                                                         (RESUME, "resume_accepted")]
    assert "nothing to resume: flying the mission (in aerial)" in diags[0][2]


def test_the_hold_and_resume_replay_exactly(runs):
    _plain, _held, log = runs
    requests = [m.request for _t, _s, m in read_log(log, topics={"/in/mode_request"})]
    assert requests == ["resume", "hold", "resume"]
    rep = replay(log)
    assert rep.missing_inputs == 0 and rep.mismatches == 0, rep.first
