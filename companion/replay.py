"""Replay an MCAP log through the pipeline, at the logged ticks, with exactly the logged inputs.

Every tick's `TickRecord` names the inputs it consumed, as (source, seq) in the order they were
applied, and every input is in the log, so a replay hands a fresh `Pipeline` (built from the
config in the log's metadata, or another one) the same messages at the same `t_ns`:
- exact mode: each output is re-encoded and compared byte for byte with the logged one; the
  first difference is reported (topic, tick, field), so a code change shows up as a diff;
- counterfactual mode (`overrides`, another config): the same inputs, changed parameters; the
  report says how the outputs moved (setpoint attitude and thrust, estimate, reference).
The inputs are the logged ones whatever the outputs do, so a counterfactual run is open loop:
it answers "what would the core have commanded", not "where would the vehicle have gone".
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path

from companion.config.params import CompanionConfig
from companion.config.schema import apply_override, load
from companion.core.pipeline import Pipeline
from companion.dynamics.frames import qangle
from companion.logging import codec
from companion.logging.reader import read_log, read_metadata
from companion.msgs import TOPIC, Outputs, TickRecord

INPUT_TOPICS = {t for cls, t in TOPIC.items() if t.startswith("/in/")}
OUTPUT_TOPICS = {t for cls, t in TOPIC.items() if t.startswith("/out/")}


@dataclass
class Difference:
    tick: int
    t_ns: int
    topic: str
    field: str
    logged: object
    replayed: object


@dataclass
class ReplayReport:
    ticks: int = 0
    outputs_compared: int = 0
    mismatches: int = 0
    first: Difference | None = None
    missing_inputs: int = 0
    wall_s: float = 0.0
    log_span_s: float = 0.0
    # counterfactual: how far the replayed outputs moved from the logged ones
    setpoint_angle_max_deg: float = 0.0
    thrust_diff_max: float = 0.0
    estimate_pos_diff_max_m: float = 0.0
    per_topic: dict = field(default_factory=dict)

    @property
    def exact(self) -> bool:
        return self.mismatches == 0 and self.missing_inputs == 0

    @property
    def replay_rtf(self) -> float:
        return self.log_span_s / self.wall_s if self.wall_s > 0 else math.inf


def config_from_log(path: Path, overrides: list[str] = ()) -> CompanionConfig:
    meta = read_metadata(path)
    raw = None
    for rec in meta.values():
        if "config" in rec:
            raw = json.loads(rec["config"])
    if raw is None:
        raise ValueError(f"{path}: no config in the log's metadata")
    for ov in overrides:
        apply_override(raw, ov)
    return load(CompanionConfig, raw)


def replay(path: str | Path, overrides: list[str] = (), cfg: CompanionConfig | None = None,
           progress: Callable[[int, int], None] | None = None) -> ReplayReport:
    path = Path(path)
    exact = cfg is None and not overrides
    cfg = cfg or config_from_log(path, list(overrides))
    pipe = Pipeline(cfg)
    pending: dict[tuple[str, int], object] = {}
    rep = ReplayReport()
    t_first = t_last = None
    wall0 = time.perf_counter()
    # a tick's outputs are logged at the tick's time, its inputs before it at their arrival
    ticks: list[TickRecord] = []
    outputs: dict[int, dict[str, list]] = {}
    for topic, t, msg in read_log(path):
        if topic in INPUT_TOPICS:
            pending[(msg.header.source, msg.header.seq)] = msg
        elif topic == "/tick":
            ticks.append(msg)
        elif topic in OUTPUT_TOPICS:
            outputs.setdefault(t, {}).setdefault(topic, []).append(msg)
    total = len(ticks)
    for i, rec in enumerate(ticks):
        outs = outputs.get(rec.header.stamp_ns, {})
        t = rec.header.stamp_ns
        t_first = t if t_first is None else t_first
        t_last = t
        inputs = []
        for key in rec.consumed:
            msg = pending.pop(tuple(key), None)
            if msg is None:
                rep.missing_inputs += 1
            else:
                inputs.append(msg)
        out = pipe.step(t, inputs)
        rep.ticks += 1
        _compare(rep, rec.tick, t, out, outs, exact)
        if progress is not None and i % 2500 == 0:
            progress(i, total)
    rep.wall_s = time.perf_counter() - wall0
    rep.log_span_s = 0.0 if t_first is None else (t_last - t_first) * 1e-9
    return rep


def _parts(out: Outputs) -> dict[str, list]:
    d: dict[str, list] = {}
    for msg in (out.estimate, out.setpoint, out.joint_goals, out.debug, *out.events):
        if msg is not None:
            d.setdefault(TOPIC[type(msg)], []).append(msg)
    return d


def _compare(rep: ReplayReport, tick: int, t: int, out: Outputs, logged: dict,
             exact: bool) -> None:
    mine = _parts(out)
    for topic in sorted(set(mine) | set(logged)):
        a, b = logged.get(topic, []), mine.get(topic, [])
        rep.per_topic[topic] = rep.per_topic.get(topic, 0) + len(b)
        for k in range(max(len(a), len(b))):
            rep.outputs_compared += 1
            la = a[k] if k < len(a) else None
            lb = b[k] if k < len(b) else None
            if la is not None and lb is not None and codec.encode(la) == codec.encode(lb):
                continue
            if la is not None and lb is not None and not exact:
                _moved(rep, topic, la, lb)
            rep.mismatches += 1
            if rep.first is None:
                rep.first = _first_field(tick, t, topic, la, lb)


def _moved(rep: ReplayReport, topic: str, a, b) -> None:
    if topic == "/out/setpoint":
        rep.setpoint_angle_max_deg = max(rep.setpoint_angle_max_deg,
                                         math.degrees(qangle(a.q_wb, b.q_wb)))
        rep.thrust_diff_max = max(rep.thrust_diff_max, abs(a.thrust - b.thrust))
    elif topic == "/out/estimate":
        rep.estimate_pos_diff_max_m = max(rep.estimate_pos_diff_max_m, math.dist(a.p_w, b.p_w))


def _first_field(tick: int, t: int, topic: str, a, b) -> Difference:
    if a is None or b is None:
        return Difference(tick, t, topic, "<message>", a, b)
    for f in fields(a):
        va, vb = getattr(a, f.name), getattr(b, f.name)
        if repr(va) != repr(vb):  # repr round-trips floats exactly, -0.0 and NaN included
            return Difference(tick, t, topic, f.name, va, vb)
    return Difference(tick, t, topic, "<encoding>", a, b)
