"""Rasteriser: exact pixel-centre polygon fill, lanes covered, a real OSM-derived SUMO net."""

from __future__ import annotations

import gzip

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from memphis_sumo.errors import UserError
from memphis_sumo.sumo.locate import sumo_home
from memphis_sumo.track.geo import GeoTransform
from memphis_sumo.track.netdata import read_net
from memphis_sumo.track.raster import _flatten, fill_polygons, polygons_of, rasterise_net


@pytest.fixture(scope="module")
def a10kw():
    """An OSM-derived net shipped in the eclipse-sumo wheel (motorway junction near Berlin)."""
    path = sumo_home() / "tools" / "game" / "A10KW" / "osm.net.xml"
    assert path.is_file()
    return read_net(path)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@settings(max_examples=60, deadline=None)
@given(
    pts=st.lists(
        st.tuples(st.floats(-3, 43, allow_nan=False), st.floats(-3, 33, allow_nan=False)),
        min_size=3,
        max_size=9,
    ),
    hole=st.booleans(),
)
def test_fill_matches_shapely_at_pixel_centres(pts, hole):
    poly = shapely.Polygon(pts)
    if hole:
        poly = poly.buffer(3.0).difference(shapely.Point(pts[0]).buffer(2.0))
    poly = shapely.make_valid(poly)
    parts = shapely.get_parts(np.array([poly]))
    parts = parts[shapely.get_type_id(parts) == 3]  # polygons only
    if len(parts) == 0 or shapely.area(parts).sum() < 1e-6:
        return
    mask = np.zeros((30, 40), dtype=bool)
    coords, rings, polys = _flatten(parts)
    # metres == pixels here: identity transform with y flipped (row = 30 - y)
    t = GeoTransform(0.0, 30.0, 1.0, 40, 30)
    cols, rows = t.xy_to_px(coords[:, 0], coords[:, 1])
    fill_polygons(mask, cols, rows, rings, polys)
    cc, rr = np.meshgrid(np.arange(40) + 0.5, np.arange(30) + 0.5)
    x, y = t.px_to_xy(cc, rr)
    union = shapely.union_all(parts)
    inside = shapely.contains_xy(union, x, y)
    on_edge = shapely.distance(shapely.boundary(union), shapely.points(x, y)) < 1e-6
    assert np.array_equal(mask[~on_edge], inside[~on_edge])


def test_network_mode_on_shipped_osm_net(a10kw):
    mask, t = rasterise_net(a10kw, 1.0, margin_m=5.0)
    assert mask.dtype == bool and mask.shape == (t.height_px, t.width_px)
    # the raster spans the passenger lanes plus the margin, and their half-widths at most
    pts = np.concatenate(
        [la.shape_m for e in a10kw.edges.values() for la in e.lanes if la.passenger]
    )
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    assert lo[0] - 5.0 - 4.0 < t.x_min_m <= lo[0] - 5.0
    assert hi[1] + 5.0 <= t.y_max_m < hi[1] + 5.0 + 4.0
    assert hi[0] + 5.0 <= t.x_max_m < hi[0] + 5.0 + 5.0
    assert lo[1] - 5.0 - 5.0 < t.y_min_m <= lo[1] - 5.0
    assert 0.005 < mask.mean() < 0.3
    # every passenger lane covers the pixels along its centre line...
    lanes = [lane for e in a10kw.edges.values() for lane in e.lanes if lane.passenger]
    assert len(lanes) > 500
    for lane in lanes:
        line = shapely.LineString(lane.shape_m)
        pts = shapely.line_interpolate_point(line, np.linspace(0, line.length, 20))
        col, row = t.xy_to_px(shapely.get_x(pts), shapely.get_y(pts))
        assert mask[row.astype(int), col.astype(int)].all(), lane.id
    # ...and pixels far from every drivable lane and junction are off-road
    geoms = [shapely.LineString(lane.shape_m) for lane in lanes] + [
        shapely.make_valid(shapely.Polygon(j.shape_m))
        for j in a10kw.junctions.values()
        if j.shape_m is not None and len(j.shape_m) >= 3
    ]
    tree = shapely.STRtree(geoms)
    rng = np.random.default_rng(0)
    c, r = rng.uniform(0, t.width_px, 3000), rng.uniform(0, t.height_px, 3000)
    x, y = t.px_to_xy(np.floor(c) + 0.5, np.floor(r) + 0.5)
    _, dist = tree.query_nearest(shapely.points(x, y), return_distance=True, all_matches=False)
    far = dist > 3.0 + 0.5 * max(lane.width_m for lane in lanes)
    assert far.sum() > 1000
    assert not mask[r[far].astype(int), c[far].astype(int)].any()


