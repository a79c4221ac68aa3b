"""Exact Euclidean distance field of a drivable mask (Felzenszwalb-Huttenlocher, numba).

The footprint test (through `clearance_map`) and the one-sector cone map read this field: a
free pixel's value bounds how far any point inside it may move without meeting an obstacle
pixel (`safe_distance`). No scipy needed.
"""

from __future__ import annotations

import numba
import numpy as np

_INF = 1e20
# A free pixel with field value d (centre to nearest blocked centre) has no blocked pixel within
# d - sqrt(2) of any point inside it (half a diagonal for the point, half for the blocked square).
SAFE_MARGIN_PX = 1.4143


@numba.njit(cache=True)
def _edt_1d(f: np.ndarray, out: np.ndarray, v: np.ndarray, z: np.ndarray) -> None:
    """Lower envelope of parabolas: out[q] = min_p (q - p)^2 + f[p] (exact, O(n))."""
    n = f.shape[0]
    k = 0
    v[0] = 0
    z[0] = -_INF
    z[1] = _INF
    for q in range(1, n):
        fq = f[q] + q * q
        p = v[k]
        s = (fq - (f[p] + p * p)) / (2.0 * (q - p))
        while s <= z[k]:
            k -= 1
            p = v[k]
            s = (fq - (f[p] + p * p)) / (2.0 * (q - p))
        k += 1
        v[k] = q
        z[k] = s
        z[k + 1] = _INF
    k = 0
    for q in range(n):
        while z[k + 1] < q:
            k += 1
        p = v[k]
        out[q] = (q - p) * (q - p) + f[p]


@numba.njit(cache=True)
def _squared_edt(blocked: np.ndarray) -> np.ndarray:
    """Squared distance from each pixel centre to the nearest blocked pixel centre."""
    h, w = blocked.shape
    n = max(h, w)
    f = np.empty(n, np.float64)
    o = np.empty(n, np.float64)
    v = np.empty(n, np.int64)
    z = np.empty(n + 1, np.float64)
    grid = np.empty((h, w), np.float64)
    for c in range(w):
        for r in range(h):
            f[r] = 0.0 if blocked[r, c] else _INF
        _edt_1d(f[:h], o[:h], v, z)
        for r in range(h):
            grid[r, c] = o[r]
    for r in range(h):
        for c in range(w):
            f[c] = grid[r, c]
        _edt_1d(f[:w], o[:w], v, z)
        for c in range(w):
            grid[r, c] = o[c]
    return grid


def distance_field(mask: np.ndarray) -> np.ndarray:
    """float32[H, W]: distance (px) from each pixel centre to the nearest non-drivable pixel centre.

    Outside the image counts as non-drivable (the mask is padded by one blocked pixel), so rays
    and footprints can never leave the raster unseen. Non-drivable pixels read 0.
    """
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 2:
        raise ValueError(f"mask must be 2-D, got shape {mask.shape}")
    padded = np.ones((mask.shape[0] + 2, mask.shape[1] + 2), dtype=np.bool_)
    padded[1:-1, 1:-1] = ~mask
    sq = _squared_edt(padded)
    return np.sqrt(sq[1:-1, 1:-1]).astype(np.float32)


def safe_distance(mask: np.ndarray) -> np.ndarray:
    """float32[H, W]: how far (px) any point inside each pixel may move without meeting a
    blocked pixel, `distance_field - SAFE_MARGIN_PX` floored at 0 (0 on blocked pixels)."""
    return np.maximum(distance_field(mask) - np.float32(SAFE_MARGIN_PX), np.float32(0.0))


CLEARANCE_STEPS_PER_PX = 4  # the clearance map's unit is 1/4 px (so it tops out at 63.75 px)


def clearance_map(mask: np.ndarray) -> np.ndarray:
    """uint8[H, W]: how far any point inside a free pixel may move without meeting a blocked
    pixel (`safe_distance`), in 1/CLEARANCE_STEPS_PER_PX px rounded down and capped at 255; 0
    on blocked pixels."""
    mask = np.asarray(mask, dtype=bool)
    steps = safe_distance(mask) * CLEARANCE_STEPS_PER_PX
    out = np.floor(np.minimum(steps, 255.0)).astype(np.uint8)
    out[~mask] = 0
    return out
