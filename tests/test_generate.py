"""Generated networks (real netgenerate / netconvert), random circuits in scenario files."""

from __future__ import annotations

import json
import textwrap

import pytest

from memphis_sumo.atomic import OWNER_MARKER
from memphis_sumo.errors import UserError
from memphis_sumo.scenario.files import load_scenario
from memphis_sumo.sumo.generate import GenerateConfig, OsmConvertConfig, generate_network
from memphis_sumo.track.netdata import read_net
from memphis_sumo.track.raster import reverse_edges


def test_netgenerate_build_is_cached_and_marked(tmp_path):
    config = GenerateConfig(type="grid", seed=1, grid_number=3, perturb_m=10.0, lanes=2)
    net = generate_network(config, root=tmp_path)
    data = read_net(net)
    assert len(data.road_edges()) >= 16  # 3x3 junctions, both ways (corners merged by -R)
    assert all(len(e.lanes) == 2 for e in data.road_edges())
    marker = json.loads((net.parent / OWNER_MARKER).read_text())
    assert marker == {"tool": "memphis-sumo", "kind": "generated network"}
    mtime = net.stat().st_mtime_ns
    assert generate_network(config, root=tmp_path) == net and net.stat().st_mtime_ns == mtime
    other = generate_network(
        GenerateConfig(type="grid", seed=2, grid_number=3, perturb_m=10.0, lanes=2), root=tmp_path
    )
    assert other.parent != net.parent  # another seed, another net (perturbed differently)
    xs = {round(j.x_m, 2) for j in read_net(other).junctions.values()}
    assert xs != {round(j.x_m, 2) for j in data.junctions.values()}


@pytest.mark.parametrize("kind", ["spider", "random"])
def test_spider_and_random_nets(tmp_path, kind):
    net = read_net(generate_network(GenerateConfig(type=kind, seed=3), root=tmp_path))
    assert len(net.road_edges()) > 10


def test_random_lanes_give_streets_of_mixed_widths(tmp_path):
    config = GenerateConfig(type="grid", seed=3, grid_number=4, lanes=3, random_lanes=True)
    widths = {len(e.lanes) for e in read_net(generate_network(config, root=tmp_path)).road_edges()}
    assert len(widths) >= 2 and widths <= {1, 2, 3}


def test_bidi_probability_makes_some_streets_one_way(tmp_path):
    def one_way_share(**options) -> float:
        net = read_net(
            generate_network(GenerateConfig(type="grid", seed=3, **options), root=tmp_path)
        )
        edges = [e.id for e in net.road_edges()]
        return sum(e not in reverse_edges(net) for e in edges) / len(edges)

    assert one_way_share() == 0.0
    assert 0.1 < one_way_share(bidi_probability=0.5) < 0.9


def test_bad_generate_options_are_one_line_errors(tmp_path):
    with pytest.raises(UserError, match="lanes: expected 1..6"):
        generate_network(GenerateConfig(lanes=0), root=tmp_path)
    with pytest.raises(UserError, match="random_lanes: needs lanes >= 2"):
        generate_network(GenerateConfig(random_lanes=True), root=tmp_path)
    with pytest.raises(UserError, match="bidi_probability: expected 0 < p <= 1"):
        generate_network(GenerateConfig(bidi_probability=0.0), root=tmp_path)
    path = tmp_path / "s.toml"
    path.write_text('[network]\ngenerate = {type = "hexagon"}\n')
    with pytest.raises(UserError, match=r"generate.*type"):
        load_scenario(path)
    path.write_text('[network]\ngenerate = {type = "grid"}\nosm = "x.osm"\n')
    with pytest.raises(UserError, match="unknown key 'osm'"):
        load_scenario(path)


def test_osm_conversion_opens_the_raceway_to_cars(tmp_path):
    from memphis_sumo.sumo.locate import sumo_home

    osm = sumo_home() / "tools" / "game" / "racing" / "spreewaldring.osm"
    net = read_net(generate_network(OsmConvertConfig(osm, ("highway.raceway",)), root=tmp_path))
    assert sum(e.length_m for e in net.road_edges() if e.passenger) > 2000  # the raceway
    with pytest.raises(UserError, match="highway.nope"):
        generate_network(OsmConvertConfig(osm, ("highway.nope",)), root=tmp_path / "x")


def _scenario(tmp_path, track: str, name: str = "s"):
    path = tmp_path / f"{name}.toml"
    path.write_text(
        textwrap.dedent(
            """
            [network]
            generate = {type = "grid", seed = 5, grid_number = 4, lanes = 2}
            [track]
            """
        )
        + textwrap.dedent(track)
    )
    return path


def test_random_circuit_in_a_scenario(tmp_path):
    scenario = load_scenario(
        _scenario(tmp_path, 'circuit = "random"\nrandom_seed = 7\nlength_m = [500, 1500]\n')
    )
    track = scenario.env_config().track
    assert track.circuit == "s-random7-0" and len(track.edges) >= 4
    net = read_net(scenario.net_file())
    assert 500 <= sum(net.edges[e].length_m for e in track.edges) <= 1500
    assert scenario.env_config().track.edges == track.edges  # seeded: the same loop again


def test_a_track_set_expands_random_count_into_distinct_tracks(tmp_path):
    _scenario(tmp_path, 'circuit = "random"\nrandom_count = 3\nlength_m = [400, 2000]\n', "g")
    (tmp_path / "set.toml").write_text('tracks = ["g.toml"]\n')
    tracks = load_scenario(tmp_path / "set.toml").tracks
    assert [t.name for t in tracks] == ["g-0", "g-1", "g-2"]
    loops = {frozenset(t.track_config().edges) for t in tracks}
    assert len(loops) == 3


@pytest.mark.parametrize(
    ("track", "message"),
    [
        ('circuit = "random"\nlength_m = [50000, 90000]\n', "found 0 of 1 distinct loops"),
        ('circuit = "random"\nlength_m = [900, 100]\n', "length_m: expected"),
        ('circuit = "campus_loop"\nrandom_seed = 3\n', "random_seed: only with"),
        ('circuit = "random"\nedges = ["a", "b"]\n', "edges: a random circuit is sampled"),
    ],
)
def test_bad_random_circuits_are_one_line_errors(tmp_path, track, message):
    path = _scenario(tmp_path, track)
    with pytest.raises(UserError, match=message) as err:
        load_scenario(path).env_config()
    assert str(path) in str(err.value) and "\n" not in str(err.value)
