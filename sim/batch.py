"""Run a scenario over many seeds, in parallel processes (each run is independent and seeded)."""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor


def _one(args: tuple[str, int, tuple[str, ...]]) -> dict:
    from companion.app import run_sim

    scenario, seed, overrides = args
    return run_sim(scenario, seed, list(overrides)).metrics


def run_seeds(scenario: str, seeds: list[int], overrides: list[str] = (),
              workers: int | None = None) -> list[dict]:
    jobs = [(scenario, s, tuple(overrides)) for s in seeds]
    workers = workers or min(len(jobs), os.cpu_count() or 1)
    if workers <= 1:
        return [_one(j) for j in jobs]
    with ProcessPoolExecutor(workers) as ex:
        return list(ex.map(_one, jobs))


def worst(runs: list[dict], key: str) -> float:
    return max(r[key] for r in runs)
