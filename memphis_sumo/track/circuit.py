"""Circuits: closed routes through a SUMO net, their centreline, progress and spawn poses.

A circuit is given as via points (lat/lon or SUMO x/y) or as an edge list; gaps between them
and the closing leg back to the start are filled with shortest paths over passenger edges
(no U-turns: the connections SUMO marks as turnarounds). Each via point may snap to any edge
within a few metres of the nearest one or to the other direction of its street; the combination
giving the shortest closed loop that drives no edge twice wins, so via points at junctions and
on two-way streets work, and via points are visited in the given order in one lap.

Centreline choice: the centre of the drivable corridor. On a two-way street (an edge whose
reverse edge lies alongside) that is the road's centre between both directions; on a one-way
street the centre of its lanes. Across a junction the centreline is a straight chord between
the road centres through the junction's centre point (so turns pivot mid-junction, far from
the inner corner). It therefore keeps at least half a lane (1.6 m by default) of drivable
space on each side, enough for a 1.8 m wide car.
"""

from __future__ import annotations

import bisect
import collections
import functools
import hashlib
import heapq
import itertools
import json
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from memphis_sumo.errors import UserError
from memphis_sumo.track.netdata import NetData
from memphis_sumo.track.raster import _is_uturn, reverse_edges

log = logging.getLogger(__name__)

VIA_MAX_DISTANCE_M = 50.0  # a via point farther than this from every edge is off the network
VIA_SNAP_TOLERANCE_M = 3.0
PIVOT_CLEARANCE_M = 1.2  # a junction crossing should keep this far from the road's edge
PIVOT_MAX_DETOUR = 1.5  # a pivot path at most this much longer than the chord (a right
# angle turn's legs are 1.41 times its chord)
PIVOT_SLACK_M = 0.3  # ... or come this close to the most clearance any candidate keeps
JUNCTION_PIVOT_MAX_M = 30.0  # pivot turns on the junction centre when it is this close  # edges this much farther than the nearest still count as candidates


