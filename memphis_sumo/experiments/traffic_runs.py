"""Episodes of a policy in SUMO traffic: run them (through the one episode runner) and
summarise them. `memphis-sumo traffic` and the demo use it; report/traffic_report.py formats
the summary.

A summary holds `episodes`, `mean_reward`, `mean_progress`, `lap_completion_rate`,
`collisions_road`, `collisions_vehicle` (and per km), `red_light_violations`,
`mean_speed_mps`, `mean_lap_time_s`, `min_ttc_s`, `mean_vehicles_nearby`,
`max_vehicles_running`, per-episode rows and, when run, the SUMO driver's laps
(`sumo_driver`, `lap_time_vs_sumo_driver`).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from memphis_sumo.agents.evaluate import Policy, run_episode
from memphis_sumo.experiments.recording import FrameRecorder
from memphis_sumo.report.video import write_video


@dataclass
class TrafficEpisode:
    """What one episode in traffic did."""

    seed: int
    reward: float
    steps: int
    lap_completed: bool
    progress: float
    distance_m: float
    collision: str | None  # 'road', 'vehicle' or None
    collision_vehicle: str | None  # SUMO id of the vehicle hit
    collision_oncoming: bool  # the vehicle hit was heading the other way (> 90 deg apart)
    mean_vehicles_nearby: float
    mean_vehicles_running: float
    max_vehicles_running: int
    teleported: int
    sumo_error: str | None
    red_light_violations: int = 0
    mean_speed_mps: float = 0.0
    lap_time_s: float | None = None  # simulated time to the completed lap
    min_ttc_s: float | None = None  # minimum time to collision with a vehicle ahead (route mode)


class TrafficFigures:
    """An `on_step` hook: the traffic figures of each step, and the episode's last info."""

    def __init__(self) -> None:
        self.nearby: list[int] = []
        self.running: list[int] = []
        self.speeds: list[float] = []
        self.min_ttc = math.inf
        self.info: dict[str, Any] = {}

    def __call__(self, env: gym.Env, step: int, info: dict[str, Any]) -> None:
        self.info = info
        if step > 0:
            self.nearby.append(int(info.get("vehicles_nearby", 0)))
            self.running.append(int(info.get("sumo_running", 0)))
            self.speeds.append(float(info.get("speed_mps", 0.0)))
            self.min_ttc = min(self.min_ttc, float(info.get("ttc_s", math.inf)))


def run_traffic_episodes(
    policy: Policy,
    env: gym.Env,
    episodes: int,
    seed: int = 0,
    *,
    video: Path | None = None,
    frame_every: int = 3,
    max_frames: int = 400,
    progress_bar: bool = True,
) -> tuple[list[TrafficEpisode], float]:
    """Run `episodes` greedy episodes (episode k reset with `seed + k`); frames of the first
    one go to `video` when given (the env must render rgb_array). Returns the episodes and
    the env steps per second."""
    from tqdm import tqdm

    recorder = FrameRecorder(frame_every, max_frames) if video is not None else None
    results: list[TrafficEpisode] = []
    total_steps = 0
    started = time.perf_counter()
    bar = tqdm(total=episodes, desc="traffic", unit="ep", disable=not progress_bar)
    try:
        for k in range(episodes):
            figures = TrafficFigures()
            record = recorder is not None and k == 0

            def hook(env: gym.Env, step: int, info: dict[str, Any], record=record, figures=figures):
                figures(env, step, info)
                if record:
                    recorder(env, step, info)

            episode = run_episode(policy, env, seed + k, on_step=hook)
            if record:
                recorder.finish(env)
            info = figures.info
            total_steps += episode.steps
            results.append(
                TrafficEpisode(
                    seed=seed + k,
                    reward=episode.reward,
                    steps=episode.steps,
                    lap_completed=episode.lap_completed,
                    progress=episode.progress,
                    distance_m=episode.distance_m,
                    collision=info.get("collision_type"),
                    collision_vehicle=info.get("collision_vehicle"),
                    collision_oncoming=bool(info.get("collision_oncoming")),
                    mean_vehicles_nearby=float(np.mean(figures.nearby)) if figures.nearby else 0.0,
                    mean_vehicles_running=(
                        float(np.mean(figures.running)) if figures.running else 0.0
                    ),
                    max_vehicles_running=max(figures.running, default=0),
                    teleported=int(info.get("sumo_teleported", 0)),
                    sumo_error=info.get("sumo_error_message"),
                    red_light_violations=int(info.get("red_light_violations", 0)),
                    mean_speed_mps=float(np.mean(figures.speeds)) if figures.speeds else 0.0,
                    lap_time_s=(
                        episode.steps * env.unwrapped.config.dt_s if episode.lap_completed else None
                    ),
                    min_ttc_s=figures.min_ttc if math.isfinite(figures.min_ttc) else None,
                )
            )
            bar.update()
            bar.set_postfix(reward=f"{episode.reward:.0f}", progress=f"{episode.progress:.2f}")
    finally:
        bar.close()
    elapsed = time.perf_counter() - started
    if recorder is not None and recorder.frames:
        write_video(recorder.frames, Path(video))
    return results, total_steps / max(elapsed, 1e-9)


