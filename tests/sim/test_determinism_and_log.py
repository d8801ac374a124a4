"""Same scenario and seed -> the same log content, bit for bit; the log reads back complete."""

import hashlib

from mcap.reader import make_reader

from companion.app import run_sim
from companion.msgs import TOPIC

OVERRIDES = ["mission=[{kind: goto, target_w: [0.5, 0.2, 1.2]}]"]


def _content(path):
    """Every message's topic, log time and bytes, in file order (chunking may differ)."""
    h = hashlib.sha256()
    n = 0
    with open(path, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            h.update(channel.topic.encode())
            h.update(message.log_time.to_bytes(8, "little"))
            h.update(message.data)
            n += 1
    return h.hexdigest(), n


def test_same_seed_same_log_content(tmp_path):
    a = run_sim("nominal-hover", 7, OVERRIDES + ["sim.vehicle.dist_sigma_n=0.1"],
                log_path=tmp_path / "a.mcap")
    b = run_sim("nominal-hover", 7, OVERRIDES + ["sim.vehicle.dist_sigma_n=0.1"],
                log_path=tmp_path / "b.mcap")
    run_sim("nominal-hover", 8, OVERRIDES + ["sim.vehicle.dist_sigma_n=0.1"],
                log_path=tmp_path / "c.mcap")
    ha, na = _content(tmp_path / "a.mcap")
    hb, nb = _content(tmp_path / "b.mcap")
    hc, _ = _content(tmp_path / "c.mcap")
    assert na == nb > 10_000
    assert ha == hb
    assert ha != hc  # a different seed is a different flight
    assert a.metrics["track_error_max_m"] == b.metrics["track_error_max_m"]


def test_log_reads_back_with_every_topic_and_count(tmp_path):
    out = run_sim("nominal-hover", 1, OVERRIDES, log_path=tmp_path / "run.mcap")
    assert not out.log_stats.failed and out.log_stats.dropped == 0
    with open(tmp_path / "run.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        counts = {}
        for _s, ch, _m in reader.iter_messages():
            counts[ch.topic] = counts.get(ch.topic, 0) + 1
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    stats = {summary.channels[cid].topic: n
             for cid, n in summary.statistics.channel_message_counts.items()}
    assert counts == stats
    for topic in ("/in/imu", "/in/attitude", "/in/mocap", "/out/setpoint", "/out/estimate",
                  "/out/control", "/out/mode_event", "/tick"):
        assert counts.get(topic, 0) > 0, topic
    assert counts == {t: n for t, n in out.log_stats.messages.items() if n}
    assert counts["/tick"] == 30 * 250  # one record per tick
    assert set(TOPIC.values()) >= {t for t in counts if not t.startswith("/viz")}
    flat = {k: v for rec in meta.values() for k, v in rec.items()}
    assert flat["scenario"] == "nominal-hover" and flat["seed"] == "1"
    assert "git_revision" in flat and "config" in flat
