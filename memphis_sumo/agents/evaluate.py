"""Greedy evaluation: run a policy for some episodes and summarise laps, progress and crashes.

An episode ends on a crash, on the env's time limit, or as soon as `info["lap_completed"]`
turns true (a finished lap is the goal, so evaluation stops there whatever the env's own
end-on-lap setting). Episode k is reset with seed `seed + k`: random spawns, reproducible.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

import gymnasium as gym
import numpy as np


class Policy(Protocol):
    """Anything that maps a batch of observations `(N, obs_size)` to actions `(N,)`."""

    obs_size: int

    def act(self, obs: np.ndarray) -> np.ndarray: ...


@dataclass
class EpisodeResult:
    """What one evaluation episode did."""

    seed: int
    reward: float
    steps: int
    lap_completed: bool
    crashed: bool
    progress: float  # fraction of the circuit driven (0..1+)
    distance_m: float
    trajectory_m: list[tuple[float, float]] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        data = asdict(self)
        data.pop("trajectory_m")
        return data


def run_episode(
    policy: Policy,
    env: gym.Env,
    seed: int,
    record_trajectory: bool = False,
    on_step: Callable[[gym.Env, int], None] | None = None,
) -> EpisodeResult:
    """One greedy episode; `on_step(env, step)` is called after the reset (step 0) and after
    every step (e.g. to render frames of an rgb_array env)."""
    obs, info = env.reset(seed=seed)
    reward_sum, steps = 0.0, 0
    lap = crashed = False
    trajectory: list[tuple[float, float]] = []

    def observe(info: dict[str, Any]) -> None:
        if record_trajectory and "x_m" in info:
            trajectory.append((float(info["x_m"]), float(info["y_m"])))
        if on_step is not None:
            on_step(env, steps)

    observe(info)
    while True:
        action = int(policy.act(np.asarray(obs)[None])[0])
        obs, reward, terminated, truncated, info = env.step(action)
        reward_sum += float(reward)
        steps += 1
        observe(info)
        lap = lap or bool(info.get("lap_completed", False))
        if terminated:
            crashed = bool(info.get("collision", True))
        if terminated or truncated or lap:
            break
    return EpisodeResult(
        seed=seed,
        reward=reward_sum,
        steps=steps,
        lap_completed=lap,
        crashed=crashed,
        progress=float(info.get("progress", 0.0)),
        distance_m=float(info.get("distance_m", 0.0)),
        trajectory_m=trajectory,
    )


def evaluate_policy(
    policy: Policy,
    env: gym.Env,
    episodes: int,
    seed: int = 10_000,
    progress_bar: bool = False,
) -> list[EpisodeResult]:
    """`episodes` greedy episodes, episode k reset with seed `seed + k`."""
    from tqdm.auto import tqdm

    results = []
    for k in tqdm(range(episodes), desc="evaluate", unit="ep", disable=not progress_bar):
        results.append(run_episode(policy, env, seed + k))
    return results


def summarise(results: list[EpisodeResult]) -> dict[str, Any]:
    """The evaluation JSON: means over episodes, crashes per km driven, per-episode list."""
    rewards = np.array([r.reward for r in results], dtype=np.float64)
    distance_km = sum(r.distance_m for r in results) / 1000.0
    crashes = sum(r.crashed for r in results)
    return {
        "episodes": len(results),
        "mean_reward": float(rewards.mean()) if len(results) else math.nan,
        "std_reward": float(rewards.std()) if len(results) else math.nan,
        "lap_completion_rate": float(np.mean([r.lap_completed for r in results]))
        if results
        else math.nan,
        "mean_progress": float(np.mean([r.progress for r in results])) if results else math.nan,
        "mean_steps": float(np.mean([r.steps for r in results])) if results else math.nan,
        "crashes": int(crashes),
        "distance_km": float(distance_km),
        "crashes_per_km": float(crashes / distance_km) if distance_km > 0 else math.nan,
        "per_episode": [r.to_json() for r in results],
    }


def score(summary: dict[str, Any]) -> float:
    """Model-selection score for `best.pt`: lap rate first, then progress (capped at 1 lap)."""
    capped = np.mean([min(e["progress"], 1.0) for e in summary["per_episode"]])
    return float(summary["lap_completion_rate"] + 0.1 * capped)
