"""Greedy evaluation: run a policy for some episodes and summarise laps, progress and crashes.

An episode ends on a crash, on the env's time limit, or as soon as `info["lap_completed"]`
turns true (a finished lap is the goal, so evaluation stops there whatever the env's own
end-on-lap setting). Episode k is reset with seed `seed + k`: random spawns, reproducible.

`evaluate_policy` runs the episodes one after another in a single env; `evaluate_batched` runs
them side by side in the batched track env (one forward pass for all cars per step), with the
same spawns and the same per-episode results (tests check it), at a fraction of the cost;
`evaluate_track_set_batched` does the same for a track set, one batch per track.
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


StepHook = Callable[[gym.Env, int, dict[str, Any]], None]


def run_episode(
    policy: Policy,
    env: gym.Env,
    seed: int,
    record_trajectory: bool = False,
    on_step: StepHook | None = None,
) -> EpisodeResult:
    """One greedy episode, the one episode runner of the package. `on_step(env, step, info)`
    is called after the reset (step 0) and after every step: frames of an rgb_array env, the
    traffic figures of each step, ... A policy with a `reset()` method (a rule that counts
    its own state) has it called before the episode."""
    if hasattr(policy, "reset"):
        policy.reset()
    obs, info = env.reset(seed=seed)
    reward_sum, steps = 0.0, 0
    lap = crashed = False
    trajectory: list[tuple[float, float]] = []

    def observe(info: dict[str, Any]) -> None:
        if record_trajectory and "x_m" in info:
            trajectory.append((float(info["x_m"]), float(info["y_m"])))
        if on_step is not None:
            on_step(env, steps, info)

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


def evaluate_batched(
    policy: Policy, envs: gym.vector.VectorEnv, episodes: int, seed: int = 10_000
) -> list[EpisodeResult]:
    """`evaluate_policy`'s episodes, `envs.num_envs` at a time, in a `MemphisTrackVectorEnv`.

    Car i of a round starts where the single env would spawn for seed `seed + k`
    (`seeded_spawn_poses_m`); a car whose episode has ended keeps being stepped (the vector
    env resets it) but its results are frozen, and the round lasts until every car is done.
    """
    return evaluate_seeds_batched(policy, envs, [seed + k for k in range(episodes)])


def evaluate_seeds_batched(
    policy: Policy, envs: gym.vector.VectorEnv, all_seeds: list[int]
) -> list[EpisodeResult]:
    """`evaluate_batched` for any list of reset seeds."""
    n = envs.num_envs
    results: list[EpisodeResult] = []
    for first in range(0, len(all_seeds), n):
        seeds = all_seeds[first : first + n]
        poses = seeded_spawn_poses_m(envs, seeds + [seeds[-1]] * (n - len(seeds)))
        obs, info = envs.reset(options={"poses_m": poses})
        reward = np.zeros(n)
        steps = np.zeros(n, dtype=np.int64)
        lap = np.zeros(n, dtype=bool)
        crashed = np.zeros(n, dtype=bool)
        progress = np.zeros(n)
        distance = np.zeros(n)
        active = np.arange(n) < len(seeds)
        while active.any():
            obs, rewards, terminated, truncated, info = envs.step(policy.act(obs))
            reward[active] += rewards[active]
            steps[active] += 1
            lap[active] |= np.asarray(info["lap_completed"], dtype=bool)[active]
            ended = active & terminated
            crashed[ended] = np.asarray(info["collision"], dtype=bool)[ended]
            done = active & (terminated | truncated | lap)
            progress[done] = np.asarray(info["progress"], dtype=np.float64)[done]
            distance[done] = np.asarray(info["distance_m"], dtype=np.float64)[done]
            active &= ~done
        for i, s in enumerate(seeds):
            results.append(
                EpisodeResult(
                    seed=s,
                    reward=float(reward[i]),
                    steps=int(steps[i]),
                    lap_completed=bool(lap[i]),
                    crashed=bool(crashed[i]),
                    progress=float(progress[i]),
                    distance_m=float(distance[i]),
                )
            )
    return results


def evaluate_track_set_batched(
    policy: Policy,
    env: Any,
    episodes: int,
    seed: int,
    twin: Callable[[int, int], gym.vector.VectorEnv],
) -> list[EpisodeResult]:
    """`evaluate_policy`'s episodes on a `MultiTrackEnv`, batched per track.

    Episode k's track and spawn are those of `env.reset(seed=seed + k)` (`draw_track`); the
    episodes of each track run side by side in `twin(track, cars)`, a vector env of that track.
    """
    by_track: dict[int, list[tuple[int, int]]] = {}
    for k in range(episodes):
        track, track_seed = env.draw_track(seed + k)
        by_track.setdefault(track, []).append((k, track_seed))
    results: list[EpisodeResult | None] = [None] * episodes
    for track, items in sorted(by_track.items()):
        vec = twin(track, len(items))
        runs = evaluate_seeds_batched(policy, vec, [track_seed for _, track_seed in items])
        for (k, _), run in zip(items, runs, strict=True):
            results[k] = EpisodeResult(**{**asdict(run), "seed": seed + k})
    return [r for r in results if r is not None]


def vector_env_like(env: gym.Env, num_envs: int) -> gym.vector.VectorEnv | None:
    """A `MemphisTrackVectorEnv` of `num_envs` cars with `env`'s config and track, or None when
    `env` is not the plain track env (a traffic env's cars share one traffic: no twin)."""
    from memphis_sumo.envs.track_env import MemphisTrackEnv
    from memphis_sumo.envs.vector_env import MemphisTrackVectorEnv

    base = env.unwrapped
    if type(base) is not MemphisTrackEnv or num_envs < 1:
        return None
    return MemphisTrackVectorEnv(num_envs, config=base.config, track=base.track)


def seeded_spawn_poses_m(envs: gym.vector.VectorEnv, seeds: list[int]) -> np.ndarray:
    """(len(seeds), 3) poses: where `MemphisTrackEnv.reset(seed=s)` spawns, for each s.

    That reset reseeds the env's `np_random` with s, empties its spawn pool and takes the
    pool's first pose.
    """
    from gymnasium.utils import seeding

    from memphis_sumo.envs.track_env import SPAWN_BATCH
    from memphis_sumo.sim.world import SpawnPool

    base = envs.unwrapped
    random_spawn = bool(base.config.random_spawn)
    poses = []
    for s in seeds:
        rng, _ = seeding.np_random(s)
        poses.append(SpawnPool(base.world, SPAWN_BATCH).take(1, rng, random_spawn)[0])
    return np.asarray(poses, dtype=np.float64)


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
