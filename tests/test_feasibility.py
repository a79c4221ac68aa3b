"""Feasibility: the scripted driver laps every circuit from 20 random spawns with "rate" steering.

A learning result means nothing on a track no driver could lap. Circuits: the campus loop, the
spreewaldring raceway (curvy, from the wheel's OSM), a random loop of a netgenerate grid and
the ring of a netgenerate spider web. Also the "rate" steering itself, step by step.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import street_nets  # tests/street_nets.py

from memphis_sumo.envs.actions import LEFT, RIGHT, STRAIGHT
from memphis_sumo.envs.pure_pursuit import PurePursuit, drive_episodes
from memphis_sumo.envs.track_env import MemphisTrackEnv
from memphis_sumo.track import RasteriseConfig, ensure_track
from memphis_sumo.track.netdata import read_net
from memphis_sumo.track.sampling import random_loops


@pytest.fixture(scope="module")
def nets(tmp_path_factory):
    return tmp_path_factory.mktemp("feasibility_nets")


def _track(nets, name: str):
    if name == "campus_loop":
        return ensure_track()
    if name == "spreewaldring":
        net, edges = street_nets.spreewaldring(nets), ("172927073#0", "172927073#3", "172927499#0")
    elif name == "grid_loop":
        net = street_nets.grid(nets)
        edges = random_loops(read_net(net), 1, seed=1, min_length_m=600, max_length_m=2000)[0]
    else:
        net, edges = street_nets.spider(nets), ("B1B2", "B4B5")
    config = RasteriseConfig(net=net, circuit=name, edges=tuple(edges), out=nets / name)
    return ensure_track(config)


@pytest.mark.parametrize("name", ["campus_loop", "spreewaldring", "grid_loop", "spider_ring"])
def test_pure_pursuit_laps_every_circuit_from_20_random_spawns(nets, name):
    track = _track(nets, name)
    env = MemphisTrackEnv(track=track, random_spawn=True, steering="rate", max_steps=4000)
    infos = drive_episodes(env, PurePursuit.for_env(env), 20, seed=1000)
    laps = [i["lap_completed"] and not i["collision"] for i in infos]
    assert sum(laps) == 20, [(round(i["progress"], 2), i["collision_type"]) for i in infos]
    assert len({round(i["x_m"], 1) for i in infos}) > 1  # they ended at different places


def test_rate_steering_changes_the_yaw_rate_one_level_a_step():
    track = ensure_track()
    env = MemphisTrackEnv(track=track, steering="rate", steer_levels=3)
    env.reset(seed=0, options={"pose_m": (*track.circuit.centreline_m[0], 0.0)})
    full = math.radians(env.config.yaw_rate_deg_s * env.config.dt_s)  # the paper's 18 deg
    turns = []
    for a in (LEFT, LEFT, LEFT, LEFT, STRAIGHT, RIGHT, RIGHT, RIGHT, STRAIGHT):
        before = env.pose_px()[2]
        env.step(a)
        turns.append((env.pose_px()[2] - before) / full)
    assert np.allclose(turns, [1 / 3, 2 / 3, 1, 1, 1, 2 / 3, 1 / 3, 0, 0])
    # a new episode starts straight again; the paper's steering turns the full 18 deg at once
    env.reset(seed=0, options={"pose_m": (*track.circuit.centreline_m[0], 0.0)})
    env.step(STRAIGHT)
    assert env.pose_px()[2] == 0.0
    paper = MemphisTrackEnv(track=track)
    paper.reset(seed=0, options={"pose_m": (*track.circuit.centreline_m[0], 0.0)})
    paper.step(LEFT)
    assert math.isclose(paper.pose_px()[2], full)