# --- the circuit --------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Circuit:
    """A closed route: its edges and centreline (metres, last point == first)."""

    name: str
    edges: tuple[str, ...]
    centreline_m: np.ndarray = field(repr=False)  # (M, 2) float64, closed
    s_m: np.ndarray = field(repr=False)  # (M,) cumulative arc length, s_m[0] = 0

    @property
    def length_m(self) -> float:
        return float(self.s_m[-1])

    @classmethod
    def from_centreline(cls, name: str, edges: Sequence[str], points_m: np.ndarray) -> Circuit:
        """Close the polyline (append the first point), drop repeated points, compute s."""
        pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 2)
        keep = np.ones(len(pts), dtype=bool)
        keep[1:] = np.hypot(*np.diff(pts, axis=0).T) > 1e-6
        pts = pts[keep]
        if np.hypot(*(pts[-1] - pts[0])) > 1e-6:
            pts = np.vstack([pts, pts[:1]])
        else:
            pts[-1] = pts[0]
        if len(pts) < 4:
            raise UserError(f"circuit {name!r}: too few centreline points to form a loop")
        s = np.zeros(len(pts))
        s[1:] = np.cumsum(np.hypot(*np.diff(pts, axis=0).T))
        return cls(name=name, edges=tuple(edges), centreline_m=pts, s_m=s)

    def project(self, x_m: Any, y_m: Any) -> tuple[np.ndarray, np.ndarray]:
        """Brute-force projection of points on the centreline: (s_m in [0, L), lateral_m > 0 left)."""
        x = np.atleast_1d(np.asarray(x_m, dtype=np.float64))
        y = np.atleast_1d(np.asarray(y_m, dtype=np.float64))
        a = self.centreline_m[:-1]
        d = np.diff(self.centreline_m, axis=0)
        seg2 = np.maximum((d**2).sum(axis=1), 1e-300)
        best_s = np.empty(len(x))
        best_lat = np.empty(len(x))
        for start in range(0, len(x), 4096):
            px = x[start : start + 4096, None]
            py = y[start : start + 4096, None]
            t = np.clip(((px - a[:, 0]) * d[:, 0] + (py - a[:, 1]) * d[:, 1]) / seg2, 0.0, 1.0)
            qx = a[:, 0] + t * d[:, 0]
            qy = a[:, 1] + t * d[:, 1]
            i = np.argmin((px - qx) ** 2 + (py - qy) ** 2, axis=1)
            rows = np.arange(len(i))
            seg = np.sqrt(seg2[i])
            best_s[start : start + 4096] = self.s_m[i] + t[rows, i] * seg
            cross = d[i, 0] * (py[:, 0] - a[i, 1]) - d[i, 1] * (px[:, 0] - a[i, 0])
            best_lat[start : start + 4096] = cross / seg
        best_s = np.where(best_s >= self.length_m, best_s - self.length_m, best_s)
        shape = np.shape(np.asarray(x_m))
        return best_s.reshape(shape), best_lat.reshape(shape)

    def pose_at(self, s_m: Any) -> np.ndarray:
        """Poses (…, 3) `x_m, y_m, heading_rad` on the centreline at arc lengths s (wrapped)."""
        s = np.mod(np.asarray(s_m, dtype=np.float64), self.length_m)
        i = np.clip(np.searchsorted(self.s_m, s, side="right") - 1, 0, len(self.s_m) - 2)
        d = self.centreline_m[i + 1] - self.centreline_m[i]
        seg = np.hypot(d[..., 0], d[..., 1])
        t = (s - self.s_m[i]) / np.maximum(seg, 1e-300)
        xy = self.centreline_m[i] + t[..., None] * d
        heading = np.arctan2(d[..., 1], d[..., 0])
        return np.concatenate([xy, heading[..., None]], axis=-1)

    def point_at(self, s_m: float) -> tuple[float, float]:
        """The centreline point (x_m, y_m) at one arc length s (wrapped): `pose_at`'s arithmetic
        in Python floats, bit for bit, without numpy's ~10 us of per-call overhead (a lane
        follower asks for one point every step)."""
        s_list, xy, d, seg = self._segments
        s = s_m % self.length_m
        i = min(max(bisect.bisect_right(s_list, s) - 1, 0), len(s_list) - 2)
        t = (s - s_list[i]) / max(seg[i], 1e-300)
        return xy[i][0] + t * d[i][0], xy[i][1] + t * d[i][1]

    @functools.cached_property
    def _segments(self) -> tuple[list[float], list[list[float]], list[list[float]], list[float]]:
        """s_m, the centreline, its segment vectors and lengths as Python lists (`point_at`)."""
        d = self.centreline_m[1:] - self.centreline_m[:-1]
        seg = np.hypot(d[:, 0], d[:, 1])
        return self.s_m.tolist(), self.centreline_m.tolist(), d.tolist(), seg.tolist()

    def spawn_poses(self, n: int, rng: np.random.Generator | None, random: bool) -> np.ndarray:
        """n poses (n, 3) on the centreline, heading along it; fixed start = s 0, else uniform s."""
        return self.pose_at(self.spawn_s(n, rng, random))

    def spawn_s(self, n: int, rng: np.random.Generator | None, random: bool) -> np.ndarray:
        """The arc lengths (n,) of `spawn_poses`: 0, or uniform on [0, length) from `rng`."""
        if not random:
            return np.zeros(n)
        if rng is None:
            raise ValueError("random spawn poses need an rng")
        return rng.uniform(0.0, self.length_m, size=n)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "edges": list(self.edges),
            "length_m": self.length_m,
            "centreline_m": self.centreline_m.round(4).tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Circuit:
        return cls.from_centreline(
            str(data["name"]), [str(e) for e in data["edges"]], np.asarray(data["centreline_m"])
        )


# --- routing ------------------------------------------------------------------------------
#
# Our own Dijkstra over the edge graph rather than sumolib's `Net.getShortestPath(vClass=...)`:
# sumolib follows every allowed connection, turnarounds included (its reversalPenalty only
# applies to bidi edges), and a circuit must make no U-turns; our graph drops the connections
# SUMO marks dir="t" (`NetData.turnarounds`) and keeps only edges passenger cars may use, which
# is what sumolib's vClass filter would do. One tree per via-point candidate also serves every
# leg starting there.

VIA_SEARCH_MAX_COMBINATIONS = 20_000  # direction choices tried when the shortest loop repeats


def _successors(net: NetData) -> dict[str, set[str]]:
    roads = {e.id for e in net.road_edges()}
    out: dict[str, set[str]] = {e: set() for e in roads}
    for c in net.connections:
        if (
            c.from_edge in roads
            and c.to_edge in roads
            and not _is_uturn(net, c.from_edge, c.to_edge)
        ):
            out[c.from_edge].add(c.to_edge)
    return out


