"""Feasibility: can the env's scripted driver lap a scenario's tracks?

A learning result means nothing on a track no driver could lap, so every training and held-out
circuit is checked with `lap_counts` (random spawns, seeded) before it is trusted. The driver is
`envs.planner.Planner` (pure pursuit, with a look-ahead in the env's own kernel that steers
around the crashes pure pursuit would have), its episode loop `envs.pure_pursuit`'s; this module
only walks a scenario's tracks.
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
    failures: tuple[tuple[float, float, float], ...]  # (progress, x_m, y_m) where failures ended
    mean_progress: float = 0.0
    crashes_per_km: float = 0.0


LAPS_OF_TIME = 3.0  # an episode gets this many laps' worth of steps to complete one lap


def lap_counts(scenario: Any, episodes: int = 20, seed: int = 1000) -> list[Feasibility]:
    """The scripted driver from `episodes` random spawns on each track of a scenario or track set."""
    from memphis_sumo.envs.planner import Planner
    from memphis_sumo.envs.pure_pursuit import drive_episodes
    from memphis_sumo.envs.track_env import MemphisTrackEnv, cached_track
    from memphis_sumo.scenario.files import TrackSet, load_scenario

    if isinstance(scenario, (str, Path)):
        scenario = load_scenario(Path(scenario))
    scenarios = scenario.tracks if isinstance(scenario, TrackSet) else (scenario,)
    results = []
    for track_scenario in scenarios:
        config = track_scenario.env_config()
        lap_steps = cached_track(config).circuit.length_m / (config.speed_mps * config.dt_s)
        # a lap takes lap_steps; three laps' time ends an episode that circles without progress
        max_steps = int(LAPS_OF_TIME * lap_steps) + 100
        env = MemphisTrackEnv(config=config, random_spawn=True, max_steps=max_steps)
        infos = drive_episodes(env, Planner.for_env(env), episodes, seed)
        env.close()
        ok = [bool(i["lap_completed"]) and not bool(i["collision"]) for i in infos]
        failures = tuple(
            (round(float(i["progress"]), 3), round(float(i["x_m"]), 1), round(float(i["y_m"]), 1))
            for i, good in zip(infos, ok, strict=True)
            if not good
        )
        km = sum(float(i["distance_m"]) for i in infos) / 1000.0
        crashes = sum(bool(i["collision"]) for i in infos)
        progress = sum(float(i["progress"]) for i in infos) / episodes
        results.append(
            Feasibility(
                track_scenario.name,
                sum(ok),
                episodes,
                failures,
                progress,
                crashes / km if km > 0 else float("nan"),
            )  # fmt: skip
        )
    return results
