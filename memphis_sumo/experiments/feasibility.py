"""Feasibility: can the env's scripted driver (pure pursuit) lap a scenario's tracks?

A learning result means nothing on a track no driver could lap, so every training and held-out
circuit is checked with `lap_counts` (random spawns, seeded) before it is trusted.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class Feasibility:
    """Laps the scripted driver completed on one track, out of `episodes` random spawns."""

    track: str
    laps: int
    episodes: int
    first_failure: dict[str, float] | None  # where the first failed episode ended (x_m, y_m)


def lap_counts(scenario: Any, episodes: int = 20, seed: int = 1000) -> list[Feasibility]:
    """Pure pursuit from `episodes` random spawns on each track of a scenario or track set."""
    from memphis_sumo.envs.pure_pursuit import PurePursuit
    from memphis_sumo.envs.track_env import MemphisTrackEnv
    from memphis_sumo.scenario.files import TrackSet, load_scenario

    if isinstance(scenario, (str, Path)):
        scenario = load_scenario(Path(scenario))
    scenarios = scenario.tracks if isinstance(scenario, TrackSet) else (scenario,)
    results = []
    for track_scenario in scenarios:
        config = track_scenario.env_config()
        env = MemphisTrackEnv(config=config, random_spawn=True)
        cfg = env.config
        driver = PurePursuit(env.track.circuit, cfg.speed_mps, cfg.yaw_rate_deg_s)
        laps, failure = 0, None
        for episode in range(episodes):
            _, info = env.reset(seed=seed + episode)
            driver.reset()
            while True:
                _, _, term, trunc, info = env.step(driver.act_info(info))
                if term or trunc:
                    break
            if info["lap_completed"] and not info["collision"]:
                laps += 1
            elif failure is None:
                failure = {"x_m": float(info["x_m"]), "y_m": float(info["y_m"])}
        env.close()
        results.append(Feasibility(track_scenario.name, laps, episodes, failure))
    return results
