"""The golden replay log: a short committed log (golden/golden.mcap) whose exact replay must
match. When the pipeline's behaviour changes, the test fails with the first differing message
field by field; if the change is intended, regenerate the log (one command, below) and commit it.
"""

from __future__ import annotations

import sys
from pathlib import Path

import orjson
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from companion.config.schema import ConfigError
from companion.logging import reader
from companion.replay import replay

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import make_golden  # noqa: E402

GOLDEN = make_golden.GOLDEN
REGENERATE = "python tests/replay/make_golden.py"


def test_golden_log_replays_exactly():
    try:
        rep = replay(GOLDEN)
    except (ConfigError, ValueError, KeyError) as e:
        pytest.fail(f"the golden log no longer loads ({type(e).__name__}: {e}).\nIf the "
                    f"config or message change is intended, regenerate it: {REGENERATE}")
    assert rep.ticks >= 150 and rep.outputs_compared >= 4 * rep.ticks
    hint = f"\nIf this change of behaviour is intended, regenerate the log: {REGENERATE}"
    assert rep.missing_inputs == 0, f"{rep.missing_inputs} logged inputs not found{hint}"
    assert rep.mismatches == 0, f"{rep.mismatches} outputs differ; " \
        f"{rep.first.describe()}{hint}"


def test_golden_file_is_small_and_a_complete_mcap():
    assert GOLDEN.stat().st_size < make_golden.MAX_BYTES
    with open(GOLDEN, "rb") as f:
        r = make_reader(f)
        summary = r.get_summary()
        topics = {c.topic for c in summary.channels.values()}
        meta = {m.name: m.metadata for m in r.iter_metadata()}
    assert {"/in/imu", "/in/mocap", "/tick", "/out/setpoint", "/out/mode_event"} <= topics
    assert meta["run"]["scenario"] == "golden"
    # the flight goes through the modes and the arm moves: the replay covers more than a hover
    events = [m for t, _, m in reader.read_log(GOLDEN) if t == "/out/mode_event"]
    assert [e.mode for e in events][-1] == "aerial"
    goals = [m.q for t, _, m in reader.read_log(GOLDEN) if t == "/out/joint_goals"]
    assert goals[0] != goals[-1]


def _tampered(src: Path, dst: Path, topic: str, index: int, edit) -> None:
    """A copy of `src` with the `index`-th message on `topic` changed by `edit(dict)`, written
    with the mcap library (records in the same order, metadata kept)."""
    with open(src, "rb") as f, open(dst, "wb") as out:
        r = make_reader(f)
        w = Writer(out)
        w.start()
        for m in r.iter_metadata():
            w.add_metadata(m.name, dict(m.metadata))
        ids: dict[int, int] = {}
        schema_ids: dict[int, int] = {}
        seen = 0
        for schema, ch, msg in r.iter_messages(log_time_order=False):
            if ch.id not in ids:
                if schema.id not in schema_ids:
                    schema_ids[schema.id] = w.register_schema(schema.name, schema.encoding,
                                                              schema.data)
                ids[ch.id] = w.register_channel(ch.topic, ch.message_encoding,
                                                schema_ids[schema.id])
            data = msg.data
            if ch.topic == topic:
                if seen == index:
                    d = orjson.loads(data)
                    edit(d)
                    data = orjson.dumps(d)
                seen += 1
            w.add_message(ids[ch.id], msg.log_time, data, msg.publish_time, msg.sequence)
        w.finish()


def test_a_changed_output_is_caught_and_its_field_named(tmp_path, capsys):
    # the log says one thing, the pipeline another: what a change of behaviour looks like
    bad = tmp_path / "tampered.mcap"
    k = 120
    _tampered(GOLDEN, bad, "/out/setpoint", k, lambda d: d.update(thrust=d["thrust"] + 1e-9))
    rep = replay(bad)
    assert rep.mismatches == 1 and rep.missing_inputs == 0
    d = rep.first
    assert d.topic == "/out/setpoint" and d.field == "thrust"
    assert [p for p, _, _ in d.diffs] == ["thrust"]
    _, logged, replayed = d.diffs[0]
    assert logged == pytest.approx(replayed + 1e-9, abs=1e-15) and logged != replayed
    text = d.describe()
    assert "/out/setpoint" in text and "thrust" in text and f"tick {d.tick}" in text

    from companion.cli import main

    png = tmp_path / "summary.png"
    assert main(["replay", str(bad), "--plot", str(png), "--progress", "never"]) == 1
    out = capsys.readouterr().out
    assert "1 differ" in out and "thrust: logged" in out
    assert png.stat().st_size > 10_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["replay", str(GOLDEN), "--json", "--progress", "never"]) == 0
    res = orjson.loads(capsys.readouterr().out)
    assert res["exact"] and res["mismatches"] == 0
    assert res["ticks"] == rep.ticks and res["decode_p50_us"] > 0 and res["step_p50_us"] > 0


def test_a_field_the_log_lacks_is_named(tmp_path):
    bad = tmp_path / "old.mcap"
    _tampered(GOLDEN, bad, "/out/estimate", 0, lambda d: d.pop("healthy"))
    rep = replay(bad)  # a message this code cannot read back: still a named difference
    assert rep.mismatches == 1 and rep.first.topic == "/out/estimate"
    assert rep.first.diffs == [("healthy", "<absent>", True)]
    _tampered(GOLDEN, bad, "/out/estimate", 5, lambda d: d.update(extra=1.5))
    rep = replay(bad)
    assert rep.mismatches == 1
    assert rep.first.diffs == [("extra", 1.5, "<absent>")]


def test_a_last_bit_difference_is_float_drift_not_a_mismatch(tmp_path):
    """Another machine's math kernels round the last bit differently: such an output is
    counted apart (float_drift), and the replay is still exact, though not bit for bit."""
    import math

    bad = tmp_path / "ulp.mcap"
    _tampered(GOLDEN, bad, "/out/setpoint", 0,  # the first: before any machine's drift
              lambda d: d.update(thrust=math.nextafter(d["thrust"], 1.0)))
    base = replay(GOLDEN)
    rep = replay(bad)
    assert rep.exact and rep.mismatches == 0
    assert rep.float_drift == base.float_drift + 1 and not rep.bit_exact
    assert 0.0 < rep.float_drift_max_rel < 1e-9