def _dijkstra(
    net: NetData, succ: dict[str, set[str]], source: str
) -> tuple[dict[str, float], dict[str, str]]:
    """Shortest paths from `source` over the edge graph; cost of a path = lengths of its edges
    after the source (so dist[b] includes b's length)."""
    dist = {source: 0.0}
    prev: dict[str, str] = {}
    heap = [(0.0, source)]
    while heap:
        d, u = heapq.heappop(heap)
        if d > dist.get(u, math.inf):
            continue
        for v in succ.get(u, ()):
            nd = d + net.edges[v].length_m
            if nd < dist.get(v, math.inf):
                dist[v] = nd
                prev[v] = u
                heapq.heappush(heap, (nd, v))
    return dist, prev


def _path(prev: dict[str, str], source: str, target: str) -> list[str]:
    path = [target]
    while path[-1] != source:
        path.append(prev[path[-1]])
    return path[::-1]


def _label(point: tuple[float, float], lonlat: bool) -> str:
    return (
        f"lat,lon {point[0]:.5f},{point[1]:.5f}" if lonlat else f"x,y {point[0]:.1f},{point[1]:.1f}"
    )


def dead_end_reason(net: NetData, succ: dict[str, set[str]], edge_id: str) -> str | None:
    """Why no circuit can leave `edge_id` (None if one can): only a U-turn, or nothing at all."""
    if succ.get(edge_id):
        return None
    if any(a == edge_id for a, _ in net.turnarounds):
        return f"edge {edge_id!r} is a dead end: only a U-turn leaves it (circuits make none)"
    return f"edge {edge_id!r} is a dead end: no connection leaves it"


def _no_route(net: NetData, succ: dict[str, set[str]], a: str, what: str) -> UserError:
    reason = dead_end_reason(net, succ, a)
    return UserError(f"circuit cannot be closed: {what}" + (f" ({reason})" if reason else ""))


def snap_candidates(net: NetData, x_m: float, y_m: float, label: str) -> list[str]:
    """Road edges near (x, y): all within VIA_SNAP_TOLERANCE_M of the nearest one, and the
    opposite direction of each (on a two-way street either direction passes the point; the
    routing picks the one that visits the via points in order in one lap)."""
    import shapely

    roads = net.road_edges()
    if not roads:
        raise UserError(f"{net.path}: no edges passenger cars may use")
    lines = shapely.linestrings(
        np.concatenate([e.lanes[0].shape_m for e in roads]),
        indices=np.repeat(np.arange(len(roads)), [len(e.lanes[0].shape_m) for e in roads]),
    )
    dist = shapely.distance(lines, shapely.points(x_m, y_m))
    nearest = float(dist.min())
    if nearest > VIA_MAX_DISTANCE_M:
        raise UserError(
            f"via point {label}: off the network, {nearest:.0f} m from the nearest drivable edge "
            f"(at most {VIA_MAX_DISTANCE_M:.0f} m allowed)"
        )
    order = np.argsort(dist)
    near = [roads[i].id for i in order if dist[i] <= nearest + VIA_SNAP_TOLERANCE_M][:12]
    reverse = reverse_edges(net)
    index = {e.id: i for i, e in enumerate(roads)}
    out = list(near)
    for e in near:
        rev = reverse.get(e)
        # the opposite direction of the same street: no farther than the road is wide
        width = sum(lane.width_m for lane in net.edges[e].lanes)
        if rev is not None and rev not in out and rev in index:
            width += sum(lane.width_m for lane in net.edges[rev].lanes)
            if dist[index[rev]] <= nearest + VIA_SNAP_TOLERANCE_M + width:
                out.append(rev)
    return out


def _position_on(net: NetData, edge_id: str, x_m: float, y_m: float) -> float:
    """Arc length (m) along the edge's first lane of the point's projection."""
    import shapely

    line = shapely.linestrings(net.edges[edge_id].lanes[0].shape_m)
    return float(shapely.line_locate_point(line, shapely.points(x_m, y_m)))


