"""Circuits, rasters and track checks on real street nets other than the embedded map.

Nets come from the OSM extract in the eclipse-sumo wheel and from netgenerate
(tests/street_nets.py), built once per session into a tmp dir.
"""

from __future__ import annotations

import numpy as np
import pytest
import street_nets  # tests/street_nets.py (tests/ is on sys.path under pytest)

from memphis_sumo.cli import attach_dash_values, build_parser, main
from memphis_sumo.errors import UserError
from memphis_sumo.track.check import check_track
from memphis_sumo.track.circuit import build_circuit
from memphis_sumo.track.netdata import read_net
from memphis_sumo.track.raster import MAX_HOLE_M2, rasterise_net, small_holes
from memphis_sumo.track.sampling import random_loops

RING = ("172927073#0", "172927499#0")


@pytest.fixture(scope="session")
def nets(tmp_path_factory):
    return tmp_path_factory.mktemp("street_nets")


@pytest.fixture(scope="session")
def ring(nets):
    return read_net(street_nets.spreewaldring_ring(nets))


@pytest.fixture(scope="session")
def two_way(nets):
    return read_net(street_nets.spreewaldring_two_way(nets))


def test_ring_of_two_edges_between_the_same_junctions_is_a_circuit(ring):
    a, b = (ring.edges[e] for e in RING)
    assert (a.from_node, a.to_node) == (b.to_node, b.from_node)  # the case the old test broke
    # SUMO marks no turnaround here: the ring closes straight on
    assert not ring.turnarounds
    assert {c.direction for c in ring.connections if c.from_edge in RING} == {"s"}
    c = build_circuit(ring, "ring", edges=list(RING))
    assert set(c.edges) == set(RING)
    assert abs(c.length_m - (a.length_m + b.length_m)) < 30.0


def _via_points(c, seed: int) -> list[tuple[float, float]]:
    """Six via points around the circuit, each 2.5 m off its centre to a random side (so the
    nearest lane alternates between the two directions)."""
    rng = np.random.default_rng(seed)
    pose = c.pose_at(np.sort(rng.uniform(0.0, c.length_m, 6)))
    side = rng.choice([-1.0, 1.0], 6)[:, None]
    normal = np.stack([-np.sin(pose[:, 2]), np.cos(pose[:, 2])], axis=1)
    return [tuple(p) for p in pose[:, :2] + 2.5 * side * normal]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_via_points_are_visited_once_in_order_choosing_the_direction(two_way, ring, seed):
    forward = build_circuit(two_way, "fwd", edges=list(RING))
    via = _via_points(forward, seed)
    c = build_circuit(two_way, "via", via_xy=via)
    assert set(c.edges) == set(RING) and abs(c.length_m - forward.length_m) < 1.0  # one lap
    back = build_circuit(two_way, "via", via_xy=via[::-1])
    assert set(back.edges) == {"-" + e for e in RING}  # the other direction, one lap
    assert abs(back.length_m - forward.length_m) < 20.0
    # on the one-way ring the reversed order needs laps: a one-line error saying so
    with pytest.raises(UserError, match=r"driving the same streets \d times .*driving order"):
        build_circuit(ring, "via", via_xy=via[::-1])


def test_dead_end_says_only_a_u_turn_leaves_it(nets):
    net = read_net(street_nets.spreewaldring_access_road(nets))
    edges = sorted(e.id for e in net.road_edges())
    # a straight two-way road; SUMO left only a turnaround at each end
    assert len(edges) == 2 and {(a, b) for a, b in net.turnarounds if a in edges} == {
        (edges[0], edges[1]),
        (edges[1], edges[0]),
    }
    with pytest.raises(UserError, match="is a dead end: only a U-turn leaves it"):
        build_circuit(net, "x", edges=edges)
    shape = net.edges[edges[0]].lanes[0].shape_m
    with pytest.raises(UserError, match="cannot pass via point .* only a U-turn leaves it"):
        build_circuit(net, "x", via_xy=[tuple(shape[1]), tuple(shape[-2])])


