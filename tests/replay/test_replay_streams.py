"""Replay reads the log as a stream: it takes the live service's order (a tick's outputs
logged before its record) as well as the lockstep engine's, a log cut short by a crash, and
shows its progress on long logs."""

from __future__ import annotations

import dataclasses
import io
from pathlib import Path

from companion.config.params import LogConfig
from companion.core.pipeline import Pipeline
from companion.logging import reader
from companion.logging.writer import McapLog
from companion.replay import Progress, config_from_log, replay

GOLDEN = Path(__file__).resolve().parent / "golden" / "golden.mcap"


def _ticks(path: Path):
    """(t, inputs) of every tick of a log, the inputs in the order the tick consumed them."""
    pending, out = {}, []
    for topic, _, m in reader.read_log(path):
        if topic.startswith("/in/"):
            pending[(m.header.source, m.header.seq)] = m
        elif topic == "/tick":
            out.append((m.header.stamp_ns, [pending.pop(tuple(k)) for k in m.consumed]))
    return out


def test_a_log_in_the_live_services_order_replays_exactly(tmp_path):
    # the service logs inputs on arrival and then an Outputs as its parts, the record after
    # the setpoint, goals, estimate and debug (companion/service/runtime.py)
    path = tmp_path / "live.mcap"
    meta = reader.read_metadata(GOLDEN)
    pipe = Pipeline(config_from_log(GOLDEN))
    log = McapLog(path, {"config": meta["run"]["config"]}, LogConfig())
    extra = 0
    for t, inputs in _ticks(GOLDEN):
        for m in inputs:
            log.write(m, m.header.recv_ns)
            if extra < 70 and type(m).__name__ == "ImuSample":  # what a full mailbox dropped
                hdr = dataclasses.replace(m.header, seq=10**6 + extra)
                log.write(dataclasses.replace(m, header=hdr), m.header.recv_ns)
                extra += 1
        log.write(pipe.step(t, inputs), t)
    assert not log.close().failed
    order = [(topic, t) for topic, t, _ in reader.read_log(path)]
    t_sp = next(t for topic, t in order if topic == "/out/setpoint")
    assert order.index(("/out/setpoint", t_sp)) < order.index(("/tick", t_sp))  # live order
    rep = replay(path)
    assert rep.exact and rep.ticks == len(_ticks(GOLDEN)), rep.first
    assert rep.outputs_compared == replay(GOLDEN).outputs_compared
    assert rep.unconsumed_inputs == extra == 70


def test_a_log_cut_short_replays_exactly_up_to_its_end(tmp_path):
    data = GOLDEN.read_bytes()
    full = replay(GOLDEN)
    for frac in (0.3, 0.55, 0.8):
        cut = tmp_path / f"cut{frac}.mcap"
        cut.write_bytes(data[:int(len(data) * frac)])
        rep = replay(cut)
        assert rep.tail_cut and 0 < rep.ticks < full.ticks
        assert rep.exact, rep.first
    assert not full.tail_cut


def test_progress_is_reported_and_drawn_on_stderr():
    calls = []
    rep = replay(GOLDEN, progress=lambda done, total, log_s: calls.append((done, total, log_s)))
    assert len(calls) >= 1 and calls[-1][0] == calls[-1][1] == GOLDEN.stat().st_size
    assert [c[0] for c in calls] == sorted(c[0] for c in calls)
    assert calls[-1][2] == rep.log_span_s
    out = io.StringIO()
    bar = Progress(stream=out, after_s=0.0, every_s=0.0)
    bar(50, 200, 12.5)
    assert "25.0%" in out.getvalue() and "12.5 s of log" in out.getvalue()
    quiet = io.StringIO()
    Progress(stream=quiet, after_s=3600.0)(1, 2, 1.0)  # a short log draws nothing
    assert quiet.getvalue() == ""
