"""The typed config: defaults valid, every parameter documented, bad files refused clearly."""

import subprocess
import sys

import pytest

from companion.config.params import CompanionConfig
from companion.config.schema import ConfigError, describe, drop_unknown, load, load_file, to_dict
from sim.profile import SimProfile, load_profile


@pytest.mark.parametrize("cls", [CompanionConfig, SimProfile])
def test_every_parameter_has_unit_bounds_and_description(cls):
    rows = list(describe(cls))
    assert len(rows) > 20
    for r in rows:
        assert r["desc"], f"{r['name']} has no description"
        if r["type"] in ("float", "int") or "float" in r["type"]:
            assert r["lo"] is not None and r["hi"] is not None, f"{r['name']} has no bounds"


@pytest.mark.parametrize("cls", [CompanionConfig, SimProfile])
def test_defaults_pass_their_own_validation(cls):
    obj = load(cls, {})
    assert load(cls, to_dict(obj)) == obj


def test_shipped_files_load():
    load_file(CompanionConfig, "configs/companion.yaml")
    prof = load_profile()
    assert prof.mocap.latency_s == 0.006 and prof.vehicle.dist_sigma_n == 0.1


@pytest.mark.parametrize("data, field, words", [
    ({"tick_hz": "fast"}, "tick_hz", "expected a number"),
    ({"tick_hz": 5}, "tick_hz", "below the minimum 50.0"),
    ({"aerial": {"max_tilt_deg": 90}}, "aerial.max_tilt_deg", "above the maximum 60.0"),
    ({"aerial": {"kp_pos": [1, 2]}}, "aerial.kp_pos", "expected 3 values"),
    ({"aerial": {"kp_gain": 1}}, "aerial.kp_gain", "unknown key"),
    ({"aerial": {"compensate_arm": "yes"}}, "aerial.compensate_arm", "expected true or false"),
    ({"mission": [{"kind": "loop"}]}, "mission[0].kind", "not one of hover, goto, circle"),
    ({"ekf": 3}, "ekf", "expected a mapping"),
    ({"log": {"chunk_size_bytes": 1.5}}, "log.chunk_size_bytes", "expected an integer"),
])
def test_bad_values_are_refused_with_field_value_and_reason(data, field, words):
    with pytest.raises(ConfigError) as e:
        load(CompanionConfig, data)
    text = str(e.value)
    assert field in text and words in text


def test_all_problems_reported_at_once():
    with pytest.raises(ConfigError) as e:
        load(CompanionConfig, {"tick_hz": 1, "bogus": 1, "aerial": {"max_tilt_deg": -3}})
    assert len(e.value.problems) == 3


def test_check_config_cli(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("tick_hz: 5000\nekf: {gate_sigma: -1}\n")
    r = subprocess.run([sys.executable, "-m", "companion.cli", "check-config", str(bad)],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert "tick_hz: 5000.0 is above the maximum 1000.0" in r.stderr
    assert "ekf.gate_sigma" in r.stderr
    good = subprocess.run([sys.executable, "-m", "companion.cli", "check-config",
                           "configs/companion.yaml"], capture_output=True, text=True)
    assert good.returncode == 0, good.stderr


def test_not_yaml_is_refused(tmp_path):
    f = tmp_path / "x.yaml"
    f.write_text("tick_hz: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_file(CompanionConfig, f)


def test_a_removed_parameter_in_an_old_logs_config_is_dropped_and_named():
    raw = to_dict(CompanionConfig())
    raw["terrestrial"]["turn_rate_ff"] = 1.0  # a parameter an older version had
    raw["surfaces"] = [{"name": "wall", "point_w": [1, 0, 1], "inclination_deg": 90,
                        "azimuth_deg": 180, "old_key": 3}]
    with pytest.raises(ConfigError):
        load(CompanionConfig, raw)
    assert drop_unknown(CompanionConfig, raw) == ["terrestrial.turn_rate_ff",
                                                  "surfaces[0].old_key"]
    assert load(CompanionConfig, raw).surfaces[0].name == "wall"
