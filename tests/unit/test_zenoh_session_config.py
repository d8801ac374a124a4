"""The ground link's Zenoh config lockdown (companion.adapters.zenoh.session.build_config):
what it refuses and what it forces, on real zenoh.Config objects (no session opened)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from companion.adapters.zenoh import GroundLink
from companion.adapters.zenoh.session import build_config
from companion.config.params import CompanionConfig
from companion.config.schema import ConfigError, load
from companion.core.clock import MonotonicClock

ZCONF = Path(__file__).resolve().parents[2] / "configs" / "zenoh"
STRICT = {"require_auth": True, "require_acl": True}


def get(conf, key):
    return json.loads(conf.get_json(key))


def write(tmp_path: Path, body: str) -> Path:
    (tmp_path / "users.txt").write_text("gcs:pw\n")
    p = tmp_path / "z.json5"
    p.write_text(body)
    return p


ACL = 'access_control: { enabled: true, default_permission: "deny" }'
AUTH = 'transport: { auth: { usrpwd: { dictionary_file: "users.txt" } } }'


def test_shipped_robot_config_passes_and_is_locked_down(tmp_path):
    shutil.copy(ZCONF / "robot-peer.json5", tmp_path)
    (tmp_path / "credentials.txt").write_text("gcs:pw\n")
    conf = build_config(tmp_path / "robot-peer.json5", listen=["tcp/10.0.0.5:7447"], **STRICT)
    assert get(conf, "listen/endpoints") == ["tcp/10.0.0.5:7447"]
    assert get(conf, "scouting/multicast/enabled") is False
    assert get(conf, "scouting/gossip/enabled") is False
    # relative paths are resolved against the file, so any working directory works
    assert get(conf, "transport/auth/usrpwd/dictionary_file") == str(
        (tmp_path / "credentials.txt").resolve())


def test_zenohs_default_listen_everywhere_is_refused(tmp_path):
    p = write(tmp_path, f'{{ mode: "peer", {AUTH}, {ACL} }}')
    with pytest.raises(ConfigError, match="listen/endpoints: not set, so Zenoh would listen "
                                          "on every interface"):
        build_config(p, **STRICT)
    # the same file with the endpoints given by the companion config passes
    assert get(build_config(p, listen=["tcp/127.0.0.1:7447"], **STRICT),
               "transport/link/protocols") == ["tcp"]


def test_scouting_is_forced_off_and_an_explicit_on_is_refused(tmp_path):
    p = write(tmp_path, f'{{ listen: {{ endpoints: ["tcp/127.0.0.1:1"] }}, {AUTH}, {ACL} }}')
    conf = build_config(p, **STRICT)  # Zenoh's default would be on for both
    assert get(conf, "scouting/multicast/enabled") is False
    assert get(conf, "scouting/gossip/enabled") is False
    p = write(tmp_path, f'{{ listen: {{ endpoints: ["tcp/127.0.0.1:1"] }}, {AUTH}, {ACL}, '
                        'scouting: { multicast: { enabled: true } } }')
    with pytest.raises(ConfigError, match="scouting/multicast/enabled: true, but "
                                          "live.ground.scouting is false"):
        build_config(p, **STRICT)
    assert get(build_config(p, scouting=True, **STRICT), "scouting/multicast/enabled") is True


def test_an_unauthenticated_listener_is_refused(tmp_path):
    p = write(tmp_path, f'{{ listen: {{ endpoints: ["tcp/127.0.0.1:1"] }}, {ACL} }}')
    with pytest.raises(ConfigError, match="tcp/127.0.0.1:1 would take unauthenticated"):
        build_config(p, **STRICT)
    # TLS without mTLS authenticates the robot to the ground, not the ground to the robot
    p = write(tmp_path, f'{{ listen: {{ endpoints: ["tls/127.0.0.1:1"] }}, {ACL} }}')
    with pytest.raises(ConfigError, match="unauthenticated"):
        build_config(p, **STRICT)
    build_config(p, require_acl=True)  # allowed when the companion config says so


def test_no_acl_is_refused(tmp_path):
    p = write(tmp_path, f'{{ listen: {{ endpoints: ["tcp/127.0.0.1:1"] }}, {AUTH} }}')
    with pytest.raises(ConfigError, match="access_control/enabled: false"):
        build_config(p, **STRICT)


def test_missing_files_and_bad_files_are_named(tmp_path):
    p = write(tmp_path, '{ listen: { endpoints: ["tcp/127.0.0.1:1"] }, '
                        'transport: { auth: { usrpwd: { dictionary_file: "nope.txt" } } } }')
    with pytest.raises(ConfigError, match="dictionary_file: no such file"):
        build_config(p)
    with pytest.raises(ConfigError, match="no such file"):
        build_config(tmp_path / "absent.json5")
    bad = write(tmp_path, "{ listen: { endpoints: 5 }, bogus_key: 1 }")
    with pytest.raises(ConfigError, match="not a valid Zenoh config"):
        build_config(bad)


def test_a_client_does_not_listen(tmp_path):
    p = write(tmp_path, '{ mode: "client", listen: { endpoints: ["tcp/127.0.0.1:1"] } }')
    with pytest.raises(ConfigError, match="a client does not listen"):
        build_config(p)
    conf = build_config(ZCONF / "ground.json5", connect=["tcp/10.0.0.5:7447"], user="gcs",
                        password="pw")
    assert get(conf, "connect/endpoints") == ["tcp/10.0.0.5:7447"]
    assert get(conf, "transport/auth/usrpwd/user") == "gcs"


def test_telemetry_faster_than_the_tick_is_refused(tmp_path):
    cfg = load(CompanionConfig, {"tick_hz": 100, "live": {"ground": {"telemetry_hz": 101}}})
    with pytest.raises(ConfigError, match="live.ground.telemetry_hz: 101.0 is above tick_hz "
                                          "100.0"):
        GroundLink(cfg, MonotonicClock())
