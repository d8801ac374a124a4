"""The simulator's block-drawn random streams: `take(k)` hands out exactly what k calls would."""

import numpy as np
import pytest

from sim.noise import BLOCK, Normals, Uniforms


@pytest.mark.parametrize("cls", [Normals, Uniforms])
def test_take_is_k_calls_across_block_boundaries(cls):
    a, b = cls(np.random.default_rng(7)), cls(np.random.default_rng(7))
    got, want = [], []
    sizes = [1, 12, 3, 6, 5] * (3 * BLOCK // 27)  # crosses several block boundaries
    for k in sizes:
        got.extend(a.take(k))
        want.extend(b() for _ in range(k))
    assert got == want
    assert a() == b()  # and the streams stay in step afterwards


def test_take_more_than_a_block_is_refused():
    n = Normals(np.random.default_rng(0))
    n()
    with pytest.raises(ValueError):
        n.take(BLOCK + 1)
