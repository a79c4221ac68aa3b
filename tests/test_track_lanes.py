"""`[track] mode = "lanes"`: the ego's own side of the road on the embedded net and on a
left-hand net."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest

from memphis_sumo.sumo.locate import binary
from memphis_sumo.track import RasteriseConfig, load_track_dir, rasterise
from memphis_sumo.track.netdata import read_net
from memphis_sumo.track.raster import reverse_edges


def _lane_points(lane, keep: float = 0.6) -> np.ndarray:
    """Points along the middle `keep` of a lane's centre (away from the junctions)."""
    shape = lane.shape_m
    seg = np.hypot(*np.diff(shape, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.linspace((1 - keep) / 2, (1 + keep) / 2, 25) * s[-1]
    return np.stack([np.interp(t, s, shape[:, 0]), np.interp(t, s, shape[:, 1])], axis=1)


def _drivable(track, points: np.ndarray) -> np.ndarray:
    cols, rows = track.transform.xy_to_px(points[:, 0], points[:, 1])
    return track.mask[rows.astype(int), cols.astype(int)]


def _check_own_side(net_file, track_dir):
    track = load_track_dir(track_dir)
    net = read_net(net_file)
    edges = track.circuit.edges
    reverse = reverse_edges(net)
    checked = 0
    for e in edges:
        for lane in net.edges[e].lanes:
            assert _drivable(track, _lane_points(lane)).all(), f"own lane {lane.id} not drivable"
        rev = reverse.get(e)
        if rev is None or rev in edges:
            continue
        for lane in net.edges[rev].lanes:
            assert not _drivable(track, _lane_points(lane)).any(), f"opposite {lane.id} drivable"
            checked += 1
    assert checked >= 1  # the circuit has two-way streets
    # the centreline runs on the drivable area (spawns and progress use it)
    c = track.circuit.centreline_m
    t = np.linspace(0, 1, 9)[:, None]
    dense = np.concatenate([a + t * (b - a) for a, b in zip(c[:-1], c[1:], strict=True)])
    assert _drivable(track, dense).mean() > 0.999
    return track, net


def test_lanes_mode_excludes_the_opposite_direction(uofm_network, tmp_path):
    config = RasteriseConfig(net=uofm_network.net_file, mode="lanes", out=tmp_path / "lanes")
    track, net = _check_own_side(uofm_network.net_file, rasterise(config))
    assert track.mode == "lanes"
    corridor = load_track_dir(rasterise(RasteriseConfig(net=uofm_network.net_file)))
    # the paper's both-directions corridor stays the default and is much wider
    assert corridor.mode == "circuit" and corridor.mask.sum() > 1.5 * track.mask.sum()


@pytest.fixture(scope="module")
def lefthand_net(tmp_path_factory):
    """A 3 x 3 grid of two-way, two-lane streets built for left-hand traffic."""
    out = tmp_path_factory.mktemp("lefthand") / "grid.net.xml"
    subprocess.run(
        [str(binary("netgenerate")), "--grid", "--grid.number", "3", "--grid.length", "100",
         "--default.lanenumber", "2", "--lefthand", "--no-turnarounds", "true",
         "-o", str(out)],
        check=True, capture_output=True,
    )  # fmt: skip
    return out


def test_lanes_mode_on_a_lefthand_net(lefthand_net, tmp_path):
    config = RasteriseConfig(
        net=lefthand_net,
        circuit="square",
        edges=("A0B0", "B0B1", "B1A1", "A1A0"),
        mode="lanes",
        m_per_px=0.25,
        out=tmp_path / "t",
    )
    track, net = _check_own_side(lefthand_net, rasterise(config))
    # driving A0 -> B0 (east) on a left-hand net is on the north side of the street: the
    # centreline runs north of the street's centre, between the two eastbound lanes
    lanes = net.edges["A0B0"].lanes
    own_y = np.mean([lane.shape_m[:, 1].mean() for lane in lanes])
    street_y = np.mean([lane.shape_m[:, 1].mean() for lane in net.edges["B0A0"].lanes])
    assert own_y > street_y
    # the centreline is a driving lane: lane 0, the outer one, along the middle of the edge
    # (not the line between the two lanes, where a car would straddle them)
    for point in _lane_points(lanes[0], keep=0.4):
        _, lateral = track.circuit.project(*point)
        assert abs(lateral) < 0.2