def _cycle(
    net: NetData, succ: dict[str, set[str]], trees: dict[str, tuple[dict, dict]], edge_id: str
) -> tuple[float, list[str]]:
    """The shortest way round from the end of `edge_id` back onto it: (cost, edges after it,
    ending with it), or (inf, [])."""
    dist, prev = trees[edge_id]
    best, via = math.inf, None
    for p, d in dist.items():
        if edge_id in succ.get(p, ()) and d + net.edges[edge_id].length_m < best:
            best, via = d + net.edges[edge_id].length_m, p
    if via is None:
        return math.inf, []
    return best, [*_path(prev, edge_id, via)[1:], edge_id]


def route_via(
    net: NetData, points_xy: Sequence[tuple[float, float]], labels: Sequence[str]
) -> list[str]:
    """The shortest closed edge loop visiting the via points in order, once.

    Each via point may be passed in either direction of its street. Via points on one edge
    are passed in the order they lie along it; one lying behind the previous needs the way
    round. The shortest choice wins unless it drives some edge twice (via points given out of
    driving order on a one-way ring need a second lap) or a two-way street both ways; then
    the shortest choice that does not (an out-and-back on a two-way street only if nothing
    else exists); a loop that must drive an edge twice is a UserError saying so.
    """
    if len(points_xy) < 2:
        raise UserError("circuit: need at least 2 via points to form a loop")
    succ = _successors(net)
    cands = [snap_candidates(net, x, y, lab) for (x, y), lab in zip(points_xy, labels, strict=True)]
    for cs, lab in zip(cands, labels, strict=True):
        reasons = [dead_end_reason(net, succ, c) for c in cs]
        if all(reasons):
            raise UserError(f"circuit cannot pass via point {lab}: {reasons[0]}")
    pos = [
        {c: _position_on(net, c, x, y) for c in cs}
        for cs, (x, y) in zip(cands, points_xy, strict=True)
    ]
    trees = {c: _dijkstra(net, succ, c) for cs in cands for c in cs}
    cycles: dict[str, tuple[float, list[str]]] = {}

    def leg(i: int, a: str, j: int, b: str) -> tuple[float, list[str] | None]:
        """Cost and edges (after a, up to b) of the leg from via point i on a to j on b."""
        if a == b and pos[j][b] >= pos[i][a] - 1e-6:
            return 0.0, []
        if a == b:
            if a not in cycles:
                cycles[a] = _cycle(net, succ, trees, a)
            c, path = cycles[a]
            return c, (path if path else None)
        d = trees[a][0].get(b, math.inf)
        return d, (_path(trees[a][1], a, b)[1:] if d < math.inf else None)

    def cost(i: int, a: str, j: int, b: str) -> float:
        if a == b or b in trees[a][0]:
            return leg(i, a, j, b)[0]
        return math.inf

    def join(choice: Sequence[str]) -> list[str]:
        edges = [choice[0]]
        for i in range(len(choice)):
            j = (i + 1) % len(choice)
            edges.extend(leg(i, choice[i], j, choice[j])[1] or [])
        if len(edges) > 1 and edges[-1] == edges[0]:
            edges.pop()
        if len(edges) < 2:
            raise UserError("circuit: the via points collapse onto a single edge; spread them out")
        return edges

    k = len(cands)
    for i in range(k):
        j = (i + 1) % k
        if all(cost(i, a, j, b) == math.inf for a in cands[i] for b in cands[j]):
            raise UserError(
                f"circuit cannot be closed: no route from via point {labels[i]} "
                f"to via point {labels[j]} over passenger edges without U-turns"
            )
    choice, total = _shortest_choice(cands, cost)
    if choice is None:
        raise UserError(
            f"circuit cannot be closed through via points {', '.join(labels)} "
            "(no loop over passenger edges without U-turns)"
        )
    reverse = reverse_edges(net)
    loop = join(choice)
    if _repeats(net, loop, reverse) == (1, 1):
        return loop
    fallback = loop if _repeats(net, loop, reverse)[0] == 1 else None
    if math.prod(len(c) for c in cands) <= VIA_SEARCH_MAX_COMBINATIONS:
        ranked = sorted(
            (sum(cost(i, ch[i], (i + 1) % k, ch[(i + 1) % k]) for i in range(k)), ch)
            for ch in itertools.product(*cands)
        )
        for c, ch in ranked:
            if c == math.inf:
                break
            candidate = join(ch)
            edges_twice, streets_twice = _repeats(net, candidate, reverse)
            if (edges_twice, streets_twice) == (1, 1):
                return candidate
            if edges_twice == 1 and fallback is None:
                fallback = candidate
    if fallback is not None:  # drives a two-way street both ways (out and back): allowed
        return fallback
    laps = _repeats(net, loop, reverse)[0]
    raise UserError(
        f"circuit through via points {', '.join(labels)}: in this order they can only be "
        f"visited by driving the same streets {laps} times ({total:.0f} m); a circuit passes "
        "them once: give the via points in driving order"
    )


