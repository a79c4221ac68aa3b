"""Footprint collision of the car's rectangle: against the mask, and against other vehicles (SAT).

Against the mask: where the clearance map cannot clear the rectangle outright, an exact
row-by-row test reads one entry of a free-run map per pixel row the rectangle spans. Both maps
are stored in the sparse blocks of `sim.blocks` (pass `block_index` with them). Against
oriented rectangles the separating-axis test is exact.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from memphis_sumo.sim.blocks import block_layout, block_value, raster_shape, to_blocks
from memphis_sumo.sim.distance import CLEARANCE_STEPS_PER_PX, clearance_map
from memphis_sumo.sim.rays import EMPTY_OBSTACLES


@numba.njit(cache=True)
def free_run(mask: np.ndarray) -> np.ndarray:
    """uint8[H, W]: how many drivable pixels start at (r, c) going right (capped at 255), so
    one read tells whether a run of pixels in a row is all drivable."""
    h, w = mask.shape
    out = np.zeros((h, w), np.uint8)
    for r in range(h):
        run = 0
        for c in range(w - 1, -1, -1):
            run = min(run + 1, 255) if mask[r, c] else 0
            out[r, c] = run
    return out


@numba.njit(cache=True, inline="always")
def _edge_span(lo, hi, edge, y0, y1):
    """Extend [lo, hi] by the x-range of `edge` (see `_edge`) within the strip y0 <= y <= y1."""
    y_lo, y_hi, x_at_lo, slope = edge
    s0 = max(y0, y_lo)
    s1 = min(y1, y_hi)
    if s0 <= s1:
        xa = x_at_lo + (s0 - y_lo) * slope
        xb = x_at_lo + (s1 - y_lo) * slope
        lo = min(lo, xa, xb)
        hi = max(hi, xa, xb)
    return lo, hi


@numba.njit(cache=True, inline="always")
def _edge(xa, ya, xb, yb):
    """(lower y, upper y, x at the lower y, dx / dy) of an edge; an empty y-range if it is
    horizontal (its ends lie on the neighbouring edges, which cover them)."""
    if ya == yb:
        return math.inf, -math.inf, 0.0, 0.0
    if ya > yb:
        xa, ya, xb, yb = xb, yb, xa, ya
    return ya, yb, xa, (xb - xa) / (yb - ya)


@numba.njit(cache=True)
def _rows_hit(block_index, free_runs, x, y, ux, uy, hl, hw) -> bool:
    """Exact test, row by row: the rectangle's x-extent in each pixel row must be one run of
    drivable pixels. The extent over a row's strip is that of the edges' parts inside it."""
    rows, cols = raster_shape(block_index)
    vx, vy = -uy, ux
    ax, ay = x + hl * ux + hw * vx, y + hl * uy + hw * vy  # the four corners, in order
    bx, by = x + hl * ux - hw * vx, y + hl * uy - hw * vy
    cx, cy = x - hl * ux - hw * vx, y - hl * uy - hw * vy
    dx, dy = x - hl * ux + hw * vx, y - hl * uy + hw * vy
    ymin = min(ay, by, cy, dy)
    ymax = max(ay, by, cy, dy)
    if ymin < 0.0 or ymax >= rows:
        return True
    e1 = _edge(ax, ay, bx, by)
    e2 = _edge(bx, by, cx, cy)
    e3 = _edge(cx, cy, dx, dy)
    e4 = _edge(dx, dy, ax, ay)
    for r in range(int(ymin), int(ymax) + 1):
        y0 = max(float(r), ymin)
        y1 = min(r + 1.0, ymax)
        lo, hi = _edge_span(math.inf, -math.inf, e1, y0, y1)
        lo, hi = _edge_span(lo, hi, e2, y0, y1)
        lo, hi = _edge_span(lo, hi, e3, y0, y1)
        lo, hi = _edge_span(lo, hi, e4, y0, y1)
        if lo < 0.0 or hi >= cols:
            return True
        c = int(lo)
        need = int(hi) - c + 1
        while need > 0:  # runs are capped at 255: a wider rectangle takes several reads
            got = int(block_value(block_index, free_runs, r, c))
            if got == 0:
                return True
            c += min(got, need)
            need -= got
    return False


@numba.njit(cache=True)
def footprint_hits_mask(
    block_index: np.ndarray,
    clearance: np.ndarray,
    free_runs: np.ndarray,
    x: float,
    y: float,
    ux: float,
    uy: float,
    hl: float,
    hw: float,
) -> bool:
    """True if the rectangle (centre x, y px; unit heading (ux, uy) = (cos h, -sin h) in pixel
    space; half length/width px) touches a blocked pixel.

    Fast path: the rectangle is cut into slabs across its length, each inside a disc; if the
    clearance map clears every disc, nothing is hit. Otherwise the exact row-by-row test on the
    free-run map decides. `clearance` and `free_runs` are `clearance_map(mask)` and `free_run(mask)` in
    the blocks of `block_index` (`blocks.to_blocks`).
    """
    rows, cols = raster_shape(block_index)
    n_slabs = max(1, int(math.ceil(hl / max(hw, 1e-9))))
    sl = hl / n_slabs  # half length of a slab
    radius = math.sqrt(sl * sl + hw * hw)
    for k in range(n_slabs):
        ac = -hl + (2 * k + 1) * sl
        px = x + ac * ux
        py = y + ac * uy
        if px < 0.0 or py < 0.0 or px >= cols or py >= rows:
            return True
        if block_value(block_index, clearance, int(py), int(px)) <= radius * CLEARANCE_STEPS_PER_PX:
            return _rows_hit(block_index, free_runs, x, y, ux, uy, hl, hw)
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
    obstacles: np.ndarray | None = None,
) -> tuple[str | None, int]:
    """('road' | 'vehicle' | None, obstacle index or -1) for one car rectangle."""
    mask = np.asarray(mask, dtype=bool)
    layout = block_layout(mask)
    clearance = to_blocks(layout, clearance_map(mask))
    free_runs = to_blocks(layout, free_run(mask))
    ux, uy = math.cos(heading), -math.sin(heading)
    if footprint_hits_mask(
        layout.index, clearance, free_runs, x, y, ux, uy, half_length_px, half_width_px
    ):
        return "road", -1
    obs = EMPTY_OBSTACLES if obstacles is None else np.asarray(obstacles, np.float64).reshape(-1, 5)
    k = rect_hits_obstacle(x, y, heading, half_length_px, half_width_px, obs)
    return ("vehicle", k) if k >= 0 else (None, -1)
