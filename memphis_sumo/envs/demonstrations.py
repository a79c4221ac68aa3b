"""Demonstrations: the scripted driver's transitions on a track env, for DQfD-style learning.

`AgentConfig.demo_steps` asks the training loop for this many; they come from
`envs.planner.Planner`, which knows the track (so it is a teacher on the training tracks only,
never a policy at evaluation), driving from random spawns with the env's own controls, rewards
and time limit, each track of a track set an equal share.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from memphis_sumo.errors import UserError


def scripted_transitions(
    env: Any, steps: int, seed: int, progress_bar: bool = False
) -> tuple[np.ndarray, ...]:
    """(obs, actions, rewards, next_obs, terminated, truncated) of `steps` transitions of the
    scripted driver, split evenly over the tracks of `env`; episode k of a track is seeded
    `seed + k`. `terminated` is a crash; a lap that ends the episode counts as truncated."""
    from tqdm.auto import tqdm

    from memphis_sumo.envs.multi_track import track_envs
    from memphis_sumo.envs.planner import Planner

    envs = track_envs(env)
    if not envs:
        raise UserError(
            f"demo_steps: the scripted driver drives track envs only, not "
            f"{type(env.unwrapped).__name__} (set --agent demo_steps=0 for this scenario)"
        )
    parts: list[tuple[np.ndarray, ...]] = []
    with tqdm(total=steps, desc="scripted driver", unit="step", disable=not progress_bar) as bar:
        for k, track_env in enumerate(envs):
            share = steps // len(envs) + (1 if k < steps % len(envs) else 0)
            parts.append(_drive(track_env, Planner.for_env(track_env), share, seed, bar.update))
    return tuple(np.concatenate(column) for column in zip(*parts, strict=True))


def _drive(
    env: Any, driver: Any, steps: int, seed: int, on_episode: Callable[[int], object]
) -> tuple[np.ndarray, ...]:
    """`steps` transitions of `driver` on one track env, episode after episode
    (`on_episode(n)` after each, with its n steps: the progress bar)."""
    size = int(np.prod(env.observation_space.shape))
    obs_out = np.zeros((steps, size), np.float32)
    next_out = np.zeros((steps, size), np.float32)
    actions = np.zeros(steps, np.int64)
    rewards = np.zeros(steps, np.float32)
    terminated = np.zeros(steps, np.float32)
    truncated = np.zeros(steps, np.float32)
    n, episode = 0, 0
    while n < steps:
        begin = n
        obs, info = env.reset(seed=seed + episode)
        driver.reset()
        episode += 1
        done = False
        while not done and n < steps:
            action = driver.act_info(info)
            next_obs, reward, term, trunc, info = env.step(action)
            crashed = bool(term) and bool(info.get("collision", True))
            obs_out[n], next_out[n], actions[n], rewards[n] = obs, next_obs, action, reward
            terminated[n], truncated[n] = crashed, (bool(trunc) or (bool(term) and not crashed))
            n += 1
            done, obs = bool(term or trunc), next_obs
        on_episode(n - begin)
    return obs_out, actions, rewards, next_out, terminated, truncated
