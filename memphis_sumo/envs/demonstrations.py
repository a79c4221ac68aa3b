"""Demonstrations: the scripted driver's transitions on a track env, for DQfD-style learning.

`AgentConfig.demo_steps` asks the training loop for this many; they come from
`envs.planner.Planner`, which knows the track (so it is a teacher on the training tracks only,
never a policy at evaluation), driving from random spawns with the env's own controls, rewards
and time limit, each track of a track set an equal share. With `noise` > 0 the driver is
knocked off its line now and then (DART, Laskey et al. 2017): a burst of held LEFT or RIGHT
steps replaces its own actions, is driven but not stored, and the stored steps after it show
the driver bringing the car back, states its clean laps never visit.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from memphis_sumo.envs.actions import LEFT, RIGHT
from memphis_sumo.errors import UserError

NOISE_BURST_STEPS = 2  # a knock holds LEFT or RIGHT for 1..this many steps (0.4 s at dt 0.2)


def scripted_transitions(
    env: Any, steps: int, seed: int, progress_bar: bool = False, noise: float = 0.0
) -> tuple[np.ndarray, ...]:
    """(obs, actions, rewards, next_obs, terminated, truncated) of `steps` transitions of the
    scripted driver, split evenly over the tracks of `env`; episode k of a track is seeded
    `seed + k`. `terminated` is a crash; a lap that ends the episode counts as truncated.
    `noise`: the chance per step that a knock (a burst of random steering, not stored) begins."""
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
            driver = Planner.for_env(track_env)
            parts.append(_drive(track_env, driver, share, seed, bar.update, noise))
    return tuple(np.concatenate(column) for column in zip(*parts, strict=True))


def _drive(
    env: Any,
    driver: Any,
    steps: int,
    seed: int,
    on_episode: Callable[[int], object],
    noise: float = 0.0,
) -> tuple[np.ndarray, ...]:
    """`steps` transitions of `driver` on one track env, episode after episode
    (`on_episode(n)` after each, with its n steps: the progress bar); with `noise`, knocks."""
    size = int(np.prod(env.observation_space.shape))
    obs_out = np.zeros((steps, size), np.float32)
    next_out = np.zeros((steps, size), np.float32)
    actions = np.zeros(steps, np.int64)
    rewards = np.zeros(steps, np.float32)
    terminated = np.zeros(steps, np.float32)
    truncated = np.zeros(steps, np.float32)
    rng = np.random.default_rng(seed)
    n, episode = 0, 0
    while n < steps:
        begin = n
        obs, info = env.reset(seed=seed + episode)
        driver.reset()
        episode += 1
        done, knock, knock_action = False, 0, LEFT
        while not done and n < steps:
            if not knock and noise > 0 and rng.random() < noise:
                knock = int(rng.integers(1, NOISE_BURST_STEPS + 1))
                knock_action = (LEFT, RIGHT)[int(rng.integers(2))]
            if knock:  # driven, not stored: the driver's next steps are the recovery
                knock -= 1
                obs, _, term, trunc, info = env.step(knock_action)
                driver.resync()
                done = bool(term or trunc)
                continue
            action = driver.act_info(info)
            next_obs, reward, term, trunc, info = env.step(action)
            crashed = bool(term) and bool(info.get("collision", True))
            obs_out[n], next_out[n], actions[n], rewards[n] = obs, next_obs, action, reward
            terminated[n], truncated[n] = crashed, (bool(trunc) or (bool(term) and not crashed))
            n += 1
            done, obs = bool(term or trunc), next_obs
        on_episode(n - begin)
    return obs_out, actions, rewards, next_out, terminated, truncated
