"""SUMO net -> boolean drivable mask: lanes buffered by half their width plus junction shapes.

Polygons are built with shapely and filled by a numba scanline kernel that samples pixel
centres exactly (pixel `(row, col)` is drivable iff its centre `(col + 0.5, row + 0.5)` lies
inside a polygon, even-odd rule per polygon, union over polygons), consistent with
`GeoTransform`. PIL's polygon fill rounds vertices to whole pixels, hence our own kernel.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from pathlib import Path

import numba
import numpy as np

from memphis_sumo.errors import UserError
from memphis_sumo.track.geo import GeoTransform
from memphis_sumo.track.netdata import Lane, NetData, read_net

log = logging.getLogger(__name__)

DEFAULT_MAX_PIXELS = 400_000_000  # 400 M pixels: ~400 MB as a bool mask
LANE_QUAD_SEGS = 4  # shapely round-cap/join resolution for lane buffers
# Lanes are buffered this much beyond half their width, so that neighbouring lanes (which
# share a border exactly) overlap instead of leaving a zero-width sliver that a pixel centre
# can fall into.
LANE_OVERLAP_M = 0.01


def reverse_edges(net: NetData) -> dict[str, str]:
    """For each normal passenger edge, the edge running the opposite way between the same nodes
    alongside it (the other direction of the street). Not just any edge between the same nodes
    backwards: a ring road split into two edges has both halves between the same junctions."""
    by_nodes: dict[tuple[str, str], list[str]] = {}
    for edge in net.road_edges():
        by_nodes.setdefault((edge.from_node, edge.to_node), []).append(edge.id)
    out: dict[str, str] = {}
    for edge in net.road_edges():
        candidates = [
            c
            for c in by_nodes.get((edge.to_node, edge.from_node), [])
            if _alongside(net, edge.id, c)
        ]
        if candidates:
            out[edge.id] = min(candidates, key=lambda c: _shape_gap(net, edge.id, c))
    return out


def _alongside(net: NetData, a: str, b: str) -> bool:
    """b's lanes run next to a's: a's leftmost lane's middle vertex lies within both roads'
    width (plus 2 m for a median) of b's leftmost lane."""
    import shapely

    pa = net.edges[a].lanes[-1].shape_m
    pb = net.edges[b].lanes[-1].shape_m
    width = sum(lane.width_m for e in (a, b) for lane in net.edges[e].lanes)
    mid = shapely.points(*pa[len(pa) // 2]) if len(pa) > 2 else shapely.points(*pa.mean(axis=0))
    return float(shapely.distance(mid, shapely.linestrings(pb))) <= width + 2.0


def _shape_gap(net: NetData, a: str, b: str) -> float:
    pa = net.edges[a].lanes[-1].shape_m
    pb = net.edges[b].lanes[-1].shape_m
    return float(np.hypot(*(pa.mean(axis=0) - pb.mean(axis=0))))


def _is_uturn(net: NetData, a: str, b: str) -> bool:
    """Edge a -> b is a U-turn: SUMO marks their connection as a turnaround (dir="t"). Not a
    comparison of junction ids: a ring split into two edges between the same two junctions
    runs a -> b straight on."""
    return (a, b) in net.turnarounds


def internal_lanes_between(net: NetData, a: str, b: str) -> list[Lane]:
    """Internal lanes (following split via chains) of the connections from edge a to edge b."""
    by_from: dict[str, list[tuple[str, str]]] = {}
    for c in net.connections:
        by_from.setdefault(c.from_edge, []).append((c.to_edge, c.via))
    out: list[Lane] = []
    stack = [via for to, via in by_from.get(a, []) if to == b and via]
    seen: set[str] = set()
    while stack:
        lane_id = stack.pop()
        if lane_id in seen:
            continue
        seen.add(lane_id)
        try:
            out.append(net.lane(lane_id))
        except (KeyError, IndexError, ValueError):
            continue
        internal_edge = lane_id.rpartition("_")[0]
        stack.extend(via for to, via in by_from.get(internal_edge, []) if to == b and via)
    return out


def drivable_parts(
    net: NetData, edges: Sequence[str] | None = None
) -> tuple[list[Lane], list[np.ndarray]]:
    """The lanes and junction outlines to draw.

    `edges=None`: network mode, every passenger lane (internal ones too) and every junction a
    passenger edge touches. Otherwise circuit mode: the given edges and their reverse edges,
    the internal lanes joining any two of them (no U-turns), and the junctions they touch.
    """
    if edges is None:
        lanes = [
            lane
            for edge in net.edges.values()
            if edge.function in ("", "internal")
            for lane in edge.lanes
            if lane.passenger
        ]
        nodes = {n for e in net.road_edges() for n in (e.from_node, e.to_node)}
    else:
        reverse = reverse_edges(net)
        chosen: list[str] = []
        for edge_id in edges:
            if edge_id not in net.edges:
                raise UserError(f"edge {edge_id!r}: not in {net.path}")
            chosen.append(edge_id)
            if edge_id in reverse:
                chosen.append(reverse[edge_id])
        chosen = list(dict.fromkeys(chosen))
        lanes = [lane for e in chosen for lane in net.edges[e].lanes if lane.passenger]
        nodes = {n for e in chosen for n in (net.edges[e].from_node, net.edges[e].to_node)}
        for a in chosen:
            for b in chosen:
                ea, eb = net.edges[a], net.edges[b]
                if a != b and ea.to_node == eb.from_node and not _is_uturn(net, a, b):
                    lanes.extend(
                        lane for lane in internal_lanes_between(net, a, b) if lane.passenger
                    )
    outlines = [
        net.junctions[n].shape_m
        for n in sorted(nodes)
        if n in net.junctions
        and net.junctions[n].shape_m is not None
        and len(net.junctions[n].shape_m) >= 3
    ]
    return lanes, outlines


def polygons_of(lanes: Sequence[Lane], outlines: Sequence[np.ndarray]):
    """Shapely polygons (array) of the buffered lanes and junction outlines, in metres."""
    import shapely

    geoms = []
    if lanes:
        lines = shapely.linestrings(
            np.concatenate([lane.shape_m for lane in lanes]),
            indices=np.repeat(np.arange(len(lanes)), [len(lane.shape_m) for lane in lanes]),
        )
        half = np.array([lane.width_m / 2.0 + LANE_OVERLAP_M for lane in lanes])
        geoms.append(shapely.buffer(lines, half, quad_segs=LANE_QUAD_SEGS, cap_style="round"))
    if outlines:
        rings = shapely.linearrings(
            np.concatenate(outlines),
            indices=np.repeat(np.arange(len(outlines)), [len(o) for o in outlines]),
        )
        # a real OSM junction's outline may cross itself: made valid, or GEOS's union fails
        geoms.append(shapely.make_valid(shapely.polygons(rings)))
    if not geoms:
        return np.array([], dtype=object)
    parts = shapely.get_parts(np.concatenate(geoms))
    polygon = shapely.get_type_id(parts) == shapely.GeometryType.POLYGON
    return parts[polygon]  # not the lines or points make_valid may leave


def _flatten(polys) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Polygons -> (coords (P, 2) metres, ring_offsets (R+1,), poly_offsets (Q+1,))."""
    import shapely

    polys = polys[~shapely.is_empty(polys)]
    rings, ring_poly = shapely.get_rings(polys, return_index=True)
    coords, coord_ring = shapely.get_coordinates(rings, return_index=True)
    ring_offsets = np.zeros(len(rings) + 1, dtype=np.int64)
    ring_offsets[1:] = np.cumsum(np.bincount(coord_ring, minlength=len(rings)))
    poly_offsets = np.zeros(len(polys) + 1, dtype=np.int64)
    poly_offsets[1:] = np.cumsum(np.bincount(ring_poly, minlength=len(polys)))
    return coords, ring_offsets, poly_offsets


@numba.njit(cache=True, nogil=True)
def fill_polygons(mask, cols, rows, ring_offsets, poly_offsets):  # pragma: no cover - numba
    """Set `mask` True at pixels whose centre is inside a polygon (even-odd per polygon).

    cols/rows: continuous pixel coordinates of all ring vertices (rings closed or not);
    ring_offsets[r]..ring_offsets[r+1] are ring r's vertices, poly_offsets[p].. its rings.
    """
    height, width = mask.shape
    for p in range(len(poly_offsets) - 1):
        r0, r1 = poly_offsets[p], poly_offsets[p + 1]
        c0, c1 = ring_offsets[r0], ring_offsets[r1]
        if c1 - c0 < 3:
            continue
        y_lo = rows[c0]
        y_hi = rows[c0]
        for i in range(c0, c1):
            y_lo = min(y_lo, rows[i])
            y_hi = max(y_hi, rows[i])
        row_lo = max(0, int(math.ceil(y_lo - 0.5)))
        row_hi = min(height - 1, int(math.floor(y_hi - 0.5)))
        xs = np.empty(c1 - c0, dtype=np.float64)
        for row in range(row_lo, row_hi + 1):
            yc = row + 0.5
            n = 0
            for r in range(r0, r1):
                a, b = ring_offsets[r], ring_offsets[r + 1]
                for i in range(a, b):
                    j = i + 1 if i + 1 < b else a
                    y0 = rows[i]
                    y1 = rows[j]
                    if (y0 <= yc) != (y1 <= yc):
                        xs[n] = cols[i] + (yc - y0) * (cols[j] - cols[i]) / (y1 - y0)
                        n += 1
            if n < 2:
                continue
            xs[:n].sort()
            for k in range(0, n - 1, 2):
                start = max(0, int(math.ceil(xs[k] - 0.5)))
                stop = min(width, int(math.ceil(xs[k + 1] - 0.5)))
                for col in range(start, stop):
                    mask[row, col] = True


# Enclosed non-drivable areas up to this size are seams between lane polygons (pixel centres
# falling between a lane's buffer and a junction outline at a bend), not kerbs: a traffic
# island or a block is far larger than this, which is smaller than half a car's footprint.
MAX_HOLE_M2 = 4.0


@numba.njit(cache=True)
def label_holes(mask):  # pragma: no cover - numba
    """Label the non-drivable areas not connected to the raster's border (8-connected).

    Returns `(labels, sizes)`: labels[r, c] = k >= 1 for a pixel of enclosed area k (0 for
    drivable pixels and for non-drivable ones connected to the border), sizes[k] its pixel
    count (sizes[0] = 0). Two raster passes with union-find (one array, flat pixel indices).
    """
    h, w = mask.shape
    parent = np.full(h * w, -1, np.int32)  # -1: drivable
    for r in range(h):
        for c in range(w):
            if mask[r, c]:
                continue
            i = r * w + c
            parent[i] = i
            if c > 0 and parent[i - 1] >= 0:
                _union(parent, i, i - 1)
            if r > 0:
                for cc in range(max(c - 1, 0), min(c + 2, w)):
                    j = i - w + cc - c
                    if parent[j] >= 0:
                        _union(parent, i, j)
    outside = np.zeros(h * w, np.bool_)
    for r in range(h):
        for c in (0, w - 1):
            if parent[r * w + c] >= 0:
                outside[_find(parent, r * w + c)] = True
    for c in range(w):
        for r in (0, h - 1):
            if parent[r * w + c] >= 0:
                outside[_find(parent, r * w + c)] = True
    labels = np.zeros((h, w), np.int32)
    ids = np.zeros(h * w, np.int32)  # root -> label
    n = 0
    for r in range(h):
        for c in range(w):
            i = r * w + c
            if parent[i] < 0:
                continue
            root = _find(parent, i)
            if outside[root]:
                continue
            if ids[root] == 0:
                n += 1
                ids[root] = n
            labels[r, c] = ids[root]
    sizes = np.zeros(n + 1, np.int64)
    for r in range(h):
        for c in range(w):
            sizes[labels[r, c]] += 1
    sizes[0] = 0
    return labels, sizes


@numba.njit(cache=True, inline="always")
def _find(parent, i):  # pragma: no cover - numba
    root = i
    while parent[root] != root:
        root = parent[root]
    while parent[i] != root:  # path compression
        nxt = parent[i]
        parent[i] = root
        i = nxt
    return root


@numba.njit(cache=True, inline="always")
def _union(parent, a, b):  # pragma: no cover - numba
    ra = _find(parent, a)
    rb = _find(parent, b)
    if ra != rb:
        if ra < rb:
            parent[rb] = ra
        else:
            parent[ra] = rb


def small_holes(mask: np.ndarray, max_area_px: float) -> tuple[np.ndarray, np.ndarray]:
    """The enclosed non-drivable areas of at most `max_area_px` pixels: (labels, their ids)."""
    labels, sizes = label_holes(np.ascontiguousarray(mask, dtype=np.bool_))
    ids = np.flatnonzero((sizes > 0) & (sizes <= max_area_px))
    return labels, ids


def fill_small_holes(mask: np.ndarray, m_per_px: float, max_hole_m2: float = MAX_HOLE_M2) -> int:
    """Make enclosed non-drivable areas up to `max_hole_m2` drivable, in place; returns how
    many there were. Larger enclosed areas (blocks, islands, the inside of the loop) stay."""
    labels, ids = small_holes(mask, max_hole_m2 / (m_per_px * m_per_px))
    if len(ids):
        mask[np.isin(labels, ids)] = True
    return len(ids)


def check_resolution(m_per_px: float) -> None:
    if not (isinstance(m_per_px, (int, float)) and math.isfinite(m_per_px) and m_per_px > 0):
        raise UserError(f"resolution {m_per_px!r} m/px: expected a number > 0")


def make_transform(
    coords_m: np.ndarray, m_per_px: float, margin_m: float, max_pixels: int
) -> GeoTransform:
    """The transform covering `coords_m` plus a margin; refuses rasters over `max_pixels`."""
    check_resolution(m_per_px)
    if margin_m < 0:
        raise UserError(f"margin {margin_m!r} m: expected >= 0")
    x_min = float(coords_m[:, 0].min()) - margin_m
    y_max = float(coords_m[:, 1].max()) + margin_m
    width = int(math.ceil((float(coords_m[:, 0].max()) + margin_m - x_min) / m_per_px))
    height = int(math.ceil((y_max - (float(coords_m[:, 1].min()) - margin_m)) / m_per_px))
    width, height = max(width, 1), max(height, 1)
    if width * height > max_pixels:
        raise UserError(
            f"resolution {m_per_px:g} m/px: the raster would be {width} x {height} = "
            f"{width * height / 1e6:.0f} M pixels, over the cap of {max_pixels / 1e6:.0f} M; "
            "choose a coarser resolution"
        )
    return GeoTransform(x_min, y_max, float(m_per_px), width, height)


def rasterise_parts(
    lanes: Sequence[Lane],
    outlines: Sequence[np.ndarray],
    m_per_px: float,
    margin_m: float = 10.0,
    max_pixels: int = DEFAULT_MAX_PIXELS,
    transform: GeoTransform | None = None,
    max_hole_m2: float = MAX_HOLE_M2,
) -> tuple[np.ndarray, GeoTransform]:
    """Draw lanes + junction outlines into a new mask (transform from their bounds if None),
    then fill the seams: enclosed non-drivable areas up to `max_hole_m2` (0: keep them)."""
    check_resolution(m_per_px)
    polys = polygons_of(lanes, outlines)
    if len(polys) == 0:
        raise UserError("nothing to rasterise: no drivable lanes selected")
    coords, ring_offsets, poly_offsets = _flatten(polys)
    if transform is None:
        transform = make_transform(coords, m_per_px, margin_m, max_pixels)
    mask = np.zeros((transform.height_px, transform.width_px), dtype=np.bool_)
    cols, rows = transform.xy_to_px(coords[:, 0], coords[:, 1])
    fill_polygons(
        mask, np.ascontiguousarray(cols), np.ascontiguousarray(rows), ring_offsets, poly_offsets
    )
    if max_hole_m2 > 0:
        filled = fill_small_holes(mask, transform.m_per_px, max_hole_m2)
        if filled:
            log.info("filled %d enclosed holes of at most %g m2 in the road", filled, max_hole_m2)
    return mask, transform


def rasterise_net(
    net: Path | NetData,
    m_per_px: float,
    edges: Sequence[str] | None = None,
    margin_m: float = 10.0,
    max_pixels: int = DEFAULT_MAX_PIXELS,
    max_hole_m2: float = MAX_HOLE_M2,
) -> tuple[np.ndarray, GeoTransform]:
    """Rasterise a SUMO net: `edges=None` the whole drivable network, else that circuit corridor.

    Returns `(mask, transform)`, `mask[row, col]` True = drivable, row 0 north.
    """
    check_resolution(m_per_px)
    data = net if isinstance(net, NetData) else read_net(Path(net))
    lanes, outlines = drivable_parts(data, edges)
    log.debug(
        "rasterising %d lanes and %d junctions at %g m/px", len(lanes), len(outlines), m_per_px
    )
    return rasterise_parts(lanes, outlines, m_per_px, margin_m, max_pixels, None, max_hole_m2)
