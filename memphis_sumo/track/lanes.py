"""The lane-correct corridor (`[track] mode = "lanes"`): the ego's own side of the road.

The drivable area is the passenger lanes of the circuit's edges in its direction of travel
(lane changes among them allowed) plus the internal lanes (junction connections) of the turns
the circuit takes; the opposite-direction lanes and the rest of each junction stay off-road.
The circuit's centreline runs along the centre of the same-direction lanes and through the
internal lane of each turn. Because lanes are chosen by edge (each SUMO edge carries one
direction), this follows the net's side of the road, right-hand or netconvert `--lefthand`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from memphis_sumo.track.circuit import Circuit, offset_polyline
from memphis_sumo.track.netdata import Lane, NetData
from memphis_sumo.track.raster import internal_lanes_between

# The internal lanes of the turns are drawn this much wider on each side: a 3.2 m lane on a
# right turn's ~5 m radius leaves the 4.5 x 1.8 m car (turning about its centre) ~0.5 m of play
# once rasterised at 0.5 m/px, and even a pure-pursuit driver on the centreline clips those
# corners; SUMO's own drivers also use some of the junction there.
TURN_MARGIN_M = 0.5


def _turn_lanes(net: NetData, a: str, b: str) -> list[Lane]:
    """The passenger internal lanes of the turn from edge a to b, TURN_MARGIN_M wider a side."""
    return [
        dataclasses.replace(lane, width_m=lane.width_m + 2.0 * TURN_MARGIN_M)
        for lane in internal_lanes_between(net, a, b)
        if lane.passenger
    ]


def lane_parts(net: NetData, edges: Sequence[str]) -> tuple[list[Lane], list[np.ndarray]]:
    """(lanes, junction outlines) of the lanes corridor of the closed loop `edges`.

    A turn without internal lanes (a net built with --no-internal-links) falls back to its
    junction's outline, so the corridor never has a gap.
    """
    lanes: list[Lane] = []
    outlines: list[np.ndarray] = []
    for i, a in enumerate(edges):
        b = edges[(i + 1) % len(edges)]
        lanes.extend(lane for lane in net.edges[a].lanes if lane.passenger)
        turn = _turn_lanes(net, a, b)
        if turn:
            lanes.extend(turn)
        else:
            node = net.junctions.get(net.edges[a].to_node)
            if node is not None and node.shape_m is not None and len(node.shape_m) >= 3:
                outlines.append(node.shape_m)
    return lanes, outlines


def _centre_of_lanes(lanes: Sequence[Lane]) -> np.ndarray:
    """The centre line of parallel same-direction lanes (lane 0 alone when it is one)."""
    if len(lanes) == 1:
        return lanes[0].shape_m
    first, last = lanes[0].shape_m, lanes[-1].shape_m
    if len(first) == len(last):
        return 0.5 * (first + last)
    # lane 0 offset toward the last lane, by half the total width less half its own; the side
    # (left on right-hand nets, right on left-hand ones) is read from the geometry
    d = first[-1] - first[0]
    towards = last.mean(axis=0) - first.mean(axis=0)
    side = 1.0 if d[0] * towards[1] - d[1] * towards[0] > 0 else -1.0
    offset = (sum(lane.width_m for lane in lanes) - lanes[0].width_m) / 2.0
    return offset_polyline(first, side * offset)


def lane_centreline(net: NetData, edges: Sequence[str]) -> np.ndarray:
    """The centreline (M, 2) of the lanes corridor: each edge's same-direction lanes' centre,
    then the middle internal lane of the turn onto the next edge."""
    pieces = []
    for i, a in enumerate(edges):
        b = edges[(i + 1) % len(edges)]
        own = [lane for lane in net.edges[a].lanes if lane.passenger] or list(net.edges[a].lanes)
        pieces.append(_centre_of_lanes(own))
        pieces.extend(_turn_shape(net, a, b))
    return np.vstack(pieces)


def _turn_shape(net: NetData, a: str, b: str) -> list[np.ndarray]:
    """The shapes of the via chain (internal lanes, in driving order) of the middle one of
    the connections from edge a to edge b; empty without internal lanes."""
    conns = sorted(
        (c for c in net.connections if c.from_edge == a and c.to_edge == b and c.via),
        key=lambda c: c.from_lane,
    )
    if not conns:
        return []
    shapes = []
    via = conns[len(conns) // 2].via
    for _ in range(8):  # a via chain is a few internal lanes long
        try:
            shapes.append(net.lane(via).shape_m)
        except (KeyError, IndexError, ValueError):
            break
        internal_edge = via.rpartition("_")[0]
        via = next(
            (
                c.via
                for c in net.connections
                if c.from_edge == internal_edge and c.to_edge == b and c.via
            ),
            "",
        )
        if not via:
            break
    return shapes


def lane_track_parts(
    net: NetData, circuit: Circuit
) -> tuple[Circuit, list[Lane], list[np.ndarray]]:
    """The hook `rasterise` calls in lanes mode: the circuit re-centred on the ego's own side,
    and the lanes and outlines to draw."""
    edges = list(circuit.edges)
    lanes, outlines = lane_parts(net, edges)
    centred = Circuit.from_centreline(circuit.name, edges, lane_centreline(net, edges))
    return centred, lanes, outlines