def _repeats(net: NetData, loop: Sequence[str], reverse: dict[str, str]) -> tuple[int, int]:
    """How often the loop drives its most driven edge, and its most driven street (an edge
    or its reverse sharing its centreline: an undivided two-way street)."""
    edges = collections.Counter(loop)
    streets = collections.Counter(
        min(e, reverse[e]) if e in reverse and _shares_centre(net, e, reverse[e]) else e
        for e in loop
    )
    return max(edges.values()), max(streets.values())


def _shortest_choice(cands: Sequence[Sequence[str]], cost) -> tuple[list[str] | None, float]:
    """One candidate edge per via point minimising the closed loop's length (exact DP)."""
    best_total, best_choice = math.inf, None
    k = len(cands)
    for start in cands[0]:
        layer = {start: (0.0, [start])}
        for i in range(1, k):
            nxt = {}
            for b in cands[i]:
                opts = [(c + cost(i - 1, a, i, b), ch) for a, (c, ch) in layer.items()]
                if not opts:
                    break
                c, ch = min(opts, key=lambda o: o[0])
                if c < math.inf:
                    nxt[b] = (c, [*ch, b])
            layer = nxt
        for a, (c, ch) in layer.items():
            total = c + cost(k - 1, a, 0, start)
            if total < best_total:
                best_total, best_choice = total, ch
    return best_choice, best_total


def _join_legs(stops: Sequence[str], trees: dict[str, tuple[dict, dict]]) -> list[str]:
    edges = [stops[0]]
    for i in range(len(stops)):
        a, b = stops[i], stops[(i + 1) % len(stops)]
        if a == b:
            continue
        edges.extend(_path(trees[a][1], a, b)[1:])
    if len(edges) > 1 and edges[-1] == edges[0]:
        edges.pop()
    if len(edges) < 2:
        raise UserError("circuit: the via points collapse onto a single edge; spread them out")
    return edges


def route_edges(net: NetData, edges: Sequence[str]) -> list[str]:
    """Complete an edge list into a closed loop with shortest paths between consecutive edges."""
    roads = {e.id for e in net.road_edges()}
    for e in edges:
        if e not in roads:
            raise UserError(f"edge {e!r}: not a passenger edge of {net.path}")
    stops = list(edges)
    if len(stops) > 1 and stops[-1] == stops[0]:
        stops.pop()
    if not stops:
        raise UserError("circuit: empty edge list")
    succ = _successors(net)
    trees = {e: _dijkstra(net, succ, e) for e in set(stops)}
    for i, a in enumerate(stops):
        b = stops[(i + 1) % len(stops)]
        if a != b and b not in trees[a][0]:
            raise _no_route(net, succ, a, f"no route from edge {a!r} to edge {b!r}")
    if len(stops) == 1:
        raise UserError("circuit: give at least 2 edges to form a loop")
    return _join_legs(stops, trees)


# --- centreline ---------------------------------------------------------------------------


def offset_polyline(points: np.ndarray, d_m: float) -> np.ndarray:
    """Offset a polyline to its left by d (mitred joins, mitre limited to 2 d)."""
    pts = np.asarray(points, dtype=np.float64)
    seg = np.diff(pts, axis=0)
    lengths = np.hypot(seg[:, 0], seg[:, 1])
    keep = lengths > 1e-9
    if not keep.any():
        return pts.copy()
    pts = np.vstack([pts[:1], pts[1:][keep]])
    seg = seg[keep] / lengths[keep, None]
    normals = np.stack([-seg[:, 1], seg[:, 0]], axis=1)
    vertex_n = np.vstack([normals[:1], normals[:-1] + normals[1:], normals[-1:]])
    vertex_n /= np.maximum(np.hypot(vertex_n[:, 0], vertex_n[:, 1]), 1e-12)[:, None]
    seg_n = np.vstack([normals[:1], normals])
    cos_half = np.maximum((vertex_n * seg_n).sum(axis=1), 0.5)
    return pts + vertex_n * (d_m / cos_half)[:, None]


