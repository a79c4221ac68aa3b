"""Read the parts of a SUMO .net.xml the rasteriser and circuits need (lanes, junctions, links).

A direct ElementTree pass rather than sumolib.net.readNet: it is several times faster on big
nets, needs no pyproj, and keeps what we need as plain numpy arrays. Connection directions are
SUMO's own `dir` codes (sumolib's `Connection.getDirection()`), so turnarounds are the ones
netconvert marked, not guessed from junction ids.
"""

from __future__ import annotations

import gzip
import hashlib
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from memphis_sumo.errors import UserError
from memphis_sumo.track.geo import GeoReference

DEFAULT_LANE_WIDTH_M = 3.2  # netconvert's --default.lanewidth; omitted from the file when used
_NOT_ROADS = {"crossing", "walkingarea"}


@dataclass(frozen=True)
class Lane:
    id: str
    edge_id: str
    index: int  # 0 = rightmost
    width_m: float
    shape_m: np.ndarray = field(repr=False)  # (K, 2) x, y
    passenger: bool  # passenger cars may use it


@dataclass(frozen=True)
class Edge:
    id: str
    from_node: str
    to_node: str
    name: str
    function: str  # "" for normal edges, "internal", "crossing", "walkingarea"
    lanes: tuple[Lane, ...]

    @property
    def passenger(self) -> bool:
        return self.function not in _NOT_ROADS and any(lane.passenger for lane in self.lanes)

    @property
    def length_m(self) -> float:
        shape = self.lanes[0].shape_m
        return float(np.hypot(*np.diff(shape, axis=0).T).sum()) if len(shape) > 1 else 0.0


@dataclass(frozen=True)
class Junction:
    id: str
    type: str
    x_m: float
    y_m: float
    shape_m: np.ndarray | None = field(repr=False)  # (K, 2) or None


@dataclass(frozen=True)
class Connection:
    from_edge: str
    to_edge: str
    from_lane: int
    to_lane: int
    via: str  # internal lane id, "" for none
    direction: str = ""  # SUMO's dir: s, l, r, L, R, t (turnaround), T; sumolib LINKDIR_*


@dataclass(frozen=True)
class NetData:
    path: Path
    sha256: str
    georef: GeoReference
    edges: dict[str, Edge]
    junctions: dict[str, Junction]
    connections: tuple[Connection, ...]

    def lane(self, lane_id: str) -> Lane:
        edge_id, _, index = lane_id.rpartition("_")
        return self.edges[edge_id].lanes[int(index)]

    @cached_property
    def turnarounds(self) -> frozenset[tuple[str, str]]:
        """(from_edge, to_edge) pairs joined by a connection SUMO marks as a turnaround."""
        from sumolib.net.connection import Connection as SumoConnection

        turn = SumoConnection.LINKDIR_TURN
        return frozenset((c.from_edge, c.to_edge) for c in self.connections if c.direction == turn)

    def road_edges(self) -> list[Edge]:
        """Normal (non-internal) edges passenger cars may drive on."""
        return [e for e in self.edges.values() if e.function == "" and e.passenger]


def _shape(text: str | None) -> np.ndarray | None:
    if not text:
        return None
    pts = [p.split(",") for p in text.split()]
    return np.array([(float(p[0]), float(p[1])) for p in pts], dtype=np.float64)


def _passenger(allow: str | None, disallow: str | None) -> bool:
    if allow is not None:
        classes = set(allow.split())
        return "passenger" in classes or "all" in classes
    if disallow is not None:
        classes = set(disallow.split())
        return not ("passenger" in classes or "all" in classes)
    return True


def _floats(text: str | None, n: int) -> tuple[float, ...]:
    if not text:
        return (0.0,) * n
    values = tuple(float(v) for v in text.split(","))
    return values if len(values) == n else (0.0,) * n


def read_net(path: Path) -> NetData:
    """Parse a SUMO net (plain or gzipped, as SUMO reads both); a missing file or one that is
    not a SUMO net is a UserError naming it."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: net file not found")
    data = path.read_bytes()
    if data[:2] == b"\x1f\x8b":  # gzip's magic bytes: SUMO's scenarios ship .net.xml.gz
        try:
            data = gzip.decompress(data)
        except (OSError, EOFError) as exc:
            raise UserError(f"{path}: not a SUMO net (a broken gzip file: {exc})") from None
    try:
        root = ET.fromstring(data)
    except ET.ParseError as exc:
        raise UserError(f"{path}: not a SUMO net (XML error: {exc})") from None
    if root.tag != "net":
        raise UserError(f"{path}: not a SUMO net (root element <{root.tag}>, expected <net>)")

    loc = root.find("location")
    georef = GeoReference(
        net_offset_m=_floats(loc.get("netOffset") if loc is not None else None, 2),  # type: ignore[arg-type]
        proj_parameter=(loc.get("projParameter", "!") if loc is not None else "!"),
        conv_boundary_m=_floats(loc.get("convBoundary") if loc is not None else None, 4),  # type: ignore[arg-type]
        orig_boundary=_floats(loc.get("origBoundary") if loc is not None else None, 4),  # type: ignore[arg-type]
    )
    edges: dict[str, Edge] = {}
    for el in root.iter("edge"):
        edge_id = el.get("id", "")
        lanes = []
        for lane_el in el.iter("lane"):
            shape = _shape(lane_el.get("shape"))
            if shape is None or len(shape) < 2:
                continue
            lanes.append(
                Lane(
                    id=lane_el.get("id", ""),
                    edge_id=edge_id,
                    index=int(lane_el.get("index", len(lanes))),
                    width_m=float(lane_el.get("width", DEFAULT_LANE_WIDTH_M)),
                    shape_m=shape,
                    passenger=_passenger(lane_el.get("allow"), lane_el.get("disallow")),
                )
            )
        if not lanes:
            continue
        lanes.sort(key=lambda lane: lane.index)
        edges[edge_id] = Edge(
            id=edge_id,
            from_node=el.get("from", ""),
            to_node=el.get("to", ""),
            name=el.get("name", ""),
            function=el.get("function", ""),
            lanes=tuple(lanes),
        )
    junctions = {
        el.get("id", ""): Junction(
            id=el.get("id", ""),
            type=el.get("type", ""),
            x_m=float(el.get("x", 0.0)),
            y_m=float(el.get("y", 0.0)),
            shape_m=_shape(el.get("shape")),
        )
        for el in root.iter("junction")
    }
    connections = tuple(
        Connection(
            from_edge=el.get("from", ""),
            to_edge=el.get("to", ""),
            from_lane=int(el.get("fromLane", 0)),
            to_lane=int(el.get("toLane", 0)),
            via=el.get("via", ""),
            direction=el.get("dir", ""),
        )
        for el in root.iter("connection")
    )
    if not edges:
        raise UserError(f"{path}: not a SUMO net (no edges with lane shapes)")
    return NetData(
        path=path,
        sha256=hashlib.sha256(data).hexdigest(),
        georef=georef,
        edges=edges,
        junctions=junctions,
        connections=connections,
    )
