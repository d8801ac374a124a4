"""Shared helpers of the benchmarks: percentiles, load average, JSON or text output."""

from __future__ import annotations

import json
import os

import numpy as np

import companion  # noqa: F401  (single-threaded BLAS before numpy loads)


def pct(values, q: float) -> float:
    return float(np.percentile(np.asarray(values, dtype=float), q))


def load_average() -> float:
    try:
        return os.getloadavg()[0]
    except OSError:
        return float("nan")


def emit(result: dict, as_json: bool) -> None:
    result.setdefault("load_average", load_average())
    if as_json:
        print(json.dumps(result, sort_keys=True))
    else:
        for k in sorted(result):
            v = result[k]
            print(f"{k:32} {v:.4g}" if isinstance(v, float) else f"{k:32} {v}")
