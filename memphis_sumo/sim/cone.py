"""Cone-step map: per drivable pixel and direction sector, how far a ray may jump safely.

Sphere tracing on the isotropic distance field crawls along corridors: a ray down the middle of
a 13-px street may only step ~6 px at a time, because a wall is 6 px away to the side. The cone
map stores, for each drivable pixel and each of `sectors` equal slices of direction, a distance
that a ray starting anywhere in the pixel and pointing anywhere in the slice can travel without
entering a blocked pixel (cone step mapping, as in relief rendering, on a 2-D mask). Along a
street that is tens to hundreds of pixels.

Why it is safe: a ray from q = cell + u (u in [0, 1)^2) meets blocked pixel o only at distances t
with t * d inside the open 2 x 2 square centred on o - cell. The stored value is the distance
from the origin to the nearest such square that meets the slice, taken over the blocked pixels
that touch a drivable one (8-neighbourhood): the first blocked pixel a ray enters always does.

Layout: the sparse 8 x 8 blocks of `sim.blocks`; `table[sectors, n_blocks + 1, 8, 8]` (uint8)
holds 0 for a blocked pixel, else min(floor(distance), CAP_PX) + 1. Sector-major, so a ray (one
sector) walking within a block reads one cache line. With one sector the map is the isotropic
distance field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from memphis_sumo.sim.blocks import BLOCK, BlockLayout, block_layout, to_blocks
from memphis_sumo.sim.distance import safe_distance

CAP_PX = 254  # longest stored step (uint8 holds CAP_PX + 1)
DEFAULT_SECTORS = 64
# Above this many drivable pixels the per-sector map costs seconds to build: use one sector
# (the isotropic distance field), which builds in milliseconds and is exact, only slower.
MAX_CONE_PIXELS = 400_000
_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True, eq=False)
class ConeMap:
    """The arrays the ray kernel reads (see the module docstring)."""

    layout: BlockLayout
    table: np.ndarray  # uint8 [sectors, n_blocks + 1, 8, 8]

    @property
    def block_index(self) -> np.ndarray:
        return self.layout.index

    @property
    def sectors(self) -> int:
        return int(self.table.shape[0])


@numba.njit(cache=True, inline="always")
def sector_of_angle(a: float, sectors: int) -> int:
    """Direction slice of pixel-space angle `a` (radians, any turn: wrapped to [0, 2 pi))."""
    a -= _TWO_PI * math.floor(a / _TWO_PI)
    s = int(a * (sectors / _TWO_PI))
    return s if s < sectors else sectors - 1


@numba.njit(cache=True, inline="always")
def sector_of(dx: float, dy: float, sectors: int) -> int:
    """Direction slice of pixel-space direction (dx, dy): angle atan2(dy, dx)."""
    return sector_of_angle(math.atan2(dy, dx), sectors)


@numba.njit(cache=True)
def _offset_table(reach: int, sectors: int):
    """For every integer offset (dx, dy) within +-reach: the distance from the origin to the open
    2 x 2 square centred on it, and the slices its angular span touches (first, count)."""
    n = 2 * reach + 1
    dist = np.empty((n, n), np.float32)
    first = np.empty((n, n), np.int16)
    count = np.empty((n, n), np.int16)
    width = _TWO_PI / sectors
    for iy in range(n):
        oy = iy - reach
        for ix in range(n):
            ox = ix - reach
            gx = max(abs(ox) - 1.0, 0.0)
            gy = max(abs(oy) - 1.0, 0.0)
            dist[iy, ix] = math.sqrt(gx * gx + gy * gy)
            if ox == 0 and oy == 0:  # only the blocked pixel itself: never a drivable cell
                first[iy, ix] = 0
                count[iy, ix] = sectors
                continue
            centre = math.atan2(oy, ox)
            lo = math.inf
            hi = -math.inf
            for cx in (ox - 1.0, ox + 1.0):
                for cy in (oy - 1.0, oy + 1.0):
                    if cx == 0.0 and cy == 0.0:
                        continue
                    rel = math.atan2(cy, cx) - centre
                    if rel > math.pi:
                        rel -= _TWO_PI
                    elif rel < -math.pi:
                        rel += _TWO_PI
                    lo = min(lo, rel)
                    hi = max(hi, rel)
            a0 = centre + lo - 1e-9
            a1 = centre + hi + 1e-9
            s0 = int(math.floor(a0 / width))
            s1 = int(math.floor(a1 / width))
            c = min(s1 - s0 + 1, sectors)
            first[iy, ix] = s0 % sectors
            count[iy, ix] = c
    return dist, first, count


@numba.njit(cache=True)
def _boundary_pixels(blocked: np.ndarray):
    """(row, col) in padded coordinates of blocked pixels with a drivable 8-neighbour."""
    h, w = blocked.shape
    rows = []
    cols = []
    for r in range(h):
        for c in range(w):
            if not blocked[r, c]:
                continue
            touch = False
            for dr in range(-1, 2):
                for dc in range(-1, 2):
                    rr = r + dr
                    cc = c + dc
                    if 0 <= rr < h and 0 <= cc < w and not blocked[rr, cc]:
                        touch = True
            if touch:
                rows.append(r)
                cols.append(c)
    return np.array(rows, np.int64), np.array(cols, np.int64)


@numba.njit(cache=True, parallel=True)
def _fill_table(
    blocked, block_rows, block_cols, tile_start, tile_rows, tile_cols, n_tile_c, reach, sectors,
    off_dist, off_first, off_count, table,
):  # fmt: skip
    """Cone values of every pixel of the listed blocks (padded coordinates are block * 8 + 1)."""
    n_tile_r = (tile_start.shape[0] - 1) // n_tile_c
    near_px = CAP_PX + 2  # a boundary pixel farther than this from a cell cannot matter
    for b in numba.prange(block_rows.shape[0]):
        r_lo = block_rows[b] * BLOCK + 1  # the block's first pixel, padded coordinates
        c_lo = block_cols[b] * BLOCK + 1
        t_r0 = max(0, (r_lo - near_px) // BLOCK)
        t_r1 = min(n_tile_r - 1, (r_lo + BLOCK - 1 + near_px) // BLOCK)
        t_c0 = max(0, (c_lo - near_px) // BLOCK)
        t_c1 = min(n_tile_c - 1, (c_lo + BLOCK - 1 + near_px) // BLOCK)
        # gather the boundary pixels within reach of the block once, for its 64 pixels
        total = 0
        for tr in range(t_r0, t_r1 + 1):
            total += tile_start[tr * n_tile_c + t_c1 + 1] - tile_start[tr * n_tile_c + t_c0]
        near_r = np.empty(total, np.int64)
        near_c = np.empty(total, np.int64)
        n_near = 0
        for tr in range(t_r0, t_r1 + 1):
            for k in range(tile_start[tr * n_tile_c + t_c0], tile_start[tr * n_tile_c + t_c1 + 1]):
                gy = max(r_lo - tile_rows[k], tile_rows[k] - (r_lo + BLOCK - 1), 0)
                gx = max(c_lo - tile_cols[k], tile_cols[k] - (c_lo + BLOCK - 1), 0)
                if gx * gx + gy * gy < near_px * near_px:
                    near_r[n_near] = tile_rows[k]
                    near_c[n_near] = tile_cols[k]
                    n_near += 1
        best = np.empty(sectors, np.float32)
        for pr in range(BLOCK):
            for pc in range(BLOCK):
                r = r_lo + pr
                c = c_lo + pc
                if r >= blocked.shape[0] - 1 or c >= blocked.shape[1] - 1 or blocked[r, c]:
                    for s in range(sectors):
                        table[s, b, pr, pc] = 0
                    continue
                best[:] = CAP_PX
                for k in range(n_near):
                    oy = near_r[k] - r
                    ox = near_c[k] - c
                    d = off_dist[oy + reach, ox + reach]
                    if d >= CAP_PX:
                        continue
                    s = off_first[oy + reach, ox + reach]
                    for _ in range(off_count[oy + reach, ox + reach]):
                        if d < best[s]:
                            best[s] = d
                        s += 1
                        if s == sectors:
                            s = 0
                for s in range(sectors):
                    table[s, b, pr, pc] = np.uint8(int(best[s]) + 1)


def _isotropic_table(mask: np.ndarray, layout: BlockLayout) -> np.ndarray:
    """One-sector table from the exact distance field (sphere tracing)."""
    value = (np.minimum(np.floor(safe_distance(mask)), CAP_PX) + 1).astype(np.uint8)
    value[~mask] = 0
    return to_blocks(layout, value)[None]


def build_cone_map(mask: np.ndarray, sectors: int | None = None) -> ConeMap:
    """The cone map of `mask` (True = drivable). `sectors=None` picks DEFAULT_SECTORS, or one
    sector (the isotropic field) when the mask has more than MAX_CONE_PIXELS drivable pixels."""
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 2:
        raise ValueError(f"mask must be 2-D, got shape {mask.shape}")
    if sectors is None:
        sectors = DEFAULT_SECTORS if int(mask.sum()) <= MAX_CONE_PIXELS else 1
    if not 1 <= sectors <= 1024:
        raise ValueError(f"sectors: expected 1..1024, got {sectors}")
    layout = block_layout(mask)
    if sectors == 1:
        return ConeMap(layout, _isotropic_table(mask, layout))
    h, w = mask.shape
    blocked = np.ones((h + 2, w + 2), dtype=np.bool_)  # outside the raster is blocked
    blocked[1:-1, 1:-1] = ~mask
    rows, cols = _boundary_pixels(blocked)
    n_tile_r, n_tile_c = -(-(h + 2) // BLOCK), -(-(w + 2) // BLOCK)
    tile = (rows // BLOCK) * n_tile_c + cols // BLOCK
    order = np.argsort(tile, kind="stable")
    tile_start = np.searchsorted(tile[order], np.arange(n_tile_r * n_tile_c + 1)).astype(np.int64)
    reach = CAP_PX + 2 + BLOCK  # largest offset from a cell to a boundary pixel gathered for it
    off_dist, off_first, off_count = _offset_table(reach, sectors)
    table = np.zeros((sectors, layout.n_blocks + 1, BLOCK, BLOCK), dtype=np.uint8)
    _fill_table(
        blocked,
        layout.rows,
        layout.cols,
        tile_start,
        rows[order],
        cols[order],
        n_tile_c,
        reach,
        sectors,
        off_dist,
        off_first,
        off_count,
        table,
    )
    return ConeMap(layout, table)
