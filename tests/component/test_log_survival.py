"""Logs that survive: rotation into complete parts that replay as one run, a disk running low
(the file finished, logging stopped loudly, the loop going on), a file-size limit hit by a real
lockstep run in a subprocess (the real OSError path), then `companion log recover`."""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader

from companion import msgs
from companion.config.params import LogConfig
from companion.logging import reader
from companion.logging.writer import McapLog, part_path, rotated_paths
from companion.replay import replay

REPO = Path(__file__).resolve().parents[2]
GOLDEN_SCENARIO = REPO / "tests" / "replay" / "golden" / "scenario.yaml"
META = {"seed": 3, "scenario": "rotation"}
ENV = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""),
           PYTHONDONTWRITEBYTECODE="1")


def ticks(n: int, t0: int = 1_000_000_000) -> list[tuple[object, int]]:
    """A tick-shaped stream: inputs, then the record and the outputs at the tick time."""
    out = []
    for k in range(n):
        t = t0 + k * 4_000_000
        h = msgs.Header(stamp_ns=t - 1_000_000, recv_ns=t - 500_000, seq=k, source="px4.imu")
        out.append((msgs.ImuSample(header=h, gyro_b=(0.01 * k, 0.2, -0.3),
                                   accel_b=(0.0, 0.1, 9.81)), t - 500_000))
        hc = msgs.Header(stamp_ns=t, recv_ns=t, seq=k + 1, source="core")
        out.append((msgs.TickRecord(header=hc, tick=k + 1, consumed=(("px4.imu", k),)), t))
        out.append((msgs.AttitudeSetpoint(header=hc, q_wb=(1.0, 0.0, 0.0, 0.0),
                                          thrust=0.5 + 1e-4 * k, thrust_n=23.0), t))
    return out


def write(path: Path, items, cfg: LogConfig, backend: str = "thread") -> McapLog:
    log = McapLog(path, META, cfg, backend=backend)
    for m, t in items:
        log.write(m, t)
    log.close()
    return log


def content(paths: list[Path]) -> list[tuple[str, int, int, bytes]]:
    out = []
    for p in paths:
        with open(p, "rb") as f:
            out += [(c.topic, m.log_time, m.sequence, m.data)
                    for _, c, m in make_reader(f).iter_messages(log_time_order=False)]
    return out


@pytest.mark.parametrize("backend", ["thread", "process"])
def test_rotation_by_size_gives_complete_parts_with_the_same_content(tmp_path, backend):
    items = ticks(3000)
    whole = tmp_path / "whole.mcap"
    write(whole, items, LogConfig(chunk_size_bytes=16384))
    rot = tmp_path / "rot.mcap"
    part_path(rot, 99).write_bytes(b"stale part of an earlier run")  # must not be picked up
    cfg = LogConfig(chunk_size_bytes=16384, rotate_size_bytes=100_000)
    st = write(rot, items, cfg, backend).stats()
    parts = rotated_paths(rot)
    assert st.parts == len(parts) >= 3 and not st.failed and st.dropped == 0
    assert st.bytes == sum(p.stat().st_size for p in parts)
    assert len(parts) < 99 and not part_path(rot, 99).exists()
    for p in parts:
        assert reader.is_complete(p)  # every part has its summary and footer
        # a part ends at the first chunk boundary past the limit, before an input
        assert p.stat().st_size < cfg.rotate_size_bytes + 2 * cfg.chunk_size_bytes + 20_000
        meta = reader.read_metadata(p)
        assert meta["run"] == {"seed": "3", "scenario": "rotation"}
        first = next(iter(reader.read_log(p)))
        assert first[0] == "/in/imu"  # a tick's record and outputs never split from it
    assert reader.read_metadata(parts[1])["companion.log"]["part"] == "1"
    assert content(parts) == content([whole])  # sequence numbers go on across parts


