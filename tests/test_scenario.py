"""Scenario files: the bundled ones, bad input, and a scenario on a SUMO net of its own."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from memphis_sumo import paths
from memphis_sumo.envs.actions import STRAIGHT
from memphis_sumo.envs.track_env import MemphisTrackEnv
from memphis_sumo.envs.traffic_config import TrafficConfig
from memphis_sumo.envs.traffic_env import MemphisTrafficEnv
from memphis_sumo.errors import UserError
from memphis_sumo.scenario import ExternalNetwork, load_scenario, make_env
from memphis_sumo.sumo import locate

BUNDLED = ("campus_loop", "light_traffic", "rush_hour")


@pytest.mark.parametrize("name", BUNDLED)
def test_bundled_scenarios_load_and_share_their_net_with_the_track(name):
    s = load_scenario(paths.SCENARIOS_DIR / f"{name}.toml")
    assert s.name == name and s.description
    # the track is rasterised from the very net SUMO runs: pixels and metres line up
    assert Path(s.track.net) == s.net_file()
    assert s.track.circuit == "campus_loop"
    assert s.env.dt_s > 0 and s.env.track is None
    if name == "campus_loop":
        assert not s.has_traffic
    else:
        assert s.has_traffic and s.traffic.backend == "libsumo" and s.traffic.warmup_s > 0


def test_rush_hour_has_much_more_traffic_than_light():
    light = load_scenario(paths.SCENARIOS_DIR / "light_traffic.toml")
    rush = load_scenario(paths.SCENARIOS_DIR / "rush_hour.toml")
    assert rush.network.vehicles_per_hour >= 3 * light.network.vehicles_per_hour
    assert Path(rush.network.out) != Path(light.network.out)  # no rebuild ping-pong


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('nmae = "typo"\n', r"bad\.toml: unknown key 'nmae'"),
        ("[traffic]\nwarmup = 10.0\n", r"bad\.toml: \[traffic\]: unknown key 'warmup'"),
        ('[traffic]\nwarmup_s = "long"\n', r"\[traffic\]\.warmup_s: expected a number"),
        ('[traffic]\nbackend = "sumo"\n', r"\[traffic\]\.backend: expected one of"),
        ("[env]\nnum_sensors = 7.5\n", r"\[env\]\.num_sensors: expected an integer"),
        ("[network]\nvehicles_per_hour = -5.0\n", r"\[network\]"),
        ('[network]\nnet_file = "missing.net.xml"\n', r"net_file: SUMO net .*missing\.net\.xml not found"),
        ('[network]\nosm = "nowhere.osm"\n', r"\[network\]\.osm: OSM file .*nowhere\.osm not found"),
        ('[track]\nnet = "x.net.xml"\n', r"\[track\]\.net: the track is rasterised from \[network\]"),
        ("[track]\nm_per_px = 0.0\n", r"\[track\]: m_per_px"),
        ("name = 3\n", r"name: expected a string"),
        ("[traffic\n", r"not valid TOML"),
    ],
)  # fmt: skip
def test_bad_scenario_files_are_user_errors_naming_file_and_field(tmp_path, text, message):
    with pytest.raises(UserError, match=message):
        load_scenario(write(tmp_path, text))


def test_missing_scenario_file(tmp_path):
    with pytest.raises(UserError, match="file not found"):
        load_scenario(tmp_path / "nope.toml")


def test_traffic_config_validation():
    with pytest.raises(ValueError, match="gui"):
        TrafficConfig(gui=True).validate()
    with pytest.raises(ValueError, match="duration_s"):
        TrafficConfig(warmup_s=100.0, duration_s=50.0).validate()
    TrafficConfig(gui=True, backend="traci").validate()


def test_campus_loop_makes_the_plain_track_env():
    env = make_env(load_scenario(paths.SCENARIOS_DIR / "campus_loop.toml"))
    try:
        assert type(env) is MemphisTrackEnv
        obs, info = env.reset(seed=0)
        assert obs.shape == (7,) and info["progress"] >= 0
    finally:
        env.close()


@pytest.fixture(scope="module")
def grid_scenario(tmp_path_factory) -> Path:
    """A scenario on a SUMO net that is not the embedded map: a generated 3x3 grid, a flow
    around one block, and a circuit given as an edge list."""
    d = tmp_path_factory.mktemp("ext")
    subprocess.run(
        [
            str(locate.binary("netgenerate")), "--grid", "--grid.number", "3",
            "--grid.length", "120", "--default.lanenumber", "1", "--no-turnarounds", "true",
            "-o", str(d / "grid.net.xml"),
        ],
        check=True, capture_output=True,
        env={**os.environ, "SUMO_HOME": str(locate.sumo_home())},
    )  # fmt: skip
    (d / "grid.rou.xml").write_text(
        '<routes><flow id="f" begin="0" end="900" period="3" from="A0A1" to="B1B0"/></routes>\n'
    )
    (d / "grid.toml").write_text(
        'name = "grid_block"\n'
        'description = "one block of a generated grid"\n'
        "[network]\n"
        'net_file = "grid.net.xml"\n'
        'routes_file = "grid.rou.xml"\n'
        "end_s = 900.0\n"
        "[track]\n"
        'circuit = "block"\n'
        'edges = ["A0A1", "A1B1", "B1B0", "B0A0"]\n'
        'mode = "network"\n'
        "[env]\n"
        "max_steps = 50\n"
        "[traffic]\n"
        "warmup_s = 30.0\n"
    )
    return d / "grid.toml"


def test_scenario_on_any_sumo_net(grid_scenario):
    s = load_scenario(grid_scenario)
    assert isinstance(s.network, ExternalNetwork)
    assert s.network.net_file == grid_scenario.parent / "grid.net.xml"
    env = make_env(s)
    try:
        assert isinstance(env, MemphisTrafficEnv)
        obs, info = env.reset(seed=0)
        assert info["sumo_running"] > 0
        obs, reward, terminated, truncated, info = env.step(STRAIGHT)
        assert not info["sumo_error"]
        assert env.traffic.duration_s == 900.0
    finally:
        env.close()


def test_traffic_without_routes_is_refused(tmp_path, grid_scenario):
    text = grid_scenario.read_text().replace('routes_file = "grid.rou.xml"\n', "")
    path = grid_scenario.parent / "noroutes.toml"
    path.write_text(text)
    with pytest.raises(UserError, match="routes_file"):
        load_scenario(path)
