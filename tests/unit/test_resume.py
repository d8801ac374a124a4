"""A ground `resume` after a hold: the check (which modes and pauses take one, with the reason),
the link's envelope against the core's verdict, and what the pipeline does with it (pure: a
Pipeline stepped by hand with synthetic sensor messages, no simulator)."""

from __future__ import annotations

import math

import orjson
import pytest
from test_ground_mission import hover_inputs  # still at 1 m: IMU every tick, mocap every other

from companion.adapters.zenoh.commands import Envelope
from companion.config.params import CompanionConfig
from companion.config.schema import load
from companion.core.pipeline import Pipeline
from companion.modes import manager as modes
from companion.modes.pause import Pause, Ramp, refuses_resume
from companion.msgs import Header, ModeRequest

TICK = 4_000_000
HDR = Header(stamp_ns=1, recv_ns=1, seq=1, source="ground")


def pause(previous=modes.AERIAL, done=False):
    return Pause(tau_s=1.0, previous=previous, task=1, mission_done=done,
                 arm_goal=(1.5708, 0.0, 0.0, 0.0), surface="" if previous == modes.AERIAL
                 else "wall")


@pytest.mark.parametrize("mode, p, healthy, started, reason", [
    (modes.FAILSAFE_HOLD, pause(), True, True, None),
    (modes.FAILSAFE_HOLD, pause(modes.APPROACH), True, True, None),
    (modes.FAILSAFE_HOLD, pause(modes.DETACH), True, True, None),
    (modes.FAILSAFE_HOLD, pause(), False, True, "the hold's cause is still present"),
    (modes.FAILSAFE_HOLD, None, True, True, "nothing to resume"),
    (modes.FAILSAFE_HOLD, pause(done=True), True, True, "flown to its end"),
    (modes.FAILSAFE_HOLD, pause(modes.TERRESTRIAL), True, True, "needs a new attach"),
    (modes.FAILSAFE_HOLD, pause(modes.CONTACT), True, True, "needs a new attach"),
    (modes.FAILSAFE_HOLD, pause(modes.FAILSAFE_ATTACHED), True, True, "needs a new attach"),
    (modes.AERIAL, None, True, True, "nothing to resume: flying the mission (in aerial)"),
    (modes.TERRESTRIAL, None, True, True, "nothing to resume"),
    (modes.READY, None, True, False, "the mission has not started"),
    (modes.READY, None, True, True, "out of offboard"),
    (modes.WAIT, None, False, False, "nothing to resume"),
    (modes.FAILSAFE, None, False, True, "the estimator failsafe is on"),
    (modes.FAILSAFE_ATTACHED, None, False, True, "not healthy on the surface"),
    (modes.LANDING, pause(), True, True, "landing"),
])
def test_which_holds_resume(mode, p, healthy, started, reason):
    why = refuses_resume(mode, p, healthy, started)
    if reason is None:
        assert why is None
    else:
        assert why is not None and reason in why, why


def test_the_link_answers_with_the_cores_verdict():
    e = Envelope(load(CompanionConfig, {}))
    body = orjson.dumps({"request": "resume", "id": "r"})
    v = e.check("mode", body, HDR, modes.FAILSAFE_HOLD, None)
    assert v.accepted and v.msg.request == "resume" and v.command_id == "r"
    v = e.check("mode", body, HDR, modes.AERIAL, "nothing to resume: flying the mission")
    assert not v.accepted and v.reason == "resume: nothing to resume: flying the mission"


def test_the_ramp_starts_at_rest_and_joins_the_path():
    r = Ramp(t_m=10.0, tau_p=2.0, duration_s=3.0, task=1)
    assert r.tau(10.0) == (2.0, 0.0, False)
    tau, s, over = r.tau(11.5)
    assert (tau, s, over) == (2.0 + 1.5 ** 2 / 6.0, 0.5, False)
    assert r.tau(13.0) == (2.0 + 3.0 - 1.5, 1.0, True)  # tau_p + e - T/2: continuous
    # (p, v, a) of a path at speed 0.6 m/s: scaled speed, the ramp's acceleration v / T
    _p, v, a = r.scale(((0, 0, 1), (0.6, 0.0, 0.0), (0.0, 0.0, 0.0)), 0.5)
    assert v == (0.3, 0.0, 0.0) and a == pytest.approx((0.2, 0.0, 0.0))


def _req(k: int, what: str):
    t = k * TICK
    return ModeRequest(header=Header(stamp_ns=t, recv_ns=t, seq=k, source="ground"),
                       request=what)