def edge_centreline(net: NetData, edge_id: str, reverse: dict[str, str]) -> np.ndarray:
    """Centre of edge_id's corridor: its passenger lanes (a sidewalk or bike lane is not drawn
    into the mask), across both directions if its reverse edge lies alongside."""
    lanes = net.edges[edge_id].lanes
    right, left = _passenger_span(lanes)  # offsets from the edge's right border
    rev = reverse.get(edge_id)
    if rev is not None and _shares_centre(net, edge_id, rev):
        rev_lanes = net.edges[rev].lanes
        rev_right, _ = _passenger_span(rev_lanes)
        left = sum(lane.width_m for lane in lanes) + sum(lane.width_m for lane in rev_lanes)
        left -= rev_right
    return offset_polyline(lanes[0].shape_m, (right + left) / 2.0 - lanes[0].width_m / 2.0)


def _passenger_span(lanes) -> tuple[float, float]:
    """Offsets (m, from the edge's right border) of its passenger lanes' right and left edges."""
    idx = [i for i, lane in enumerate(lanes) if lane.passenger] or list(range(len(lanes)))
    right = sum(lane.width_m for lane in lanes[: idx[0]])
    return right, right + sum(lane.width_m for lane in lanes[idx[0] : idx[-1] + 1])


def _shares_centre(net: NetData, edge_id: str, rev: str) -> bool:
    """The reverse edge's left border runs along this edge's (within 1 m): one undivided road."""
    lane, rev_lane = net.edges[edge_id].lanes[-1], net.edges[rev].lanes[-1]
    left = offset_polyline(lane.shape_m, lane.width_m / 2.0)
    rev_left = offset_polyline(rev_lane.shape_m, rev_lane.width_m / 2.0)
    # at a quarter, half and three quarters of its length (a median may open anywhere)
    line_s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(left, axis=0).T))])
    probes = [
        np.array([np.interp(f * line_s[-1], line_s, left[:, i]) for i in (0, 1)])
        for f in (0.25, 0.5, 0.75)
    ]
    return all(_point_polyline_distance(p, rev_left) < 1.0 for p in probes)


def _through_junctions(
    net: NetData, loop: Sequence[str], pieces: list[np.ndarray]
) -> list[np.ndarray]:
    """Join consecutive pieces across each junction, so that the centreline stays on the road.

    Candidates: through the junction's centre (a turn then pivots mid-junction, far from the
    inner corner), the straight chord, and SUMO's internal lane for the movement. A turn
    (SUMO's connection dir l/r/L/R) prefers the pivot, straight on the chord (a joined
    junction's centre may lie off the through path: a pivot would add an S-bend), SUMO's
    internal lane (in the rightmost lane, off the road's centre) comes last;
    the first preferred one keeping PIVOT_CLEARANCE_M from the road's edge, or within
    PIVOT_SLACK_M of the most clearance a candidate keeps, wins.
    """
    import shapely

    from memphis_sumo.track.raster import drivable_parts, internal_lanes_between, polygons_of

    lanes, outlines = drivable_parts(net, loop)
    road = shapely.union_all(polygons_of(lanes, outlines))
    border = shapely.boundary(road)
    direction = {(c.from_edge, c.to_edge): c.direction for c in net.connections}

    def clearance(path: np.ndarray) -> float:
        """Least distance from the path (sampled every 0.25 m) to the road's edge, < 0 off it."""
        line = shapely.linestrings(path)
        pts = shapely.line_interpolate_point(line, np.arange(0.0, shapely.length(line), 0.25))
        d = shapely.distance(pts, border)
        return float(np.where(shapely.contains(road, pts), d, -d).min()) if len(d) else 0.0

    out = []
    for i, (edge_id, piece) in enumerate(zip(loop, pieces, strict=True)):
        node = net.junctions.get(net.edges[edge_id].to_node)
        nxt_id = loop[(i + 1) % len(loop)]
        nxt = pieces[(i + 1) % len(pieces)]
        options: dict[str, np.ndarray] = {"chord": np.empty((0, 2))}
        if node is not None:
            centre = np.array([node.x_m, node.y_m])
            near = max(np.hypot(*(piece[-1] - centre)), np.hypot(*(nxt[0] - centre)))
            a, b = piece[-1], nxt[0]
            detour = np.hypot(*(a - centre)) + np.hypot(*(centre - b))
            # not where the centre lies behind the turn (the path would double back)
            if near < JUNCTION_PIVOT_MAX_M and detour <= PIVOT_MAX_DETOUR * np.hypot(*(a - b)):
                options["pivot"] = centre[None, :]
        internal = internal_lanes_between(net, edge_id, nxt_id)
        if internal:
            options["internal"] = min(internal, key=lambda lane: lane.index).shape_m
        # straight on: no kink toward a junction centre off the through path; turns: pivot
        straight = direction.get((edge_id, nxt_id), "s") in ("s", "")
        order = ("chord", "internal", "pivot") if straight else ("pivot", "chord", "internal")
        scored = [
            (clearance(np.vstack([piece[-1:], options[k], nxt[:1]])), k)
            for k in order
            if k in options
        ]
        most = max(c for c, _ in scored)
        best = next(k for c, k in scored if c >= min(most - PIVOT_SLACK_M, PIVOT_CLEARANCE_M))
        out.append(np.vstack([piece, options[best]]))
    return out


