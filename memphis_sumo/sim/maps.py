"""The per-track maps the fused step reads, built once per mask content and shared.

All three share one sparse block layout (`sim.blocks`), so together they take ~9 MB for the
default track instead of ~21 MB of full rasters, and mostly stay in the CPU's caches.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from memphis_sumo.sim.blocks import to_blocks
from memphis_sumo.sim.collision import free_run
from memphis_sumo.sim.cone import ConeMap, build_cone_map
from memphis_sumo.sim.distance import clearance_map


@dataclass(frozen=True, eq=False)
class TrackMaps:
    """cone: the rays' cone-step map; clear, run: the footprint test's clearance and free-run
    maps ([n_blocks + 1, 8, 8] uint8 each) in the cone map's layout."""

    cone: ConeMap
    clear: np.ndarray
    run: np.ndarray

    @property
    def block_index(self) -> np.ndarray:
        return self.cone.block_index


def build_track_maps(mask: np.ndarray) -> TrackMaps:
    """All maps of `mask` (True = drivable)."""
    mask = np.ascontiguousarray(mask, dtype=np.bool_)
    cone = build_cone_map(mask)
    return TrackMaps(
        cone, to_blocks(cone.layout, clearance_map(mask)), to_blocks(cone.layout, free_run(mask))
    )


_CACHE: dict[tuple, TrackMaps] = {}
# tracks kept, least recently used dropped first: a track set's envs each hold all its tracks,
# so the cache must hold a whole set (with 4, a 5-track set rebuilt every map for every env:
# 8 PPO envs of many_streets took ~100 s to make instead of seconds); ~9 MB a track
_CACHE_SIZE = 16


def cached_track_maps(mask: np.ndarray) -> TrackMaps:
    """`build_track_maps(mask)`, once per mask content (envs and tests load the same track many
    times; the cone map takes about a second on the default circuit)."""
    mask = np.ascontiguousarray(mask, dtype=np.bool_)
    key = (mask.shape, hashlib.blake2b(mask.tobytes(), digest_size=16).digest())
    hit = _CACHE.pop(key, None)
    if hit is None:
        hit = build_track_maps(mask)
        if len(_CACHE) >= _CACHE_SIZE:
            _CACHE.pop(next(iter(_CACHE)))
    _CACHE[key] = hit  # (re)inserted last: the most recently used
    return hit
