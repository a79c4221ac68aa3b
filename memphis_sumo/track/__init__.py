"""Net -> drivable mask raster, geo-transform (SUMO metres <-> pixels), circuits.

The stage's public API, re-exported here: `RasteriseConfig`, `rasterise`, `Track`,
`load_track_dir`, `ensure_track`, `GeoTransform`, `Circuit`.
"""

from __future__ import annotations

from memphis_sumo.track.build import (
    RasteriseConfig,
    Track,
    ensure_track,
    load_track_dir,
    rasterise,
)
from memphis_sumo.track.circuit import Circuit
from memphis_sumo.track.geo import GeoReference, GeoTransform

__all__ = [
    "Circuit",
    "GeoReference",
    "GeoTransform",
    "RasteriseConfig",
    "Track",
    "ensure_track",
    "load_track_dir",
    "rasterise",
]
