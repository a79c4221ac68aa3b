"""The defaults make the campus loop drivable: pure pursuit laps it from 20 random spawns."""

from __future__ import annotations

import numpy as np

from memphis_sumo.envs.pure_pursuit import PurePursuit
from memphis_sumo.envs.track_env import MemphisTrackEnv
from memphis_sumo.sim.distance import distance_field
from memphis_sumo.track import ensure_track


def test_pure_pursuit_laps_the_campus_loop_from_20_random_spawns():
    track = ensure_track()
    env = MemphisTrackEnv(track=track, random_spawn=True)  # default speed, yaw rate, step
    cfg = env.config
    driver = PurePursuit(track.circuit, cfg.speed_mps, cfg.yaw_rate_deg_s)
    clearance = distance_field(track.mask)
    lap_steps = track.circuit.length_m / (cfg.speed_mps * cfg.dt_s)
    starts = set()
    for episode in range(20):
        _, info = env.reset(seed=1000 + episode)
        starts.add(round(info["x_m"], 1))
        driver.reset()
        closest_px = np.inf
        while True:
            _, reward, term, trunc, info = env.step(driver.act_info(info))
            x, y, _ = env.pose_px()
            closest_px = min(closest_px, float(clearance[int(y), int(x)]))
            if term or trunc:
                break
        assert info["lap_completed"] and not info["collision"], (episode, info)
        assert term and not trunc and reward == 5.0
        assert abs(info["steps"] - lap_steps) < 0.02 * lap_steps
        # the car's centre never came closer than its half width to the edge of the road
        assert closest_px * track.transform.m_per_px > cfg.car_width_m / 2
    assert len(starts) == 20  # really 20 different spawns
