"""Circuits on the embedded map: routing, closure, centreline inside the mask, progress, spawns."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from memphis_sumo import paths
from memphis_sumo.config import load_toml
from memphis_sumo.errors import UserError
from memphis_sumo.sim.progress import progress_batch, progress_kernel
from memphis_sumo.sumo.locate import binary
from memphis_sumo.track.circuit import Circuit, build_circuit
from memphis_sumo.track.netdata import read_net
from memphis_sumo.track.raster import rasterise_net

CAR_HALF_WIDTH_M = 0.9


def table_via(name: str) -> list[list[float]]:
    tables = load_toml(paths.STREET_TABLE)["circuit"]
    return next(t["via"] for t in tables if t["name"] == name)


@pytest.fixture(scope="module")
def uofm(uofm_network):
    return read_net(uofm_network.net_file)


@pytest.fixture(scope="module")
def campus(uofm) -> Circuit:
    return build_circuit(uofm, "campus_loop", via_lonlat=table_via("campus_loop"))


@pytest.mark.parametrize("name", ["campus_loop", "university_district_loop"])
def test_table_circuits_are_closed_routes(uofm, name):
    c = build_circuit(uofm, name, via_lonlat=table_via(name))
    assert np.array_equal(c.centreline_m[0], c.centreline_m[-1])
    assert c.s_m[0] == 0 and np.all(np.diff(c.s_m) > 0) and c.length_m == c.s_m[-1]
    # consecutive edges are connected, including the closing leg back to the start
    for a, b in zip(c.edges, c.edges[1:] + c.edges[:1], strict=True):
        assert uofm.edges[a].to_node == uofm.edges[b].from_node, (a, b)
    # it passes every via point (within half a road)
    via = np.array(table_via(name))
    x, y = uofm.georef.from_lonlat(via[:, 1], via[:, 0])
    _, lateral = c.project(x, y)
    assert np.abs(lateral).max() < 15.0
    # the loop is as long as the sum of its edges, give or take the junction crossings
    edge_sum = sum(uofm.edges[e].length_m for e in c.edges)
    assert abs(c.length_m - edge_sum) < 40.0 * len(c.edges)


def test_campus_loop_streets_and_length(uofm, campus):
    names = {uofm.edges[e].name for e in campus.edges}
    assert names == {"Central Avenue", "Zach Curlin Street", "Walker Avenue", "Patterson Street"}
    assert 2500 < campus.length_m < 3400
    # clockwise (east on Central first): the signed area of the loop is negative
    x, y = campus.centreline_m.T
    assert np.sum(x[:-1] * y[1:] - x[1:] * y[:-1]) < 0
    # the start is at the first via point's corner
    via = table_via("campus_loop")[0]
    sx, sy = uofm.georef.from_lonlat(via[1], via[0])
    assert np.hypot(campus.centreline_m[0, 0] - sx, campus.centreline_m[0, 1] - sy) < 30


@pytest.mark.parametrize(
    "name, res",
    [
        ("campus_loop", 0.25),
        ("campus_loop", 0.5),
        ("campus_loop", 1.0),
        ("university_district_loop", 0.5),
    ],
)
def test_centreline_inside_mask_with_car_margin(uofm, name, res):
    campus = build_circuit(uofm, name, via_lonlat=table_via(name))
    mask, t = rasterise_net(uofm, res, edges=campus.edges)
    s = np.arange(0.0, campus.length_m, 0.25)
    pose = campus.pose_at(s)
    clearance = CAR_HALF_WIDTH_M + 0.6 + res  # car half width, margin, one pixel
    for angle in np.linspace(0, 2 * np.pi, 16, endpoint=False):
        x = pose[:, 0] + clearance * np.cos(angle)
        y = pose[:, 1] + clearance * np.sin(angle)
        col, row = t.xy_to_px(x, y)
        assert mask[row.astype(int), col.astype(int)].all(), angle
    # and it is a closed corridor: the off-road border is all around
    assert not mask[0].any() and not mask[-1].any()
    assert not mask[:, 0].any() and not mask[:, -1].any()


def test_point_at_is_pose_at_bit_for_bit(campus):
    """The scalar path (the lane follower's, every step) gives pose_at's numbers exactly:
    vertices, segment interiors, the closing point, negative and wrapped arc lengths."""
    rng = np.random.default_rng(3)
    s = np.concatenate([
        campus.s_m, campus.s_m + 1e-9, rng.uniform(-2 * campus.length_m, 3 * campus.length_m, 500),
    ])  # fmt: skip
    expected = campus.pose_at(s)[:, :2]
    got = np.array([campus.point_at(float(v)) for v in s])
    assert np.array_equal(got, expected)


def test_edge_list_is_completed(uofm, campus):
    sparse = [campus.edges[0], campus.edges[2]]
    c = build_circuit(uofm, "from_edges", edges=sparse)
    assert set(c.edges) == set(campus.edges)
    assert abs(c.length_m - campus.length_m) < 1e-6


def test_sumo_xy_via_points(uofm, campus):
    pts = campus.pose_at(np.array([0.1, 0.3, 0.6, 0.85]) * campus.length_m)[:, :2]
    c = build_circuit(uofm, "xy", via_xy=[tuple(p) for p in pts])
    assert set(c.edges) == set(campus.edges)


@settings(max_examples=200, deadline=None)
@given(
    frac=st.floats(0.0, 1.0, exclude_max=True),
    lateral=st.floats(-6.0, 6.0),
    hint_shift=st.integers(-2, 2),
)
def test_progress_kernel_matches_brute_force(campus, frac, lateral, hint_shift):
    x, y, h = campus.pose_at(frac * campus.length_m)
    x, y = x - lateral * np.sin(h), y + lateral * np.cos(h)
    s_ref, lat_ref = campus.project(x, y)
    cx, cy = campus.centreline_m[:, 0].copy(), campus.centreline_m[:, 1].copy()
    s_full, i_full = progress_kernel(cx, cy, campus.s_m, x, y, -1, 3)
    assert abs(s_full - s_ref) < 1e-6 or abs(abs(s_full - s_ref) - campus.length_m) < 1e-6
    n_seg = len(cx) - 1
    s_win, i_win = progress_kernel(cx, cy, campus.s_m, x, y, (i_full + hint_shift) % n_seg, 3)
    gap = abs(s_win - s_full)
    assert min(gap, campus.length_m - gap) < 1e-7  # metres; ties at a vertex round apart
    # the returned segment is a nearest one (ties at shared vertices may pick either)
    lo, hi = campus.s_m[i_win], campus.s_m[i_win + 1]
    assert lo - 1e-9 <= s_win <= hi + 1e-9 or (s_win < 1e-9 and hi > campus.length_m - 1e-9)
    # a lateral offset moves the point, not its progress (away from corners)
    assert abs(abs(lat_ref) - abs(lateral)) < 1e-6 or abs(lateral) > 1.0


def test_progress_batch_and_pixels(campus):
    rng = np.random.default_rng(1)
    pose = campus.spawn_poses(64, rng, random=True)
    cx, cy = campus.centreline_m[:, 0].copy(), campus.centreline_m[:, 1].copy()
    out_s, out_i = np.empty(64), np.empty(64, dtype=np.int64)
    progress_batch(cx, cy, campus.s_m, pose[:, 0], pose[:, 1], np.full(64, -1), 3, out_s, out_i)
    s_ref, _ = campus.project(pose[:, 0], pose[:, 1])
    assert np.allclose(out_s, s_ref, atol=1e-6)
    # units are the caller's: in pixels the kernel gives s in pixels
    res = 0.5
    s_px, _ = progress_kernel(
        cx / res, cy / res, campus.s_m / res, pose[0, 0] / res, pose[0, 1] / res, -1, 3
    )
    assert abs(s_px * res - s_ref[0]) < 1e-6


def test_spawn_poses(campus):
    fixed = campus.spawn_poses(5, None, random=False)
    assert fixed.shape == (5, 3) and np.all(fixed == fixed[0])
    assert np.allclose(fixed[0, :2], campus.centreline_m[0])
    d = campus.centreline_m[1] - campus.centreline_m[0]
    assert np.isclose(fixed[0, 2], np.arctan2(d[1], d[0]))
    a = campus.spawn_poses(100, np.random.default_rng(7), random=True)
    b = campus.spawn_poses(100, np.random.default_rng(7), random=True)
    assert np.array_equal(a, b) and len(np.unique(a[:, 0])) == 100
    s, lat = campus.project(a[:, 0], a[:, 1])
    assert np.abs(lat).max() < 1e-6
    # the heading points along the direction of travel: a step ahead increases s
    ahead_s, _ = campus.project(a[:, 0] + np.cos(a[:, 2]), a[:, 1] + np.sin(a[:, 2]))
    ds = np.mod(ahead_s - s, campus.length_m)
    assert np.allclose(ds, 1.0, atol=0.3)


def test_round_trip_dict(campus):
    c = Circuit.from_dict(campus.to_dict())
    assert c.edges == campus.edges and np.allclose(c.centreline_m, campus.centreline_m, atol=1e-4)


def test_via_point_off_the_network(uofm):
    via = [[35.2, -89.9], *table_via("campus_loop")[1:]]
    with pytest.raises(UserError, match=r"via point lat,lon 35\.20000,-89\.90000: off the network"):
        build_circuit(uofm, "bad", via_lonlat=via)


def test_circuit_that_cannot_be_closed(tmp_path):
    """A one-way street has no way back: the loop cannot be closed."""
    (tmp_path / "n.nod.xml").write_text(
        '<nodes><node id="a" x="0" y="0"/><node id="b" x="200" y="0"/>'
        '<node id="c" x="400" y="0"/></nodes>'
    )
    (tmp_path / "n.edg.xml").write_text(
        '<edges><edge id="ab" from="a" to="b" numLanes="1"/>'
        '<edge id="bc" from="b" to="c" numLanes="1"/></edges>'
    )
    subprocess.run(
        [str(binary("netconvert")), "-n", "n.nod.xml", "-e", "n.edg.xml", "-o", "n.net.xml"],
        cwd=tmp_path,
        check=True,
        capture_output=True,
    )
    net = read_net(tmp_path / "n.net.xml")
    with pytest.raises(
        UserError,
        match=r"cannot pass via point x,y 300\.0,0\.0: edge 'bc' is a dead end: no connection",
    ):
        build_circuit(net, "oneway", via_xy=[(100.0, 0.0), (300.0, 0.0)])
    with pytest.raises(UserError, match="cannot be closed: no route from edge 'bc' to edge 'ab'"):
        build_circuit(net, "oneway", edges=["ab", "bc"])
    with pytest.raises(UserError, match="edge 'zz'"):
        build_circuit(net, "oneway", edges=["ab", "zz"])


def test_progress_kernel_searches_only_its_window(campus):
    """With a hint the kernel looks at 2 * window + 1 segments only (O(window) per step)."""
    cx, cy = campus.centreline_m[:, 0].copy(), campus.centreline_m[:, 1].copy()
    n_seg = len(cx) - 1
    assert n_seg > 8
    x, y, _ = campus.pose_at(campus.s_m[1] * 0.5)  # on segment 0
    _, i_far = progress_kernel(cx, cy, campus.s_m, x, y, n_seg // 2, 1)
    assert abs(i_far - n_seg // 2) <= 1
    _, i_near = progress_kernel(cx, cy, campus.s_m, x, y, n_seg - 1, 1)  # wraps around
    assert i_near == 0
