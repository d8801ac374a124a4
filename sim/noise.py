"""Random numbers for the 1 kHz loop, drawn from numpy in blocks.

One numpy call per sample costs about a microsecond; drawing 4096 at a time and handing them out
as floats costs a few tens of nanoseconds each, and stays deterministic for a seed.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

BLOCK = 4096


class _Stream:
    __slots__ = ("_draw", "_buf", "_i")

    def __init__(self, draw: Callable[[int], np.ndarray]):
        self._draw = draw
        self._buf: list[float] = []
        self._i = 0

    def __call__(self) -> float:
        if self._i >= len(self._buf):
            self._buf = self._draw(BLOCK).tolist()
            self._i = 0
        x = self._buf[self._i]
        self._i += 1
        return x

    def take(self, k: int) -> list[float]:
        """The next k samples as a list: the same numbers k calls would give, for one call's
        cost (a sensor sample needs up to a dozen)."""
        i = self._i
        j = i + k
        buf = self._buf
        if j <= len(buf):
            self._i = j
            return buf[i:j]
        if k > BLOCK:
            raise ValueError(f"take({k}): at most {BLOCK} samples at a time")
        head = buf[i:]  # the rest of this block, then the start of the next
        self._buf = buf = self._draw(BLOCK).tolist()
        self._i = k - len(head)
        return head + buf[:self._i]


class Normals(_Stream):
    """Standard normal samples."""

    __slots__ = ()

    def __init__(self, rng: np.random.Generator):
        super().__init__(rng.standard_normal)


class Uniforms(_Stream):
    """Uniform samples in [0, 1)."""

    __slots__ = ()

    def __init__(self, rng: np.random.Generator):
        super().__init__(rng.random)