def _fly(requests: dict[int, str], n: int):
    """Hover 1 s, then a 4 m goto at 0.6 m/s (0.2 m/s^2: at full speed from 3 s to 6.7 s
    into it); `requests` at their ticks. The mode and reference per tick, the diagnostics and
    the mode events."""
    pipe = Pipeline(load(CompanionConfig, {"mission": [
        {"kind": "hover", "target_w": [0, 0, 1], "duration_s": 1.0},
        {"kind": "goto", "target_w": [4, 0, 1], "speed_mps": 0.6},
        {"kind": "hover", "target_w": [4, 0, 1], "duration_s": 1.0}]}))
    rows, diags, events = [], [], []
    for k in range(1, n):
        ins = hover_inputs(k) + ([_req(k, requests[k])] if k in requests else [])
        out = pipe.step(k * TICK, ins)
        dbg = out.debug
        rows.append((pipe.modes.mode, dbg.p_ref_w if dbg else None, dbg.v_ref_w if dbg else None))
        diags.extend((k, d.kind, d.detail) for d in out.diagnostics)
        events.extend((k, e.previous, e.mode, e.reason) for e in out.events)
    return pipe, rows, diags, events


def test_a_hold_mid_goto_resumes_where_it_stopped():
    hold, resume, n = 1250, 2000, 4500  # ticks: the goto at full speed at 5 s, resumed at 8 s
    ref_pipe, ref_rows, _, _ = _fly({}, n)
    pipe, rows, diags, events = _fly({hold: "hold", resume: "resume"}, n + resume - hold)
    assert [(a, b) for _k, a, b, _r in events if _k >= hold] == [
        ("aerial", "failsafe_hold"), ("failsafe_hold", "aerial")], events
    assert "task 1 (goto) from where it stopped" in events[-1][3]
    assert [(k, kind) for k, kind, _ in diags] == [(resume, "resume_accepted")], diags
    # the resume tick's reference is where the hold stopped it, at rest, then it speeds up
    # at the ramp; once up to speed it is the unpaused flight's, 1.5 s (T/2) later
    p_stop, v_stop = ref_rows[hold - 2][1], ref_rows[hold - 2][2]
    assert math.dist(rows[resume - 1][1], p_stop) < 0.6 * TICK * 1e-9 * 2
    assert rows[resume - 1][2] == (0.0, 0.0, 0.0) and v_stop[0] == pytest.approx(0.6)
    speeds = [r[2][0] for r in rows[resume - 1:resume + 750]]
    assert all(b >= a for a, b in zip(speeds, speeds[1:], strict=False))
    assert speeds[375] == pytest.approx(0.3, abs=1e-3) and speeds[-1] == pytest.approx(0.6)
    T = 0.6 / 0.2  # |v| / reference.max_accel_mps2: 3 s
    lag = resume - hold + round(T / 2 / (TICK * 1e-9))
    for k in range(resume + round(T / (TICK * 1e-9)) + 10, len(rows), 50):
        assert math.dist(rows[k][1], ref_rows[k - lag][1]) < 1e-6, k
    assert pipe.mission_done and ref_pipe.mission_done
    assert rows[-1][1] == pytest.approx((4.0, 0.0, 1.0))


def test_resume_refused_with_nothing_to_resume_and_after_a_mission():
    _pipe, _rows, diags, events = _fly({500: "resume", 1250: "hold", 1400: "land",
                                        1450: "resume"}, 1500)
    assert [(k, kind) for k, kind, _ in diags] == [(500, "resume_rejected"),
                                                  (1450, "resume_rejected")]
    assert "nothing to resume: flying the mission (in aerial)" in diags[0][2]
    assert "landing" in diags[1][2]
    assert [b for _k, _a, b, _r in events][-2:] == ["failsafe_hold", "landing"]


def test_a_hold_during_the_approach_resumes_with_the_attach_flown_again():
    pipe = Pipeline(load(CompanionConfig, {
        "surfaces": [{"name": "wall", "point_w": [1.0, 0.0, 1.0], "inclination_deg": 90,
                      "azimuth_deg": 180}],
        "mission": [{"kind": "hover", "target_w": [0, 0, 1], "duration_s": 1.0},
                    {"kind": "attach", "surface": "wall", "target_w": [1.0, 0.0, 1.0]}]}))
    events, refs = [], {}
    for k in range(1, 1500):
        ins = hover_inputs(k) + ([_req(k, {750: "hold", 1000: "resume"}[k])]
                            if k in (750, 1000) else [])
        out = pipe.step(k * TICK, ins)
        events.extend((k, e.previous, e.mode, e.reason) for e in out.events)
        refs[k] = out.debug.p_ref_w if out.debug else None
    seq = [(k, a, b) for k, a, b, _r in events if k >= 250]
    assert seq[0][1:] == ("aerial", "approach")
    assert seq[1:] == [(750, "approach", "failsafe_hold"), (1000, "failsafe_hold", "aerial"),
                       (1000, "aerial", "approach")], seq
    assert "the attach (task 1) again from the hold" in events[-2][3]
    # planned afresh from where the vehicle is (the estimate: still at the start), not
    # continued from where the first approach had got to
    assert math.dist(refs[1000], (0.0, 0.0, 1.0)) < 1e-3 < math.dist(refs[749], refs[1000])
    assert pipe.task_index == 1