def test_lane_mask_covers_lane_width(a10kw):
    """A single lane drawn alone: pixels within its half-width are set, beyond it are not."""
    from memphis_sumo.track.raster import rasterise_parts

    lanes = [lane for e in a10kw.road_edges() for lane in e.lanes]
    lane = max(
        (la for la in lanes if shapely.LineString(la.shape_m).length < 150),
        key=lambda la: len(la.shape_m),
    )
    assert len(lane.shape_m) >= 4  # a curved lane
    mask, t = rasterise_parts([lane], [], 0.25, margin_m=4.0)
    line = shapely.LineString(lane.shape_m)
    cc, rr = np.meshgrid(np.arange(t.width_px) + 0.5, np.arange(t.height_px) + 0.5)
    x, y = t.px_to_xy(cc, rr)
    d = shapely.distance(line, shapely.points(x, y))
    half = lane.width_m / 2
    assert mask[d < half - 0.05].all()
    assert not mask[d > half + 0.1].any()


def test_circuit_mode_is_a_subset_of_the_network(a10kw):
    from memphis_sumo.track.raster import drivable_parts, rasterise_parts

    full, t = rasterise_net(a10kw, 1.0)
    edge_ids = [e.id for e in a10kw.road_edges()][:5]
    lanes, outlines = drivable_parts(a10kw, edge_ids)
    mask, _ = rasterise_parts(lanes, outlines, 1.0, transform=t)
    assert mask.any() and not (mask & ~full).any()
    assert mask.sum() < full.sum() / 2
    # the chosen edges and their reverse edges are there, nothing else
    assert {la.edge_id for la in lanes if not la.edge_id.startswith(":")} >= set(edge_ids)


@pytest.mark.parametrize("res", [0.0, -1.0, float("nan")])
def test_bad_resolution(a10kw, res):
    with pytest.raises(UserError, match="resolution"):
        rasterise_net(a10kw, res)


def test_memory_cap_refused_before_allocating(a10kw):
    import tracemalloc

    tracemalloc.start()
    with pytest.raises(UserError, match=r"resolution 0\.001 m/px.*cap of 400 M"):
        rasterise_net(a10kw, 0.001)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 200e6  # the ~7 G pixel mask was never allocated


def test_not_a_net(tmp_path):
    bad = tmp_path / "x.net.xml"
    bad.write_text("<routes/>")
    with pytest.raises(UserError, match="not a SUMO net"):
        read_net(bad)
    with pytest.raises(UserError, match="not found"):
        read_net(tmp_path / "missing.net.xml")
    broken = tmp_path / "broken.net.xml.gz"
    broken.write_bytes(gzip.compress(b"<net/>")[:-6])  # cut short
    with pytest.raises(UserError, match="broken.net.xml.gz: not a SUMO net"):
        read_net(broken)


def test_a_gzipped_net_reads_as_the_plain_one(a10kw, tmp_path):
    """SUMO reads .net.xml.gz as is (its own scenarios ship them, e.g. tools/game/fkk_in)."""
    plain = sumo_home() / "tools" / "game" / "A10KW" / "osm.net.xml"
    packed = tmp_path / "osm.net.xml.gz"
    packed.write_bytes(gzip.compress(plain.read_bytes()))
    net = read_net(packed)
    assert net.edges.keys() == a10kw.edges.keys()
    assert len(net.edges) > 100


def test_a_junction_outline_that_crosses_itself_is_made_valid_for_the_union():
    """Real OSM junction outlines can cross themselves (tools/game/DRT: GEOS's union then failed
    with "side location conflict"): the bow tie becomes its two triangles."""
    bow_tie = np.array([[0, 0], [10, 10], [10, 0], [0, 10]], dtype=float)
    street = np.array([[5, -2], [15, -2], [15, 12], [5, 12]], dtype=float)
    parts = polygons_of([], [bow_tie, street])
    assert all(p.is_valid for p in parts) and set(shapely.get_type_id(parts)) == {
        shapely.GeometryType.POLYGON
    }
    road = shapely.union_all(parts)
    assert road.area == pytest.approx(140.0 + 25.0)  # the street plus the triangle outside it