def _point_polyline_distance(p: np.ndarray, line: np.ndarray) -> float:
    a, d = line[:-1], np.diff(line, axis=0)
    t = np.clip(((p - a) * d).sum(axis=1) / np.maximum((d**2).sum(axis=1), 1e-300), 0.0, 1.0)
    q = a + t[:, None] * d
    return float(np.hypot(*(q - p).T).min())


def custom_circuit_name(
    net_file: Path,
    via: Sequence[Sequence[float]] | None = None,
    via_xy: Sequence[Sequence[float]] | None = None,
    edges: Sequence[str] | None = None,
) -> str | None:
    """A name for a circuit given by via points or edges: `<net>-<kind>-<digest>`, e.g.
    `spreewaldring-edges-1a2b3c4d` (None when none is given). Same points, same name."""
    for kind, value in (("via", via), ("via_xy", via_xy), ("edges", edges)):
        if value is not None:
            text = json.dumps([list(v) if not isinstance(v, str) else v for v in value])
            digest = hashlib.sha256(text.encode()).hexdigest()[:8]
            return f"{Path(net_file).name.split('.')[0]}-{kind.replace('_', '')}-{digest}"
    return None


def build_circuit(
    net: NetData,
    name: str,
    via_lonlat: Sequence[tuple[float, float]] | None = None,
    via_xy: Sequence[tuple[float, float]] | None = None,
    edges: Sequence[str] | None = None,
) -> Circuit:
    """A Circuit from via points (lat, lon pairs or SUMO x, y) or an edge list."""
    if sum(v is not None for v in (via_lonlat, via_xy, edges)) != 1:
        raise UserError(f"circuit {name!r}: give exactly one of via (lat/lon), via_xy or edges")
    if edges is not None:
        loop = route_edges(net, edges)
        start_xy = None
    else:
        if via_lonlat is not None:
            lat = np.array([p[0] for p in via_lonlat], dtype=np.float64)
            lon = np.array([p[1] for p in via_lonlat], dtype=np.float64)
            xs, ys = net.georef.from_lonlat(lon, lat)
            points = list(zip(xs.tolist(), ys.tolist(), strict=True))
            labels = [_label(p, True) for p in via_lonlat]
        else:
            points = [(float(x), float(y)) for x, y in via_xy]  # type: ignore[union-attr]
            labels = [_label(p, False) for p in points]
        loop = route_via(net, points, labels)
        start_xy = np.array(points[0])
    reverse = reverse_edges(net)
    pieces = [edge_centreline(net, e, reverse) for e in loop]
    if start_xy is not None:  # start the loop at the edge beginning nearest via point 0
        first = int(np.argmin([np.hypot(*(p[0] - start_xy)) for p in pieces]))
        loop, pieces = loop[first:] + loop[:first], pieces[first:] + pieces[:first]
    pieces = _through_junctions(net, loop, pieces)
    if len(set(loop)) < len(loop):
        log.warning("circuit %r drives some edges twice; progress uses a local search", name)
    return Circuit.from_centreline(name, loop, np.vstack(pieces))
