"""Ray casting for batches of cars: cone steps on a precomputed map, exact grid steps near walls.

A ray jumps by the cone map's safe distance for its direction (`sim.cone`) while the way ahead
is clear, then crosses cells one boundary at a time (exact entry distance into the first
non-drivable pixel, to 1e-6 px). Obstacles
(other vehicles, oriented rectangles) are intersected analytically; a ray reads the nearer hit.
Pixel (row r, col c) covers x in [c, c+1), y in [r, r+1); outside the raster is non-drivable.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from memphis_sumo.sim.cone import BLOCK, ConeMap, build_cone_map, cone_value, sector_of
from memphis_sumo.sim.distance import distance_field

# A free pixel with field value d (centre to nearest blocked centre) has no blocked pixel within
# d - sqrt(2) of any point inside it (half a diagonal for the point, half for the blocked square).
SAFE_MARGIN_PX = 1.4143
_EPS = 1e-7
EMPTY_OBSTACLES = np.zeros((0, 5), dtype=np.float64)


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


def safe_field(mask: np.ndarray, dist: np.ndarray | None = None) -> np.ndarray:
    """float32[H, W] the kernels read: free pixels hold how far (px) any point inside them may
    move without meeting a blocked pixel (`distance_field - SAFE_MARGIN_PX`, floored at 0);
    blocked pixels hold -1."""
    mask = np.asarray(mask, dtype=bool)
    if dist is None:
        dist = distance_field(mask)
    out = np.maximum(np.asarray(dist, dtype=np.float32) - np.float32(SAFE_MARGIN_PX), 0)
    out[~mask] = -1.0
    return np.ascontiguousarray(out, dtype=np.float32)


@numba.njit(cache=True, inline="always")
def safe_at(safe: np.ndarray, r: int, c: int) -> float:
    """Safe radius (px) at pixel (r, c) of a `safe_field`, negative if the pixel is blocked."""
    return safe[r, c]


LANES = 16  # rays traced side by side, so the CPU overlaps their dependency chains


@numba.njit(cache=True, inline="always")
def _blocked(block_index: np.ndarray, table: np.ndarray, sector: int, r: int, c: int) -> bool:
    """Whether pixel (r, c) is blocked (or outside the raster), read off the cone map."""
    if r < 0 or c < 0 or r >= block_index.shape[0] * BLOCK or c >= block_index.shape[1] * BLOCK:
        return True
    return cone_value(block_index, table, sector, r, c) == 0


@numba.njit(cache=True)
def trace_rays(
    block_index: np.ndarray,
    table: np.ndarray,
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
    cone map (`block_index`, `table`: see `sim.cone`).

    Each iteration steps by max(cone step, distance to the current cell's boundary): a long
    jump where the cone ahead is clear, an exact cell-by-cell walk next to a wall, with no
    unpredictable branch. A pool of LANES rays advances one iteration each in turn and a
    finished lane takes the next ray, so the CPU overlaps the rays' dependency chains.
    """
    rows = block_index.shape[0] * BLOCK
    cols = block_index.shape[1] * BLOCK
    m = ox.shape[0]
    inv_x = np.empty(m)
    inv_y = np.empty(m)
    off_x = np.empty(m)
    off_y = np.empty(m)
    for k in range(m):
        a = dx[k]
        b = dy[k]
        if abs(a) < 1e-9:  # a ray along an axis: its exit along the other axis is ~never
            a = 1e-9
        if abs(b) < 1e-9:
            b = 1e-9
        inv_x[k] = 1.0 / a
        inv_y[k] = 1.0 / b
        off_x[k] = 1.0 if a > 0.0 else 0.0  # which cell wall the ray exits through
        off_y[k] = 1.0 if b > 0.0 else 0.0
    lane_ray = np.empty(LANES, np.int64)
    lane_t = np.zeros(LANES, np.float64)
    next_ray = 0
    live = 0
    for lane in range(LANES):
        if next_ray < m:
            lane_ray[lane] = next_ray
            next_ray += 1
            live += 1
        else:
            lane_ray[lane] = -1
    while live > 0:
        for lane in range(LANES):
            k = lane_ray[lane]
            if k < 0:
                continue
            t = lane_t[lane]
            px = ox[k] + t * dx[k]
            py = oy[k] + t * dy[k]
            done = False
            if px < 0.0 or py < 0.0 or px >= cols or py >= rows:
                done = True
            else:
                c = int(px)
                r = int(py)
                v = cone_value(block_index, table, sector[k], r, c)
                if v == 0:  # entered a blocked pixel
                    done = True
                else:
                    tx = (c + off_x[k] - px) * inv_x[k]
                    ty = (r + off_y[k] - py) * inv_y[k]
                    exit_t = min(tx, ty)
                    if exit_t > v - 1 and abs(tx - ty) < 1e-5:
                        # leaving through a corner: the nudge below would skip both cells
                        # beside it, so look at them (one blocked: the ray touches it here)
                        cs = c + (1 if off_x[k] > 0.0 else -1)
                        rs = r + (1 if off_y[k] > 0.0 else -1)
                        if _blocked(block_index, table, sector[k], r, cs) or _blocked(
                            block_index, table, sector[k], rs, c
                        ):
                            t += exit_t
                            done = True
                    if not done:
                        t += max(float(v - 1), exit_t) + 1e-6
                        if t >= max_range:
                            t = max_range
                            done = True
            if done:
                out[k] = t
                lane_t[lane] = 0.0
                if next_ray < m:
                    lane_ray[lane] = next_ray
                    next_ray += 1
                else:
                    lane_ray[lane] = -1
                    live -= 1
            else:
                lane_t[lane] = t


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
def _cast_batch(block_index, table, x, y, heading, angles, max_range, obstacles, out) -> None:
    m = x.shape[0] * angles.shape[0]
    ox = np.empty(m)
    oy = np.empty(m)
    dx = np.empty(m)
    dy = np.empty(m)
    sector = np.empty(m, np.int64)
    dist = np.empty(m)
    rays_of_cars(x, y, heading, angles, ox, oy, dx, dy)
    for k in range(m):
        sector[k] = sector_of(dx[k], dy[k], table.shape[0])
    trace_rays(block_index, table, ox, oy, dx, dy, sector, max_range, dist)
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
