"""Scenario files (`sim/scenarios/NAME.yaml`): what to fly, where the vehicle starts, and what the
scenario adds to the realism profile.

    name: waypoint-box
    duration_s: 40
    start: {p_w: [0, 0, 1], yaw_deg: 0}
    metrics_from_s: 3          # the first seconds (thrust and bias convergence) are not scored
    companion: {mission: [...]}  # merged over configs/companion.yaml, validated as its config
    sim: {}                      # additions to the profile (planes, scripted faults)
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from companion.config.params import CompanionConfig
from companion.config.schema import (
    ConfigError,
    apply_override,
    config,
    load,
    param,
    read_yaml,
    section,
)
from sim.profile import PROFILE_PATH, SimProfile

SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"
COMPANION_DEFAULT = Path(__file__).resolve().parent.parent / "configs" / "companion.yaml"

Vec3 = tuple[float, float, float]


@config
class Start:
    p_w: Vec3 = param((0.0, 0.0, 1.0), "m", -100.0, 100.0, "initial body-origin position")
    yaw_deg: float = param(0.0, "deg", -180.0, 180.0, "initial heading")


@config
class ScenarioHeader:
    name: str = param("", "", desc="scenario name")
    description: str = param("", "", desc="what it exercises")
    duration_s: float = param(30.0, "s", 0.1, 3600.0, "simulated time")
    metrics_from_s: float = param(3.0, "s", 0.0, 3600.0, "scoring starts here")
    start: Start = section(Start, "initial state")


@dataclass(frozen=True)
class Scenario:
    header: ScenarioHeader
    companion: CompanionConfig
    profile: SimProfile
    companion_raw: dict  # as merged, for the log's metadata
    profile_modified: bool  # a --set touched the profile: the run is not on the realism profile


def scenario_path(name: str) -> Path:
    p = Path(name)
    if p.suffix in (".yaml", ".yml") and p.exists():
        return p
    p = SCENARIO_DIR / f"{name}.yaml"
    if not p.exists():
        known = ", ".join(sorted(s.stem for s in SCENARIO_DIR.glob("*.yaml")))
        raise ConfigError([f"no scenario {name!r} (known: {known})"])
    return p


def list_scenarios() -> list[str]:
    return sorted(s.stem for s in SCENARIO_DIR.glob("*.yaml"))


def load_scenario(name: str, overrides: list[str] = (),
                  companion_file: str | Path = COMPANION_DEFAULT) -> Scenario:
    """`overrides` are KEY=VALUE for the companion config; `sim.KEY=VALUE` changes the profile."""
    path = scenario_path(name)
    raw = read_yaml(path)
    comp = merge(read_yaml(companion_file), raw.pop("companion", None) or {})
    sim_extra = raw.pop("sim", None) or {}
    prof_raw = merge(read_yaml(PROFILE_PATH), sim_extra)
    modified = False
    for ov in overrides:
        if ov.startswith("sim."):
            apply_override(prof_raw, ov[4:])
            modified = True
        else:
            apply_override(comp, ov)
    try:
        header = load(ScenarioHeader, raw)
    except ConfigError as e:
        raise ConfigError(e.problems, str(path)) from None
    try:
        companion = load(CompanionConfig, comp)
    except ConfigError as e:
        raise ConfigError(e.problems, f"{path} (companion)") from None
    try:
        profile = load(SimProfile, prof_raw)
    except ConfigError as e:
        raise ConfigError(e.problems, f"{path} (sim profile)") from None
    return Scenario(header, companion, profile, comp, modified)


def merge(base: dict, extra: dict[str, Any]) -> dict:
    """`extra` over `base`, mappings merged key by key (for config files and scenarios)."""
    out = copy.deepcopy(base)
    for k, v in extra.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out
