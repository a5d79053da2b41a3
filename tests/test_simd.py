"""The hand-written vector loop: each lane must do exactly the scalar loops' IEEE operations."""
import numpy as np
import pytest

from wrenchtab.base.jit import realtime_kernel
from wrenchtab.runtime.kernels.simd import LANES, POSITIONS, cell_sum8


@realtime_kernel
def _sums(values, corners, p_at, w_at, o_at, count, out):
    s = cell_sum8(values, corners, p_at, w_at, o_at, count)
    for r in range(LANES):
        out[r] = s[r]


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("count", [0, 1, 3, 8, 64])
def test_cell_sum8_is_the_scalar_loops_bit_for_bit(rng, count, dtype):
    values = (rng.standard_normal(40000) * 10.0 ** rng.integers(-6, 6, 40000)).astype(dtype)
    corners = np.zeros(200)
    p_at, w_at, o_at = 3, 40, 110
    corners[p_at:p_at + POSITIONS] = rng.standard_normal(POSITIONS)
    corners[p_at + 2] = 0.0  # an unused position
    corners[p_at + POSITIONS:p_at + 2 * POSITIONS] = rng.integers(0, 20000, POSITIONS)
    corners[w_at:w_at + count] = rng.standard_normal(count)
    corners[o_at:o_at + count] = rng.integers(0, 19000, count)
    out = np.full(LANES, np.nan)
    _sums(values, corners, p_at, w_at, o_at, count, out)
    for r in range(LANES):
        total = 0.0  # Python floats: IEEE double, one rounding per multiply and per add, in order
        for p in range(POSITIONS):
            s = 0.0
            b = int(corners[p_at + POSITIONS + p])
            for c in range(count):
                s += corners[w_at + c] * float(values[b + int(corners[o_at + c]) + r])
            total += corners[p_at + p] * s
        assert out[r] == total, (r, out[r], total)
