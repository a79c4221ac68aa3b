"""GIF of one episode (e.g. a lap) from the env's `rgb_array` frames; rendering only reads state."""

from __future__ import annotations

import io
from pathlib import Path

import gymnasium as gym
import numpy as np

from memphis_sumo.agents.evaluate import EpisodeResult, Policy, run_episode
from memphis_sumo.atomic import atomic_write_bytes


def record_gif(
    policy: Policy,
    env: gym.Env,
    path: Path,
    seed: int,
    frame_every: int = 8,
    fps: int = 20,
) -> EpisodeResult:
    """Run one greedy episode on an `rgb_array` env and write every `frame_every`-th frame
    (plus the last) as a looping GIF; returns the episode's result."""
    import imageio.v3 as iio

    frames: list[np.ndarray] = []
    last_step = -1

    def keep(env: gym.Env, step: int) -> None:
        nonlocal last_step
        last_step = step
        if step % frame_every == 0:
            frames.append(np.asarray(env.render(), dtype=np.uint8))

    result = run_episode(policy, env, seed, record_trajectory=True, on_step=keep)
    if last_step % frame_every != 0:  # always end on the final frame
        frames.append(np.asarray(env.render(), dtype=np.uint8))
    buffer = io.BytesIO()
    iio.imwrite(buffer, np.stack(frames), extension=".gif", duration=1000 / fps, loop=0)
    atomic_write_bytes(Path(path), buffer.getvalue())
    return result
