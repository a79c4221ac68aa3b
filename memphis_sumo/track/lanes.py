"""The lane-correct corridor (`[track] mode = "lanes"`): the ego's own side of the road.

The drivable area is the passenger lanes of the circuit's edges in its direction of travel
(lane changes among them allowed) plus the internal lanes (junction connections) of the turns
the circuit takes; the opposite-direction lanes and the rest of each junction stay off-road.
The circuit's centreline is a driving lane: the outermost lane that continues on the route,
changing lanes along an edge where the next turn leaves from another, and through the internal
lane of each turn. Because lanes are chosen by edge (each SUMO edge carries one
direction), this follows the net's side of the road, right-hand or netconvert `--lefthand`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from memphis_sumo.track.circuit import Circuit
from memphis_sumo.track.netdata import Connection, Lane, NetData
from memphis_sumo.track.raster import internal_lanes_between

# The centreline's version in the track cache key (lanes tracks with an older one are made
# again): 2 follows one driving lane, 1 ran between the same-direction lanes.
CENTRELINE_VERSION = 2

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


def _turn_connections(net: NetData, a: str, b: str) -> list[Connection]:
    """The connections from a passenger lane of edge a to one of edge b, by from_lane."""
    ea, eb = net.edges[a], net.edges[b]
    return sorted(
        (
            c
            for c in net.connections
            if c.from_edge == a and c.to_edge == b
            and ea.lanes[c.from_lane].passenger and eb.lanes[c.to_lane].passenger
        ),
        key=lambda c: (c.from_lane, c.to_lane),
    )  # fmt: skip


def _via_chain(net: NetData, first_via: str, b: str) -> list[np.ndarray]:
    """The shapes of a connection's internal lanes in driving order (a split via chain is
    followed to the edge b); empty without internal lanes."""
    shapes: list[np.ndarray] = []
    via = first_via
    for _ in range(8):  # a via chain is a few internal lanes long
        if not via:
            break
        try:
            shapes.append(net.lane(via).shape_m)
        except (KeyError, IndexError, ValueError):
            break
        internal_edge = via.rpartition("_")[0]
        via = next(
            (c.via for c in net.connections if c.from_edge == internal_edge and c.to_edge == b),
            "",
        )
    return shapes


def _lane_change(entry: np.ndarray, exit_: np.ndarray) -> np.ndarray:
    """Along one edge from the lane shape `entry` to the parallel lane shape `exit_`: both
    resampled by arc-length fraction, moving over (smoothstep) across the edge's middle half."""

    def resample(shape: np.ndarray, t: np.ndarray) -> np.ndarray:
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(shape, axis=0).T))])
        return np.stack([np.interp(t * s[-1], s, shape[:, i]) for i in (0, 1)], axis=1)

    t = np.linspace(0.0, 1.0, 41)
    u = np.clip((t - 0.25) / 0.5, 0.0, 1.0)
    w = (u * u * (3.0 - 2.0 * u))[:, None]
    return (1.0 - w) * resample(entry, t) + w * resample(exit_, t)


def lane_centreline(net: NetData, edges: Sequence[str]) -> np.ndarray:
    """The centreline (M, 2) of the lanes corridor: the ego's driving lane. On each edge that is
    the outermost passenger lane (lowest index: the right one on right-hand nets) that turns
    onto the next edge, reached by a lane change across the edge's middle from the lane the
    previous turn arrives on; then that turn's internal lanes. A car following it keeps a lane
    (never straddles two), as a driver does."""
    n = len(edges)
    conns = [_turn_connections(net, a, edges[(i + 1) % n]) for i, a in enumerate(edges)]
    own = [
        [lane for lane in net.edges[a].lanes if lane.passenger] or list(net.edges[a].lanes)
        for a in edges
    ]
    exit_lane = [c[0].from_lane if c else own[i][0].index for i, c in enumerate(conns)]
    turn = []  # per edge, the connection taken onto the next one (None: no connection)
    for i, c in enumerate(conns):
        from_exit = [x for x in c if x.from_lane == exit_lane[i]]
        target = exit_lane[(i + 1) % n]
        turn.append(min(from_exit, key=lambda x: abs(x.to_lane - target)) if from_exit else None)
    pieces = []
    for i, a in enumerate(edges):
        arriving = turn[i - 1]
        entry = arriving.to_lane if arriving is not None else exit_lane[i]
        lanes = net.edges[a].lanes
        if entry == exit_lane[i]:
            pieces.append(lanes[entry].shape_m)
        else:
            pieces.append(_lane_change(lanes[entry].shape_m, lanes[exit_lane[i]].shape_m))
        if turn[i] is not None:
            pieces.extend(_via_chain(net, turn[i].via, edges[(i + 1) % n]))
    return np.vstack(pieces)


def lane_track_parts(
    net: NetData, circuit: Circuit
) -> tuple[Circuit, list[Lane], list[np.ndarray]]:
    """The hook `rasterise` calls in lanes mode: the circuit re-centred on the ego's own side,
    and the lanes and outlines to draw."""
    edges = list(circuit.edges)
    lanes, outlines = lane_parts(net, edges)
    centred = Circuit.from_centreline(circuit.name, edges, lane_centreline(net, edges))
    return centred, lanes, outlines