def test_cli_edges_starting_with_dash_and_circuit_named_after_them(capsys, nets, two_way):
    out = nets / "cli_track"
    edges = ",".join("-" + e for e in RING)
    assert main(["rasterise", "--net", str(two_way.path), "--edges", edges, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "circuit: spreewaldring_2way-edges-" in text and "campus_loop" not in text
    assert "check: no enclosed holes in the road" in text
    # every option taking a value accepts one starting with '-', e.g. a southern bbox
    parser = build_parser()
    argv = ["fetch-osm", "--bbox", "-33.9,151.1,-33.8,151.2", "--out", "x.osm"]
    assert parser.parse_args(attach_dash_values(parser, argv)).bbox is not None
    assert attach_dash_values(parser, ["rasterise", "--force", "--edges", "-1#0"]) == [
        "rasterise",
        "--force",
        "--edges=-1#0",
    ]


@pytest.mark.parametrize("res", [0.5, 0.25])
def test_seam_holes_are_filled_and_blocks_kept(nets, res):
    net = read_net(street_nets.spreewaldring(nets))
    raw, _ = rasterise_net(net, res, max_hole_m2=0.0)
    filled, t = rasterise_net(net, res)
    max_px = MAX_HOLE_M2 / res**2
    before = len(small_holes(raw, max_px)[1])
    assert before >= 5  # seams where lane polygons meet at bends (11-12 seen)
    assert len(small_holes(filled, max_px)[1]) == 0
    changed = filled & ~raw
    assert np.array_equal(filled | raw, filled) and changed.sum() <= before * max_px
    # the big enclosed areas (infield between the track's branches) stay off-road
    assert (~filled).sum() > 0.5 * filled.size
    report = check_track(filled, t)
    assert report.holes == 0 and report.lines() == ["check: no enclosed holes in the road"]


def test_track_check_names_a_narrow_stretch(ring):
    c = build_circuit(ring, "ring", edges=list(RING))
    mask, t = rasterise_net(ring, 0.5, edges=c.edges)
    ok = check_track(mask, t, c, ring.georef)
    assert ok.ok and ok.min_width_m >= 2.4
    x, y, h = c.pose_at(800.0)
    # pinch the road to 1.5 m wide over 4 m around s = 800 m
    rows, cols = np.mgrid[0 : mask.shape[0], 0 : mask.shape[1]]
    px, py = t.px_to_xy(cols + 0.5, rows + 0.5)
    along = (px - x) * np.cos(h) + (py - y) * np.sin(h)
    across = -(px - x) * np.sin(h) + (py - y) * np.cos(h)
    pinched = mask & ~((np.abs(along) < 2.0) & (np.abs(across) > 0.75) & (np.abs(across) < 9.0))
    bad = check_track(pinched, t, c, ring.georef)
    assert not bad.ok and len(bad.narrow) == 1
    stretch = bad.narrow[0]
    assert 790 < stretch.s_from_m <= 800 <= stretch.s_to_m < 810 and stretch.width_m < 2.0
    assert abs(stretch.lat - 52.0) < 0.1 and abs(stretch.lon - 13.7) < 0.1
    assert "warning: corridor narrower than 2.4 m" in bad.lines()[1]
    assert "lat,lon 5" in bad.lines()[1]


def test_random_circuits_are_seeded_distinct_closed_loops(nets):
    net = read_net(street_nets.grid(nets))
    loops = random_loops(net, 6, seed=3, min_length_m=500.0, max_length_m=1500.0)
    assert loops == random_loops(net, 6, seed=3, min_length_m=500.0, max_length_m=1500.0)
    assert loops != random_loops(net, 6, seed=4, min_length_m=500.0, max_length_m=1500.0)
    assert len({frozenset(loop) for loop in loops}) == 6
    links = {(c.from_edge, c.to_edge) for c in net.connections}
    for loop in loops:
        assert len(set(loop)) == len(loop)
        assert 500.0 <= sum(net.edges[e].length_m for e in loop) <= 1500.0
        for a, b in zip(loop, loop[1:] + loop[:1], strict=True):
            assert (a, b) in links and (a, b) not in net.turnarounds
    with pytest.raises(UserError, match="found 0 of 1 distinct loops of 10-20 m"):
        random_loops(net, 1, seed=0, min_length_m=10.0, max_length_m=20.0)


def test_track_check_warns_on_the_a10kw_roundabout():
    """A one-lane (3.2 m) roundabout of the wheel's A10KW net: the corridor around the
    centreline leaves the 1.8 m car less than 0.3 m a side in places, and the check says where."""
    net = read_net(street_nets.a10kw())
    c = build_circuit(net, "roundabout", edges=["4935289", "253109041", "253109045", "253109042"])
    mask, t = rasterise_net(net, 0.5, edges=c.edges)
    report = check_track(mask, t, c, net.georef)
    assert report.holes == 0 and report.narrow and report.min_width_m < 2.4
    for stretch in report.narrow:
        assert 0 <= stretch.s_from_m <= stretch.s_to_m <= c.length_m
        assert abs(stretch.lat - 52.32) < 0.02 and abs(stretch.lon - 13.60) < 0.02
    *narrow, bends = report.lines()[1:]
    assert all(line.startswith("warning: corridor narrower") for line in narrow)
    assert bends.startswith("check: the circuit never doubles back")  # a 38 m wide ring
