"""Circuits: closed routes through a SUMO net, their centreline, progress and spawn poses.

A circuit is given as via points (lat/lon or SUMO x/y) or as an edge list; gaps between them
and the closing leg back to the start are filled with shortest paths over passenger edges
(no U-turns). Each via point may snap to any edge within a few metres of the nearest one; the
combination giving the shortest closed loop wins, so via points at junctions work.

Centreline choice: the centre of the drivable corridor. On a two-way street (an edge whose
reverse edge lies alongside) that is the road's centre between both directions; on a one-way
street the centre of its lanes. Across a junction the centreline is a straight chord between
the road centres through the junction's centre point (so turns pivot mid-junction, far from
the inner corner). It therefore keeps at least half a lane (1.6 m by default) of drivable
space on each side, enough for a 1.8 m wide car.
"""

from __future__ import annotations

import heapq
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from memphis_sumo.errors import UserError
from memphis_sumo.track.netdata import NetData
from memphis_sumo.track.raster import _is_uturn, reverse_edges

log = logging.getLogger(__name__)

VIA_MAX_DISTANCE_M = 50.0  # a via point farther than this from every edge is off the network
VIA_SNAP_TOLERANCE_M = 3.0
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


def snap_candidates(net: NetData, x_m: float, y_m: float, label: str) -> list[str]:
    """Road edges near (x, y): all within VIA_SNAP_TOLERANCE_M of the nearest one."""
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
    return [roads[i].id for i in order if dist[i] <= nearest + VIA_SNAP_TOLERANCE_M][:12]


def route_via(
    net: NetData, points_xy: Sequence[tuple[float, float]], labels: Sequence[str]
) -> list[str]:
    """The shortest closed edge loop visiting the via points in order."""
    if len(points_xy) < 2:
        raise UserError("circuit: need at least 2 via points to form a loop")
    succ = _successors(net)
    cands = [snap_candidates(net, x, y, lab) for (x, y), lab in zip(points_xy, labels, strict=True)]
    trees = {c: _dijkstra(net, succ, c) for cs in cands for c in cs}

    def cost(a: str, b: str) -> float:
        return 0.0 if a == b else trees[a][0].get(b, math.inf)

    k = len(cands)
    for i in range(k):
        j = (i + 1) % k
        if all(cost(a, b) == math.inf for a in cands[i] for b in cands[j]):
            raise UserError(
                f"circuit cannot be closed: no route from via point {labels[i]} "
                f"to via point {labels[j]}"
            )
    best_total, best_choice = math.inf, None
    for start in cands[0]:
        layer = {start: (0.0, [start])}
        for i in range(1, k):
            nxt = {}
            for b in cands[i]:
                opts = [(c + cost(a, b), ch) for a, (c, ch) in layer.items()]
                if not opts:
                    break
                c, ch = min(opts, key=lambda o: o[0])
                if c < math.inf:
                    nxt[b] = (c, [*ch, b])
            layer = nxt
        for a, (c, ch) in layer.items():
            total = c + cost(a, start)
            if total < best_total:
                best_total, best_choice = total, ch
    if best_choice is None:
        raise UserError(
            f"circuit cannot be closed through via points {', '.join(labels)} "
            "(no loop over passenger edges without U-turns)"
        )
    return _join_legs(best_choice, trees)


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
            raise UserError(f"circuit cannot be closed: no route from edge {a!r} to edge {b!r}")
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
    """Centre of edge_id's corridor: the road centre if its reverse edge lies alongside."""
    edge = net.edges[edge_id]
    lanes = edge.lanes
    total_w = sum(lane.width_m for lane in lanes)
    w0 = lanes[0].width_m
    offset = total_w / 2.0 - w0 / 2.0
    rev = reverse.get(edge_id)
    if rev is not None:
        rev_lanes = net.edges[rev].lanes
        left = offset_polyline(lanes[-1].shape_m, lanes[-1].width_m / 2.0)
        rev_left = offset_polyline(rev_lanes[-1].shape_m, rev_lanes[-1].width_m / 2.0)
        mid = left[len(left) // 2] if len(left) > 2 else left.mean(axis=0)
        if _point_polyline_distance(mid, rev_left) < 1.0:
            offset = (total_w + sum(lane.width_m for lane in rev_lanes)) / 2.0 - w0 / 2.0
    return offset_polyline(lanes[0].shape_m, offset)


def _through_junctions(
    net: NetData, loop: Sequence[str], pieces: list[np.ndarray]
) -> list[np.ndarray]:
    """Append each junction's centre to the piece ending there, so a turn pivots mid-junction
    (most clearance from the inner corner) rather than cutting the corner with a chord."""
    out = []
    for i, (edge_id, piece) in enumerate(zip(loop, pieces, strict=True)):
        node = net.junctions.get(net.edges[edge_id].to_node)
        nxt = pieces[(i + 1) % len(pieces)]
        if node is not None:
            centre = np.array([node.x_m, node.y_m])
            near = max(np.hypot(*(piece[-1] - centre)), np.hypot(*(nxt[0] - centre)))
            if near < JUNCTION_PIVOT_MAX_M:
                piece = np.vstack([piece, centre])
        out.append(piece)
    return out


def _point_polyline_distance(p: np.ndarray, line: np.ndarray) -> float:
    a, d = line[:-1], np.diff(line, axis=0)
    t = np.clip(((p - a) * d).sum(axis=1) / np.maximum((d**2).sum(axis=1), 1e-300), 0.0, 1.0)
    q = a + t[:, None] * d
    return float(np.hypot(*(q - p).T).min())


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
