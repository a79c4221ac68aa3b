"""Track checks at rasterise time: no enclosed holes in the road, a corridor the car fits.

A learning result means nothing on a track no driver could lap, so `memphis-sumo rasterise`
prints what this finds: enclosed non-drivable specks inside the road (an invisible wall the
car's footprint test ends episodes on), stretches of the circuit where the drivable
corridor around the centreline is narrower than the car plus a margin each side, named by
arc length, SUMO x/y and lat/lon, and U-bends too tight for the car to turn round in
(`track.bends`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from memphis_sumo.errors import UserError
from memphis_sumo.sim.distance import distance_field
from memphis_sumo.track.bends import UBend, min_u_bend_gap_m, tight_u_bends
from memphis_sumo.track.raster import MAX_HOLE_M2, small_holes

CAR_WIDTH_M = 1.8  # TrackEnvConfig.car_width_m's default
SIDE_MARGIN_M = 0.3  # free road wanted each side of the car when it is on the centreline


@dataclass(frozen=True)
class NarrowStretch:
    """A stretch of the circuit whose corridor is narrower than wanted."""

    s_from_m: float
    s_to_m: float
    width_m: float  # narrowest corridor width on it: twice the centreline's clearance
    x_m: float  # where it is narrowest (SUMO metres)
    y_m: float
    lat: float | None  # same point in degrees (None: the net has no projection)
    lon: float | None

    def where(self) -> str:
        place = f"x,y {self.x_m:.1f},{self.y_m:.1f}"
        if self.lat is not None:
            place = f"lat,lon {self.lat:.6f},{self.lon:.6f} ({place})"
        return (
            f"s {self.s_from_m:.0f}-{self.s_to_m:.0f} m, narrowest {self.width_m:.1f} m at {place}"
        )


@dataclass(frozen=True)
class TrackCheck:
    """What `check_track` found."""

    holes: int  # enclosed non-drivable areas up to MAX_HOLE_M2 (seams in the road)
    hole_xy_m: tuple[tuple[float, float], ...]  # their centres, the first few
    need_width_m: float  # car width + 2 * margin
    min_width_m: float | None  # narrowest corridor along the circuit (None: no circuit)
    narrow: tuple[NarrowStretch, ...]
    u_bends: tuple[UBend, ...] = ()
    min_u_bend_gap_m: float = 0.0

    @property
    def ok(self) -> bool:
        return self.holes == 0 and not self.narrow and not self.u_bends

    def lines(self) -> list[str]:
        """One line per finding, for the command to print ('warning: ...' where not ok)."""
        out = []
        if self.holes:
            where = "; ".join(f"x,y {x:.1f},{y:.1f}" for x, y in self.hole_xy_m)
            out.append(f"warning: {self.holes} enclosed holes in the road (first at {where})")
        else:
            out.append("check: no enclosed holes in the road")
        if self.min_width_m is not None and not self.narrow:
            out.append(
                f"check: corridor >= {self.need_width_m:.1f} m (car + margin) all along the "
                f"circuit, narrowest {self.min_width_m:.1f} m"
            )
        for stretch in self.narrow:
            out.append(
                f"warning: corridor narrower than {self.need_width_m:.1f} m (car + margin): "
                + stretch.where()
            )
        if self.min_width_m is not None and not self.u_bends:
            out.append(
                "check: the circuit never doubles back more tightly than the car can turn round "
                f"(opposite stretches >= {self.min_u_bend_gap_m:.1f} m apart)"
            )
        out.extend(f"warning: {bend.warning(self.min_u_bend_gap_m)}" for bend in self.u_bends)
        return out


def check_track(
    mask: np.ndarray,
    transform,
    circuit=None,
    georef=None,
    car_width_m: float = CAR_WIDTH_M,
    margin_m: float = SIDE_MARGIN_M,
    max_hole_m2: float = MAX_HOLE_M2,
    u_bend_gap_m: float | None = None,
) -> TrackCheck:
    """Check a drivable mask (and the circuit on it): holes, the corridor's width, and U-bends
    closer than `u_bend_gap_m` (None: the default car's, `bends.min_u_bend_gap_m()`).

    The width at a centreline point is twice its distance to the nearest non-drivable pixel
    (the distance field, from the pixel centre to the blocked pixel's near edge), sampled
    every half pixel of arc length.
    """
    res = float(transform.m_per_px)
    labels, ids = small_holes(mask, max_hole_m2 / (res * res))
    hole_xy = []
    for k in ids[:5]:
        rows, cols = np.nonzero(labels == k)
        x, y = transform.px_to_xy(cols.mean() + 0.5, rows.mean() + 0.5)
        hole_xy.append((float(x), float(y)))
    need = car_width_m + 2.0 * margin_m
    if circuit is None:
        return TrackCheck(len(ids), tuple(hole_xy), need, None, ())
    field = distance_field(mask)
    s = np.arange(0.0, circuit.length_m, 0.5 * res)
    pose = circuit.pose_at(s)
    col, row = transform.xy_to_px(pose[:, 0], pose[:, 1])
    r = np.clip(np.floor(row).astype(int), 0, mask.shape[0] - 1)
    c = np.clip(np.floor(col).astype(int), 0, mask.shape[1] - 1)
    width = 2.0 * np.maximum(field[r, c] - 0.5, 0.0) * res
    gap = min_u_bend_gap_m() if u_bend_gap_m is None else u_bend_gap_m
    return TrackCheck(
        len(ids),
        tuple(hole_xy),
        need,
        float(width.min()),
        _stretches(s, pose, width, need, georef),
        tuple(tight_u_bends(circuit, gap)),
        gap,
    )


def _stretches(s, pose, width, need, georef) -> tuple[NarrowStretch, ...]:
    """Runs of consecutive samples below `need`, each with its narrowest point."""
    bad = width < need
    if not bad.any():
        return ()
    edges = np.flatnonzero(np.diff(np.concatenate([[False], bad, [False]]).astype(int)))
    out = []
    for lo, hi in zip(edges[::2], edges[1::2], strict=True):
        i = lo + int(np.argmin(width[lo:hi]))
        lat = lon = None
        if georef is not None and georef.has_projection:
            try:
                lon_a, lat_a = georef.to_lonlat(pose[i, 0], pose[i, 1])
                lat, lon = float(np.ravel(lat_a)[0]), float(np.ravel(lon_a)[0])
            except UserError:  # a projection only pyproj knows, and no pyproj: x/y only
                pass
        out.append(
            NarrowStretch(
                float(s[lo]),
                float(s[hi - 1]),
                float(width[i]),
                float(pose[i, 0]),
                float(pose[i, 1]),
                lat,
                lon,
            )
        )
    return tuple(out)
