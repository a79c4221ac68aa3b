"""The cone-step map: every stored step is safe (hypothesis vs an exact ray walk), and long
where a corridor lies ahead."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_sim_rays import exact_entry, random_mask

from memphis_sumo.sim.cone import BLOCK, CAP_PX, build_cone_map, sector_of


def cone_step(cone, r: int, c: int, dx: float, dy: float) -> int:
    """The stored step (px) at pixel (r, c) for direction (dx, dy); -1 for a blocked pixel."""
    b = cone.block_index[r // BLOCK + 1, c // BLOCK + 1]
    return int(cone.table[sector_of(dx, dy, cone.sectors), b, r % BLOCK, c % BLOCK]) - 1


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    h=st.integers(8, 50),
    w=st.integers(8, 50),
    density=st.floats(0.0, 0.2),
    sectors=st.sampled_from([1, 3, 8, 64]),
)
def test_every_step_is_safe(seed, h, w, density, sectors):
    """From any point of a drivable pixel, in any direction, the ray travels at least the
    stored step before it enters a blocked pixel (or leaves the raster)."""
    mask = random_mask(seed, h, w, density)
    cone = build_cone_map(mask, sectors)
    rng = np.random.default_rng(seed)
    rows, cols = np.nonzero(mask)
    for _ in range(60):
        i = rng.integers(len(rows))
        r, c = int(rows[i]), int(cols[i])
        x, y = c + rng.random(), r + rng.random()
        a = rng.uniform(-math.pi, math.pi)
        step = cone_step(cone, r, c, math.cos(a), -math.sin(a))
        assert 0 <= step <= CAP_PX
        assert step <= exact_entry(mask, x, y, a, 2.0 * CAP_PX) + 1e-9, (r, c, x, y, a, step)


def test_blocked_pixels_and_empty_blocks_read_blocked():
    mask = np.zeros((40, 40), bool)
    mask[3:9, 2:30] = True
    cone = build_cone_map(mask)
    zero = cone.layout.n_blocks  # the shared all-zero block
    assert cone.block_index[4 + 1, 4 + 1] == zero  # rows 32..39 hold no drivable pixel
    assert cone.block_index[0, 0] == zero  # the ring around the raster
    assert not cone.table[:, zero].any()
    assert cone_step(cone, 2, 5, 1.0, 0.0) == -1
    assert cone_step(cone, 5, 1, 1.0, 0.0) == -1
    assert cone_step(cone, 5, 5, 1.0, 0.0) >= 0


def test_long_steps_down_a_corridor():
    """In a 13-px street the step along it is far longer than the isotropic one (~5 px)."""
    mask = np.zeros((40, 600), bool)
    mask[10:23, :] = True
    along = cone_step(build_cone_map(mask, 64), 16, 100, 1.0, 0.0)
    sphere = cone_step(build_cone_map(mask, 1), 16, 100, 1.0, 0.0)
    assert sphere <= 5
    assert along >= 50


def test_bad_arguments():
    with pytest.raises(ValueError, match="sectors"):
        build_cone_map(np.ones((4, 4), bool), 0)
    with pytest.raises(ValueError, match="2-D"):
        build_cone_map(np.ones(4, bool))
