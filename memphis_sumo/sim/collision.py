"""Footprint collision of the car's rectangle: against the mask, and against other vehicles (SAT).

Against the mask the rectangle is sampled on a grid of at most `SAMPLE_PX` spacing (edges
included) wherever the distance field cannot clear it outright, which skips almost every step. Against
oriented rectangles the separating-axis test is exact.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from memphis_sumo.sim.rays import EMPTY_OBSTACLES, safe_at, safe_field

SAMPLE_PX = 0.5  # grid spacing of footprint samples [px]; a miss needs a sliver under this


@numba.njit(cache=True, inline="always")
def _blocked(safe: np.ndarray, px: float, py: float) -> bool:
    if px < 0.0 or py < 0.0 or px >= safe.shape[1] or py >= safe.shape[0]:
        return True
    return safe[int(py), int(px)] < 0.0


@numba.njit(cache=True)
def footprint_hits_mask(
    safe: np.ndarray, x: float, y: float, h: float, hl: float, hw: float
) -> bool:
    """True if the rectangle (centre x, y px; heading h; half length/width px) touches a blocked pixel.

    The rectangle is cut into slabs across its length, each inside a disc; a slab whose disc
    the safe field clears is skipped, the others are sampled on a grid of SAMPLE_PX spacing.
    `safe` is `rays.safe_field(mask)`.
    """
    ux = math.cos(h)
    uy = -math.sin(h)
    vx = -uy
    vy = ux
    n_slabs = max(1, int(math.ceil(hl / max(hw, 1e-9))))
    sl = hl / n_slabs  # half length of a slab
    radius = math.sqrt(sl * sl + hw * hw)
    nv = int(math.ceil(2.0 * hw / SAMPLE_PX)) + 1
    nu = int(math.ceil(2.0 * sl / SAMPLE_PX)) + 1
    for k in range(n_slabs):
        ac = -hl + (2 * k + 1) * sl
        px = x + ac * ux
        py = y + ac * uy
        if _blocked(safe, px, py):
            return True
        if safe_at(safe, int(py), int(px)) > radius:
            continue
        for i in range(nu):
            a = ac - sl + 2.0 * sl * i / (nu - 1)
            for j in range(nv):
                b = -hw + 2.0 * hw * j / (nv - 1)
                if _blocked(safe, x + a * ux + b * vx, y + a * uy + b * vy):
                    return True
    return False


@numba.njit(cache=True, inline="always")
def _overlap_on_axis(ax, ay, dxc, dyc, u1x, u1y, hl1, hw1, u2x, u2y, hl2, hw2) -> bool:
    # Projection radii of both rectangles on axis (ax, ay) vs projected centre distance.
    r1 = hl1 * abs(u1x * ax + u1y * ay) + hw1 * abs(-u1y * ax + u1x * ay)
    r2 = hl2 * abs(u2x * ax + u2y * ay) + hw2 * abs(-u2y * ax + u2x * ay)
    return abs(dxc * ax + dyc * ay) <= r1 + r2


@numba.njit(cache=True)
def rect_hits_obstacle(
    x: float, y: float, h: float, hl: float, hw: float, obstacles: np.ndarray
) -> int:
    """Index of the first obstacle rectangle the car rectangle overlaps (SAT), or -1."""
    u1x = math.cos(h)
    u1y = -math.sin(h)
    for k in range(obstacles.shape[0]):
        cx = obstacles[k, 0]
        cy = obstacles[k, 1]
        hl2 = obstacles[k, 3]
        hw2 = obstacles[k, 4]
        dxc = cx - x
        dyc = cy - y
        reach = math.sqrt(hl * hl + hw * hw) + math.sqrt(hl2 * hl2 + hw2 * hw2)
        if dxc * dxc + dyc * dyc > reach * reach:
            continue
        u2x = math.cos(obstacles[k, 2])
        u2y = -math.sin(obstacles[k, 2])
        if not _overlap_on_axis(u1x, u1y, dxc, dyc, u1x, u1y, hl, hw, u2x, u2y, hl2, hw2):
            continue
        if not _overlap_on_axis(-u1y, u1x, dxc, dyc, u1x, u1y, hl, hw, u2x, u2y, hl2, hw2):
            continue
        if not _overlap_on_axis(u2x, u2y, dxc, dyc, u1x, u1y, hl, hw, u2x, u2y, hl2, hw2):
            continue
        if not _overlap_on_axis(-u2y, u2x, dxc, dyc, u1x, u1y, hl, hw, u2x, u2y, hl2, hw2):
            continue
        return k
    return -1


def footprint_collision(
    mask: np.ndarray,
    x: float,
    y: float,
    heading: float,
    half_length_px: float,
    half_width_px: float,
    *,
    dist: np.ndarray | None = None,
    obstacles: np.ndarray | None = None,
) -> tuple[str | None, int]:
    """('road' | 'vehicle' | None, obstacle index or -1) for one car rectangle."""
    safe = safe_field(mask, dist)
    if footprint_hits_mask(safe, x, y, heading, half_length_px, half_width_px):
        return "road", -1
    obs = EMPTY_OBSTACLES if obstacles is None else np.asarray(obstacles, np.float64).reshape(-1, 5)
    k = rect_hits_obstacle(x, y, heading, half_length_px, half_width_px, obs)
    return ("vehicle", k) if k >= 0 else (None, -1)
