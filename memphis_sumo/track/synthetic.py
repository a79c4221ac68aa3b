"""A synthetic track (a rectangular ring corridor) for tests and benchmarks that need no SUMO net.

Same attributes as the rasterised Track the envs use: `mask`, `transform` (GeoTransform),
`circuit` (Circuit, driven counter-clockwise).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from memphis_sumo.track.circuit import Circuit
from memphis_sumo.track.geo import GeoTransform


@dataclass(frozen=True, eq=False)
class SyntheticTrack:
    mask: np.ndarray
    transform: GeoTransform
    circuit: Circuit


def ring_track(
    outer_w_m: float = 200.0,
    outer_h_m: float = 120.0,
    width_m: float = 7.0,
    m_per_px: float = 0.5,
    margin_m: float = 10.0,
) -> SyntheticTrack:
    """A rectangular ring road `width_m` wide with right-angle corners, centreline in its middle."""
    w_px = int(round((outer_w_m + 2 * margin_m) / m_per_px))
    h_px = int(round((outer_h_m + 2 * margin_m) / m_per_px))
    tf = GeoTransform(
        x_min_m=-margin_m,
        y_max_m=outer_h_m + margin_m,
        m_per_px=m_per_px,
        width_px=w_px,
        height_px=h_px,
    )
    # pixel centres in metres
    cols = np.arange(w_px) + 0.5
    rows = np.arange(h_px) + 0.5
    xs, ys = tf.px_to_xy(cols, rows)
    X, Y = np.meshgrid(xs, ys)
    outer = (X >= 0) & (X <= outer_w_m) & (Y >= 0) & (Y <= outer_h_m)
    inner = (X > width_m) & (X < outer_w_m - width_m) & (Y > width_m) & (Y < outer_h_m - width_m)
    mask = outer & ~inner
    c = width_m / 2
    pts = np.array(
        [
            [outer_w_m / 2, c],
            [outer_w_m - c, c],
            [outer_w_m - c, outer_h_m - c],
            [c, outer_h_m - c],
            [c, c],
        ]
    )
    circuit = Circuit.from_centreline("ring", ("ring",), pts)
    return SyntheticTrack(mask=mask, transform=tf, circuit=circuit)
