"""Random numbers for the 1 kHz loop, drawn from numpy in blocks.

One numpy call per sample costs about a microsecond; drawing 4096 at a time and handing them out
as floats costs a few tens of nanoseconds each, and stays deterministic for a seed.
"""

from __future__ import annotations

import numpy as np


class Normals:
    __slots__ = ("_rng", "_buf", "_i")

    def __init__(self, rng: np.random.Generator):
        self._rng = rng
        self._buf: list[float] = []
        self._i = 0

    def __call__(self) -> float:
        if self._i >= len(self._buf):
            self._buf = self._rng.standard_normal(4096).tolist()
            self._i = 0
        x = self._buf[self._i]
        self._i += 1
        return x


class Uniforms:
    __slots__ = ("_rng", "_buf", "_i")

    def __init__(self, rng: np.random.Generator):
        self._rng = rng
        self._buf: list[float] = []
        self._i = 0

    def __call__(self) -> float:
        """Uniform in [0, 1)."""
        if self._i >= len(self._buf):
            self._buf = self._rng.random(4096).tolist()
            self._i = 0
        x = self._buf[self._i]
        self._i += 1
        return x
