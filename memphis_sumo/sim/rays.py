"""Ray casting for batches of cars: cone steps on a precomputed map, exact grid steps near walls.

A ray jumps by the cone map's safe distance for its direction (`sim.cone`) while the way ahead
is clear, then crosses cells one boundary at a time (exact entry distance into the first
non-drivable pixel, to 1e-6 px). Obstacles (other vehicles, oriented rectangles) are
intersected analytically; a ray reads the nearer hit.
Pixel (row r, col c) covers x in [c, c+1), y in [r, r+1); outside the raster is non-drivable.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from memphis_sumo.sim.blocks import BLOCK, BLOCK_SHIFT, PAD_PX, raster_shape
from memphis_sumo.sim.cone import ConeMap, build_cone_map, sector_of

EMPTY_OBSTACLES = np.zeros((0, 5), dtype=np.float64)
# Jumps shorter than this cost more than walking their cells (measured: 3 is ~8% faster than 0
# on the default track's rays; 5 is slower again).
MIN_JUMP_PX = 3.0


@numba.njit(cache=True, inline="always")
def ray_obb(ox: float, oy: float, dx: float, dy: float, obstacles: np.ndarray, k: int) -> float:
    """Entry distance of a ray into oriented rectangle `obstacles[k]` (inf if missed, 0 inside)."""
    cx = obstacles[k, 0]
    cy = obstacles[k, 1]
    hh = obstacles[k, 2]
    hl = obstacles[k, 3]
    hw = obstacles[k, 4]
    ux = math.cos(hh)
    uy = -math.sin(hh)
    vx = -uy
    vy = ux
    rx = ox - cx
    ry = oy - cy
    t0 = -1e30
    t1 = 1e30
    for axis in range(2):
        if axis == 0:
            o = rx * ux + ry * uy
            d = dx * ux + dy * uy
            half = hl
        else:
            o = rx * vx + ry * vy
            d = dx * vx + dy * vy
            half = hw
        if abs(d) < 1e-12:
            if abs(o) > half:
                return np.inf
        else:
            ta = (-half - o) / d
            tb = (half - o) / d
            if ta > tb:
                ta, tb = tb, ta
            if ta > t0:
                t0 = ta
            if tb < t1:
                t1 = tb
    if t0 < 0.0:
        t0 = 0.0
    if t1 < t0:
        return np.inf
    return t0


# trace_rays' per-ray row: origin (padded px), unit direction, its inverse, the length traced so
# far and the offset of the ray's sector in the flat cone table (a float: exact below 2**53)
_X, _Y, _DX, _DY, _INV_DX, _INV_DY, _T, _BASE = range(8)
_RAY_COLUMNS = 8


@numba.njit(cache=True, inline="always")
def _cell_value(flat: np.ndarray, blocks: np.ndarray, wbp: int, base: int, r: int, c: int) -> int:
    """Cone value of padded cell (r, c) in one sector (`base`: its offset in the flat table).
    The indices are non-negative: as uint64, numba skips its negative-index wrap (~10% faster)."""
    blk = blocks[np.uint64((r >> BLOCK_SHIFT) * wbp + (c >> BLOCK_SHIFT))]
    cell = base + blk * (BLOCK * BLOCK) + (r & (BLOCK - 1)) * BLOCK + (c & (BLOCK - 1))
    return np.int64(flat[np.uint64(cell)])


@numba.njit(cache=True)
def trace_rays(
    block_index: np.ndarray,
    cone_table: np.ndarray,
    ox: np.ndarray,
    oy: np.ndarray,
    dx: np.ndarray,
    dy: np.ndarray,
    sector: np.ndarray,
    max_range: float,
    out: np.ndarray,
) -> None:
    """out[k] = distance (px, capped at max_range) from (ox[k], oy[k]) along unit (dx[k], dy[k])
    to the first blocked pixel, for M rays; `sector[k]` is the ray's direction slice in the
    cone map (`block_index`, `cone_table`: see `sim.cone`).

    A ray jumps by the cone step where it beats both the distance to the cell's boundary and
    MIN_JUMP_PX; otherwise it walks cell by cell (a grid walk that tracks the next x and y
    crossings) until it enters a blocked cell or the cone clears such a jump again. The rays
    advance in passes, one jump (or one walk) each per pass, over a list of the unfinished
    ones: the steps of a pass are independent, so the CPU overlaps their memory reads.
    Positions are shifted by PAD_PX so they stay positive (int() is floor), and the zero ring
    of the block layout ends rays that leave the raster.
    """
    wbp = block_index.shape[1]
    limit_y, limit_x = raster_shape(block_index)
    plane = cone_table.shape[1] * BLOCK * BLOCK  # cells per sector
    flat = cone_table.reshape(-1)
    blocks = block_index.reshape(-1)
    m = ox.shape[0]
    ray = np.empty((m, _RAY_COLUMNS))  # one cache line per ray
    todo = np.empty(m, np.int64)
    n = 0
    for k in range(m):
        a = dx[k]
        b = dy[k]
        if abs(a) < 1e-9:  # a ray along an axis: its exit along the other axis is ~never
            a = 1e-9
        if abs(b) < 1e-9:
            b = 1e-9
        ray[k, _X] = ox[k] + PAD_PX
        ray[k, _Y] = oy[k] + PAD_PX
        ray[k, _DX] = dx[k]
        ray[k, _DY] = dy[k]
        ray[k, _INV_DX] = 1.0 / a
        ray[k, _INV_DY] = 1.0 / b
        ray[k, _T] = 0.0
        ray[k, _BASE] = sector[k] * plane
        if -PAD_PX <= ox[k] < limit_x and -PAD_PX <= oy[k] < limit_y:  # else 0: outside
            todo[n] = k
            n += 1
    while n > 0:
        kept = 0
        for i in range(n):
            k = np.uint64(todo[i])  # unsigned: no negative-index wrap
            tk = ray[k, _T]
            bs = int(ray[k, _BASE])
            px = ray[k, _X] + tk * ray[k, _DX]
            py = ray[k, _Y] + tk * ray[k, _DY]
            c = int(px)
            r = int(py)
            v = _cell_value(flat, blocks, wbp, bs, r, c)
            # ray length to the cell's next x and y boundaries (its right one if dx > 0)
            tx = (c + (1.0 if ray[k, _INV_DX] > 0.0 else 0.0) - px) * ray[k, _INV_DX]
            ty = (r + (1.0 if ray[k, _INV_DY] > 0.0 else 0.0) - py) * ray[k, _INV_DY]
            done = v == 0  # blocked: at the origin, or within 1e-6 px past the end of a jump
            if not done:
                if v - 1 > max(min(tx, ty), MIN_JUMP_PX):
                    tk += v - 1 + 1e-6
                else:
                    tk, done = _walk(
                        flat, blocks, wbp, bs, ray, k, r, c, tk + tx, tk + ty, max_range
                    )
                if tk >= max_range:
                    tk = max_range
                    done = True
            ray[k, _T] = tk
            todo[kept] = k
            kept += 0 if done else 1
        n = kept
    for k in range(m):
        out[k] = ray[k, _T]


@numba.njit(cache=True, inline="always")
def _walk(flat, blocks, wbp, bs, ray, k, r, c, next_x, next_y, max_range):
    """Ray k from padded cell (r, c), crossing x and y boundaries at lengths next_x, next_y:
    (length, True) where it enters a blocked cell (or reaches max_range), else (length, False)
    one cone jump into the first cell whose cone step is worth a jump (see trace_rays)."""
    sx = 1 if ray[k, _INV_DX] > 0.0 else -1
    sy = 1 if ray[k, _INV_DY] > 0.0 else -1
    step_x = abs(ray[k, _INV_DX])  # ray length per cell crossed in x
    step_y = abs(ray[k, _INV_DY])
    while True:
        if abs(next_x - next_y) < 1e-5:
            # leaving through a corner: one blocked cell beside it and the ray touches it here
            if (
                _cell_value(flat, blocks, wbp, bs, r, c + sx) == 0
                or _cell_value(flat, blocks, wbp, bs, r + sy, c) == 0
            ):
                return min(next_x, next_y), True
        if next_x < next_y:
            c += sx
            entry = next_x
            next_x += step_x
        else:
            r += sy
            entry = next_y
            next_y += step_y
        if entry >= max_range:
            return max_range, True
        v = _cell_value(flat, blocks, wbp, bs, r, c)
        if v == 0:
            return entry, True
        if v - 1 > max(min(next_x, next_y) - entry, MIN_JUMP_PX):
            return entry + v - 1 + 1e-6, False


@numba.njit(cache=True)
def rays_of_cars(
    x: np.ndarray,
    y: np.ndarray,
    heading: np.ndarray,
    angles: np.ndarray,
    ox: np.ndarray,
    oy: np.ndarray,
    dx: np.ndarray,
    dy: np.ndarray,
) -> None:
    """Flat ray arrays (N * R) for N origins and R relative angles (car-major order)."""
    n_rays = angles.shape[0]
    for i in range(x.shape[0]):
        for j in range(n_rays):
            k = i * n_rays + j
            a = heading[i] + angles[j]
            ox[k] = x[i]
            oy[k] = y[i]
            dx[k] = math.cos(a)
            dy[k] = -math.sin(a)


@numba.njit(cache=True)
def clip_by_obstacles(
    ox: np.ndarray,
    oy: np.ndarray,
    dx: np.ndarray,
    dy: np.ndarray,
    obstacles: np.ndarray,
    out: np.ndarray,
) -> None:
    """out[k] = min(out[k], entry distance of ray k into any obstacle rectangle)."""
    if obstacles.shape[0] == 0:
        return
    for k in range(ox.shape[0]):
        for j in range(obstacles.shape[0]):
            tk = ray_obb(ox[k], oy[k], dx[k], dy[k], obstacles, j)
            if tk < out[k]:
                out[k] = tk


@numba.njit(cache=True)
def _cast_batch(block_index, cone_table, x, y, heading, angles, max_range, obstacles, out) -> None:
    m = x.shape[0] * angles.shape[0]
    ox = np.empty(m)
    oy = np.empty(m)
    dx = np.empty(m)
    dy = np.empty(m)
    sector = np.empty(m, np.int64)
    dist = np.empty(m)
    rays_of_cars(x, y, heading, angles, ox, oy, dx, dy)
    for k in range(m):
        sector[k] = sector_of(dx[k], dy[k], cone_table.shape[0])
    trace_rays(block_index, cone_table, ox, oy, dx, dy, sector, max_range, dist)
    clip_by_obstacles(ox, oy, dx, dy, obstacles, dist)
    n_rays = angles.shape[0]
    for i in range(x.shape[0]):
        for j in range(n_rays):
            out[i, j] = dist[i * n_rays + j]


def cast_rays(
    mask: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    heading: np.ndarray,
    angles: np.ndarray,
    max_range: float,
    *,
    cone: ConeMap | None = None,
    obstacles: np.ndarray | None = None,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """float32[N, R]: distance (px) from each origin (x[i], y[i]) along heading[i] + angles[j].

    `heading` and `angles` are radians, counter-clockwise in the world (pixel direction
    (cos a, -sin a)). `cone` is `build_cone_map(mask)` (built if omitted: pass it when
    calling repeatedly). `obstacles` is a float64 (K, 5) array of oriented rectangles
    (cx_px, cy_px, heading_rad, half_length_px, half_width_px) that the rays also see.
    """
    if cone is None:
        cone = build_cone_map(mask)
    x = np.atleast_1d(np.asarray(x, dtype=np.float64))
    y = np.atleast_1d(np.asarray(y, dtype=np.float64))
    heading = np.atleast_1d(np.asarray(heading, dtype=np.float64))
    angles = np.atleast_1d(np.asarray(angles, dtype=np.float64))
    obstacles = (
        EMPTY_OBSTACLES
        if obstacles is None
        else np.ascontiguousarray(obstacles, dtype=np.float64).reshape(-1, 5)
    )
    if out is None:
        out = np.empty((x.shape[0], angles.shape[0]), dtype=np.float32)
    _cast_batch(
        cone.block_index, cone.table, x, y, heading, angles, float(max_range), obstacles, out
    )
    return out
