"""The sparse block layout: stored blocks read back their pixels, everything else reads 0."""

from __future__ import annotations

import numba
import numpy as np

from memphis_sumo.sim.blocks import BLOCK, PAD_PX, block_layout, block_value, to_blocks


@numba.njit
def read_all(index, table, rows, cols):
    out = np.empty((rows.shape[0],), np.int64)
    for k in range(rows.shape[0]):
        out[k] = block_value(index, table, rows[k], cols[k])
    return out


def test_round_trip_and_zero_outside():
    rng = np.random.default_rng(0)
    mask = np.zeros((37, 45), bool)  # not a multiple of 8: the last blocks are partial
    mask[3:20, 5:40] = rng.random((17, 35)) > 0.3
    values = rng.integers(1, 256, size=mask.shape).astype(np.uint8) * mask
    layout = block_layout(mask)
    table = to_blocks(layout, values)
    zero = layout.n_blocks
    assert table.shape == (zero + 1, BLOCK, BLOCK) and not table[zero].any()
    # every pixel within PAD_PX of the raster: the value inside, 0 outside
    r, c = np.mgrid[-PAD_PX : mask.shape[0] + 3, -PAD_PX : mask.shape[1] + 3]
    got = read_all(layout.index, table, r.ravel(), c.ravel()).reshape(r.shape)
    inside = (r >= 0) & (r < mask.shape[0]) & (c >= 0) & (c < mask.shape[1])
    expect = np.zeros(r.shape, np.int64)
    expect[inside] = values[r[inside], c[inside]]
    np.testing.assert_array_equal(got, expect)
    # only blocks with a drivable pixel are stored
    h, w = mask.shape
    free_blocks = sum(
        mask[i : i + 8, j : j + 8].any() for i in range(0, h, 8) for j in range(0, w, 8)
    )
    assert zero == free_blocks