def summarise_traffic(
    results: list[TrafficEpisode], sumo_driver: list[Any] | None = None, **meta: Any
) -> dict[str, Any]:
    """The summary JSON: means over episodes, collision counts and rates per km, red-light
    violations, speed, lap time (against SUMO's driver's, `experiments.sumo_driver`, when
    given), minimum time to collision, traffic figures, per episode."""
    n = len(results)
    km = sum(r.distance_m for r in results) / 1000.0
    laps = [r.lap_time_s for r in results if r.lap_time_s is not None]
    ttcs = [r.min_ttc_s for r in results if r.min_ttc_s is not None]
    rewards = np.array([r.reward for r in results], dtype=np.float64)
    summary: dict[str, Any] = {
        **meta,
        "episodes": n,
        "mean_reward": float(rewards.mean()) if n else math.nan,
        "std_reward": float(rewards.std()) if n else math.nan,
        "mean_progress": float(np.mean([r.progress for r in results])) if n else math.nan,
        "lap_completion_rate": float(np.mean([r.lap_completed for r in results])) if n else 0.0,
        "collisions_road": sum(r.collision == "road" for r in results),
        "collisions_vehicle": sum(r.collision == "vehicle" for r in results),
        "collisions_vehicle_oncoming": sum(r.collision_oncoming for r in results),
        "mean_vehicles_nearby": (
            float(np.mean([r.mean_vehicles_nearby for r in results])) if n else 0.0
        ),
        "mean_vehicles_running": (
            float(np.mean([r.mean_vehicles_running for r in results])) if n else 0.0
        ),
        "max_vehicles_running": max((r.max_vehicles_running for r in results), default=0),
        "sumo_errors": sum(r.sumo_error is not None for r in results),
        "distance_km": km,
        "collisions_vehicle_per_km": (
            sum(r.collision == "vehicle" for r in results) / km if km > 0 else math.nan
        ),
        "collisions_road_per_km": (
            sum(r.collision == "road" for r in results) / km if km > 0 else math.nan
        ),
        "red_light_violations": sum(r.red_light_violations for r in results),
        "mean_speed_mps": float(np.mean([r.mean_speed_mps for r in results])) if n else 0.0,
        "mean_lap_time_s": float(np.mean(laps)) if laps else None,
        "min_ttc_s": min(ttcs) if ttcs else None,
        "per_episode": [asdict(r) for r in results],
    }
    if sumo_driver:
        driver_laps = [d.lap_time_s for d in sumo_driver if d.lap_time_s is not None]
        driver_lap = float(np.mean(driver_laps)) if driver_laps else None
        summary["sumo_driver"] = {
            "laps": len(sumo_driver),
            "lap_completion_rate": float(np.mean([d.lap_completed for d in sumo_driver])),
            "mean_lap_time_s": driver_lap,
            "mean_speed_mps": float(np.mean([d.mean_speed_mps for d in sumo_driver])),
            "collisions": sum(d.collisions for d in sumo_driver),
            "per_lap": [asdict(d) for d in sumo_driver],
        }
        lap = summary["mean_lap_time_s"]
        summary["lap_time_vs_sumo_driver"] = lap / driver_lap if lap and driver_lap else None
    return summary


def evaluate_in_traffic(
    policy: Policy,
    env: gym.Env,
    episodes: int,
    seed: int,
    /,
    *,
    sumo_driver: bool = True,
    video: Path | None = None,
    progress_bar: bool = True,
    **meta: Any,
) -> dict[str, Any]:
    """`run_traffic_episodes`, then (with `sumo_driver`) one lap of SUMO's own driver per
    episode seed in the same traffic, summarised together: what `memphis-sumo traffic` and
    `memphis-sumo evaluate --scenario` (a scenario with traffic) report; `meta` (scenario,
    policy, backend, ...) goes into the summary as given."""
    from memphis_sumo.experiments.sumo_driver import run_sumo_driver

    results, steps_per_s = run_traffic_episodes(
        policy, env, episodes, seed, video=video, progress_bar=progress_bar
    )
    driver = None
    if sumo_driver:
        driver = [run_sumo_driver(env.unwrapped, seed + k) for k in range(episodes)]
    return summarise_traffic(results, driver, seed=seed, env_steps_per_s=steps_per_s, **meta)