def test_rotation_by_log_time_and_the_parts_replay_as_one_run(tmp_path):
    from companion.app import run_sim

    path = tmp_path / "flight.mcap"
    run_sim(str(GOLDEN_SCENARIO), 2, ["log.rotate_period_s=0.5"], log_path=path)
    parts = rotated_paths(path)
    assert len(parts) == 4  # 2 s of log in parts of 0.5 s
    for p in parts:
        times = [t for _, t, _ in reader.read_log(p)]
        assert max(times) - min(times) <= 0.5e9 + 4e6  # the period, and a tick to finish
    rep = replay(path)  # picks up flight.0001.mcap ... itself
    assert rep.exact and rep.ticks == 500, rep.first
    assert replay(parts).ticks == rep.ticks
    # one part alone is not the run: the pipeline's state at its start is missing
    assert not replay(parts[1:]).exact


@pytest.mark.parametrize("backend", ["thread", "process"])
def test_low_disk_space_finishes_the_file_and_stops_logging_loudly(tmp_path, backend, caplog):
    path = tmp_path / "low.mcap"
    errors = []
    # more free space wanted than any disk has: the guard trips at the first flush
    cfg = LogConfig(flush_period_s=0.05, min_free_bytes=1 << 40)
    caplog.set_level(logging.ERROR, logger="companion.log")
    log = McapLog(path, META, cfg, backend=backend, on_error=errors.append)
    items = ticks(400)
    import time

    deadline = time.monotonic() + 10
    k = 0
    while not log.failed and time.monotonic() < deadline:
        m, t = items[k % len(items)]
        log.write(m, t)
        k += 1
        if k % 50 == 0:
            time.sleep(0.005)
    assert log.failed and "free" in log.error and "finished" in log.error
    assert errors == [log.error]
    assert any("MCAP log stopped" in r.getMessage() for r in caplog.records)
    log.write(items[0][0], items[0][1])  # the caller goes on; the log only counts
    st = log.close()
    assert st.failed and st.dropped >= 1
    assert reader.is_complete(path)  # finished before it stopped: a valid file, no recovery
    assert "free" in reader.read_metadata(path)["companion.log.stopped"]["reason"]
    with open(path, "rb") as f:
        assert sum(1 for _ in make_reader(f).iter_messages()) > 0


FSIZE_CHILD = r"""
import json, resource, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG
resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[3]), int(sys.argv[3])))
from companion.app import run_sim
out = run_sim(sys.argv[1], 4, ["log.flush_period_s=0.05", "log.chunk_size_bytes=16384"],
              log_path=sys.argv[2])
st = out.log_stats
print(json.dumps({"failed": st.failed, "error": st.error, "dropped": st.dropped,
                  "ticks": len(out.result.trace.t), "t_end": out.result.trace.t[-1],
                  "track_error_max_m": out.metrics["track_error_max_m"]}))
"""


def test_file_size_limit_stops_the_log_not_the_lockstep_run_and_recover_fixes_it(tmp_path):
    path = tmp_path / "limited.mcap"
    limit = 120_000
    p = subprocess.run([sys.executable, "-c", FSIZE_CHILD, str(GOLDEN_SCENARIO), str(path),
                        str(limit)], capture_output=True, text=True, env=ENV, timeout=120)
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout.strip().splitlines()[-1])
    # the loop flew all of it: 2 s at 250 Hz, on track
    assert res["ticks"] == 500 and res["t_end"] == pytest.approx(1.996)
    assert res["track_error_max_m"] < 0.05
    assert res["failed"] and "File too large" in res["error"] and res["dropped"] > 0
    assert "MCAP log stopped" in p.stderr  # loud: on stderr through the logging module
    assert path.stat().st_size <= limit and not reader.is_complete(path)
    fixed = tmp_path / "fixed.mcap"
    r = subprocess.run([sys.executable, "-m", "companion.cli", "log", "recover", str(path),
                        str(fixed)], capture_output=True, text=True, env=ENV, timeout=60)
    assert r.returncode == 0, r.stderr
    with open(fixed, "rb") as f:
        got = [(c.topic, m.log_time) for _, c, m in make_reader(f).iter_messages()]
    ticks_kept = [t for topic, t in got if topic == "/tick"]
    assert 20 < len(ticks_kept) < 500  # the head of the flight, up to the limit
    assert reader.read_metadata(fixed)["run"]["scenario"] == "golden"
