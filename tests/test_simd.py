"""The hand-written vector loop: each lane must do exactly the scalar loop's IEEE operations."""
import numpy as np
import pytest

from wrenchtab.kernels.jit import realtime_kernel
from wrenchtab.kernels.simd import LANES, lane_sum8


@realtime_kernel
def _sums(values, base, corners, w_at, o_at, count, out):
    s = lane_sum8(values, base, corners, w_at, o_at, count)
    for r in range(LANES):
        out[r] = s[r]


@pytest.mark.parametrize("count", [0, 1, 3, 8])
def test_lane_sum8_is_the_scalar_loop_bit_for_bit(rng, count):
    values = rng.standard_normal(4000) * 10.0 ** rng.integers(-6, 6, 4000)
    corners = np.zeros(40)
    w_at, o_at, base = 5, 21, 37
    corners[w_at:w_at + count] = rng.standard_normal(count)
    corners[o_at:o_at + count] = rng.integers(0, 3900 - base, count)
    out = np.full(LANES, np.nan)
    _sums(values, base, corners, w_at, o_at, count, out)
    for r in range(LANES):
        s = 0.0  # Python floats: IEEE double, one rounding per multiply and per add, in order
        for c in range(count):
            s += corners[w_at + c] * values[base + int(corners[o_at + c]) + r]
        assert out[r] == s, (r, out[r], s)
