"""Composition root: the one place where parts are chosen and wired from the configuration.

`run_sim` drives the pure core in the lockstep simulator (the embedded default); the live
service and the replay (later issues) wire the same `Pipeline` to other adapters here.
"""

from __future__ import annotations

import json
import subprocess
from dataclasses import dataclass
from pathlib import Path

from companion.config.schema import to_dict


def git_revision() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], capture_output=True,
                             text=True, timeout=5, cwd=Path(__file__).resolve().parent)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


@dataclass
class SimOutcome:
    metrics: dict
    result: object  # sim.engine.RunResult
    log_path: Path | None
    log_stats: object | None


def run_sim(scenario: str, seed: int = 0, overrides: list[str] = (),
            log_path: str | Path | None = None, plot_path: str | Path | None = None,
            commands=()) -> SimOutcome:
    """`commands`: ground commands handed to the core at their `recv_ns` (see LockstepSim)."""
    from companion.logging.writer import McapLog
    from sim.engine import LockstepSim
    from sim.metrics import compute
    from sim.scenario import load_scenario

    sc = load_scenario(scenario, list(overrides))
    log = None
    if log_path is not None:
        log_path = Path(log_path)
        log_path.parent.mkdir(parents=True, exist_ok=True)
        meta = {
            "scenario": sc.header.name,
            "seed": seed,
            "git_revision": git_revision(),
            "overrides": json.dumps(list(overrides)),
            "config": json.dumps(to_dict(sc.companion), sort_keys=True),
            "sim_profile": json.dumps(to_dict(sc.profile), sort_keys=True),
        }
        log = McapLog(log_path, meta, sc.companion.log, max_queue=5_000_000)
    try:
        result = LockstepSim(sc, seed, log=log.write if log else None, commands=commands).run()
    finally:
        stats = log.close() if log else None
    metrics = compute(result)
    metrics["log"] = str(log_path) if log_path else None
    if plot_path is not None:
        from sim.plot import plot_run

        Path(plot_path).parent.mkdir(parents=True, exist_ok=True)
        plot_run(result, metrics, plot_path)
        metrics["plot"] = str(plot_path)
    return SimOutcome(metrics, result, log_path, stats)
