"""A ground mission in the core: which modes take one, and what the pipeline does with it
(pure: a Pipeline stepped by hand with synthetic sensor messages, no simulator)."""

from __future__ import annotations

import pytest

from companion.adapters.zenoh.commands import task_json
from companion.config.params import CompanionConfig, Task
from companion.config.schema import load
from companion.core.pipeline import Pipeline
from companion.modes import manager as modes
from companion.msgs import Header, ImuSample, MissionCommand, MocapPose

TICK = 4_000_000


@pytest.mark.parametrize("mode, started, ok", [
    (modes.READY, False, True), (modes.READY, True, False), (modes.AERIAL, True, True),
    (modes.FAILSAFE_HOLD, True, True), (modes.WAIT, False, False),
    (modes.FAILSAFE, True, False), (modes.LANDING, True, False),
    (modes.APPROACH, True, False), (modes.CONTACT, True, False),
    (modes.TERRESTRIAL, True, False), (modes.FAILSAFE_ATTACHED, True, False),
    (modes.DETACH, True, False)])
def test_only_safe_modes_take_a_mission(mode, started, ok):
    why = modes.refuses_mission(mode, started)
    assert (why is None) == ok, why


def cmd(t_ns, *tasks, append=False, cid="c"):
    return MissionCommand(header=Header(stamp_ns=t_ns, recv_ns=t_ns, seq=t_ns, source="ground"),
                          tasks=tuple(task_json(t) for t in tasks), append=append,
                          command_id=cid)


def hover_inputs(k: int):
    """Still at 1 m: an IMU sample every tick, a mocap pose every other."""
    t = k * TICK
    out = [ImuSample(header=Header(stamp_ns=t, recv_ns=t, seq=k, source="px4.imu"),
                     gyro_b=(0.0, 0.0, 0.0), accel_b=(0.0, 0.0, 9.80665))]
    if k % 2 == 0:
        out.append(MocapPose(header=Header(stamp_ns=t, recv_ns=t, seq=k, source="mocap"),
                             body_id=1, p_w=(0.0, 0.0, 1.0), q_wb=(1.0, 0.0, 0.0, 0.0),
                             valid=True))
    return out


def run(pipe, k0, k1, extra=None):
    diags = []
    for k in range(k0, k1):
        ins = hover_inputs(k) + (extra.pop(k, []) if extra else [])
        diags.extend(pipe.step(k * TICK, ins).diagnostics)
    return diags


def test_pipeline_takes_replaces_appends_and_refuses():
    pipe = Pipeline(load(CompanionConfig, {"mission": [
        {"kind": "hover", "target_w": [0, 0, 1], "duration_s": 100}]}))
    go = Task(kind="goto", target_w=(0.5, 0.0, 1.0), speed_mps=0.3)
    back = Task(kind="hover", target_w=(0.5, 0.0, 1.0), duration_s=5.0)
    bad = Task(kind="detach", surface="nowhere")
    diags = run(pipe, 1, 200, {100: [cmd(100 * TICK, go, cid="go")],
                               150: [cmd(150 * TICK, back, append=True, cid="more")],
                               160: [cmd(160 * TICK, bad, cid="bad")]})
    assert pipe.modes.mode == modes.AERIAL
    kinds = [(d.kind, d.source) for d in diags]
    assert kinds == [("mission_accepted", "ground"), ("mission_accepted", "ground"),
                     ("mission_rejected", "ground")]
    assert "'bad' refused" in diags[2].detail and "nowhere" in diags[2].detail
    assert [t.kind for t in pipe.mission.tasks] == ["goto", "hover"]  # replaced, appended
    assert pipe.task_index == 0  # still flying the goto
    ref = pipe.step(200 * TICK, hover_inputs(200)).debug.p_ref_w
    assert 0.0 < ref[0] < 0.5  # on its way to the waypoint
    pipe.modes.request(201 * TICK, "land")
    (d,) = pipe.step(201 * TICK, hover_inputs(201) + [cmd(201 * TICK, go, cid="late")]) \
        .diagnostics
    assert d.kind == "mission_rejected" and "landing" in d.detail
