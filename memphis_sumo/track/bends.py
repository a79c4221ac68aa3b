"""U-bends a constant-speed car cannot drive: where a circuit comes back alongside itself.

A street that doubles back (the two one-way halves of a divided street joined at its end, a
hairpin) is a U-turn in all but SUMO's flag: the circuit reverses its heading between two
stretches a few metres apart. The track car turns at most `yaw_rate` at a constant `speed`, so
it needs a circle of diameter 2 * speed / yaw_rate to turn round in (10.2 m for the default
car); when the two stretches' centrelines lie closer than that, less the play a lane leaves the
car at each side, no driver can lap the circuit. `random_loops` leaves such loops out and
`memphis-sumo rasterise` warns about them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

LANE_WIDTH_M = 3.2  # SUMO's default lane width: the play a lane leaves the car is this - its width
ANTIPARALLEL_DEG = 160.0  # two stretches this far apart in heading run opposite ways
HEADING_BASE_M = 5.0  # headings are taken over this much arc (a kink of a metre is no U-bend)
SAMPLE_M = 1.0  # the centreline is sampled this often


def min_u_bend_gap_m(
    speed_mps: float = 8.0, yaw_rate_deg_s: float = 90.0, car_width_m: float = 1.8
) -> float:
    """The closest two opposite stretches of a circuit may lie for the car to turn from one
    into the other: its turning diameter less the play a lane leaves it at each side (8.8 m
    for TrackEnvConfig's default car)."""
    diameter = 2.0 * speed_mps / math.radians(yaw_rate_deg_s)
    return diameter - max(LANE_WIDTH_M - car_width_m, 0.0)


@dataclass(frozen=True)
class UBend:
    """Where a circuit comes back alongside itself too closely to turn round."""

    s_m: float  # arc length of the first stretch's point
    x_m: float
    y_m: float
    gap_m: float  # least distance between the two opposite stretches there

    def where(self) -> str:
        return f"s {self.s_m:.0f} m, x,y {self.x_m:.1f},{self.y_m:.1f}: {self.gap_m:.1f} m apart"

    def warning(self, min_gap_m: float) -> str:
        return (
            "the circuit doubles back more tightly than the car can turn round (opposite "
            f"stretches under {min_gap_m:.1f} m apart) at {self.where()}"
        )


def tight_u_bends(circuit, min_gap_m: float) -> list[UBend]:
    """The U-bends of a Circuit whose opposite stretches lie closer than `min_gap_m`, one per
    bend. Stretches count as one bend when they are at most three gaps apart along the
    circuit (a turn round takes about half a circle; a divided street driven out and, much
    later, back is no bend)."""
    if circuit.length_m <= 2 * HEADING_BASE_M:
        return []
    s = np.arange(0.0, circuit.length_m, SAMPLE_M)
    xy = circuit.pose_at(s)[:, :2]
    d = (
        circuit.pose_at(s + HEADING_BASE_M / 2)[:, :2]
        - circuit.pose_at(s - HEADING_BASE_M / 2)[:, :2]
    )
    heading = np.arctan2(d[:, 1], d[:, 0])
    cos_limit = math.cos(math.radians(ANTIPARALLEL_DEG))
    gap = np.full(len(s), np.inf)
    first = int(math.ceil(HEADING_BASE_M / SAMPLE_M))  # the same stretch's own samples
    for k in range(first, int(3 * min_gap_m / SAMPLE_M) + 1):
        opposite = np.cos(heading - np.roll(heading, -k)) < cos_limit
        dist = np.hypot(*(np.roll(xy, -k, axis=0) - xy).T)
        gap = np.where(opposite & (dist < gap), dist, gap)
    hits = np.flatnonzero(gap < min_gap_m)
    if not len(hits):
        return []
    bends = np.split(hits, np.flatnonzero(np.diff(hits) > first) + 1)
    out = []
    for bend in bends:
        i = bend[int(np.argmin(gap[bend]))]
        out.append(UBend(float(s[i]), float(xy[i, 0]), float(xy[i, 1]), float(gap[i])))
    return out
