"""Sparse per-pixel maps of a mask in 8 x 8 blocks: only blocks holding a drivable pixel are
stored, so the kernels' maps fit in the CPU's caches (the default track's 2.5 M pixels need
2,200 blocks).

Every block without a drivable pixel, and a ring of one block around the raster, points at one
shared all-zero block (the last one), so a kernel reads any pixel up to 8 px outside the raster
without a branch: it reads 0, which every map here uses for "blocked".
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

BLOCK_SHIFT = 3
BLOCK = 1 << BLOCK_SHIFT  # pixels per block side
PAD_PX = BLOCK  # the ring of zero blocks around the raster, in pixels


@dataclass(frozen=True, eq=False)
class BlockLayout:
    """Which blocks of a mask are stored, and where."""

    index: np.ndarray  # int32 [hb + 2, wb + 2]: padded block -> stored block (n_blocks: zero)
    rows: np.ndarray  # int64 [n_blocks]: block row of each stored block (unpadded)
    cols: np.ndarray  # int64 [n_blocks]: block column

    @property
    def n_blocks(self) -> int:
        return int(self.rows.shape[0])


def block_layout(mask: np.ndarray) -> BlockLayout:
    """The layout of `mask` (True = drivable): its blocks with a drivable pixel, row-major."""
    h, w = mask.shape
    hb, wb = -(-h // BLOCK), -(-w // BLOCK)
    padded = np.zeros((hb * BLOCK, wb * BLOCK), dtype=bool)
    padded[:h, :w] = mask
    any_free = padded.reshape(hb, BLOCK, wb, BLOCK).any(axis=(1, 3))
    rows, cols = np.nonzero(any_free)
    index = np.full((hb + 2, wb + 2), len(rows), dtype=np.int32)
    index[rows + 1, cols + 1] = np.arange(len(rows), dtype=np.int32)
    return BlockLayout(index, rows.astype(np.int64), cols.astype(np.int64))


def to_blocks(layout: BlockLayout, values: np.ndarray) -> np.ndarray:
    """[n_blocks + 1, 8, 8] copy of the per-pixel map `values` (H, W) in `layout`'s blocks;
    pixels past the raster's edge and the last (zero) block hold 0."""
    h, w = values.shape
    hb, wb = layout.index.shape[0] - 2, layout.index.shape[1] - 2
    padded = np.zeros((hb * BLOCK, wb * BLOCK), dtype=values.dtype)
    padded[:h, :w] = values
    blocks = padded.reshape(hb, BLOCK, wb, BLOCK).transpose(0, 2, 1, 3)
    out = np.zeros((layout.n_blocks + 1, BLOCK, BLOCK), dtype=values.dtype)
    out[:-1] = blocks[layout.rows, layout.cols]
    return out


@numba.njit(cache=True, inline="always")
def raster_shape(index: np.ndarray) -> tuple[int, int]:
    """Rows and columns of the raster, rounded up to whole blocks (the extra pixels read 0)."""
    return (index.shape[0] - 2) * BLOCK, (index.shape[1] - 2) * BLOCK


@numba.njit(cache=True, inline="always")
def block_of(index: np.ndarray, r: int, c: int) -> int:
    """Stored block of pixel (r, c), for -8 <= r < 8 * (index rows - 1) (likewise c)."""
    return index[(r >> BLOCK_SHIFT) + 1, (c >> BLOCK_SHIFT) + 1]


@numba.njit(cache=True, inline="always")
def block_value(index: np.ndarray, table: np.ndarray, r: int, c: int):
    """Pixel (r, c) of the [n_blocks + 1, 8, 8] map `table` (0 outside the stored blocks)."""
    return table[block_of(index, r, c), r & (BLOCK - 1), c & (BLOCK - 1)]
