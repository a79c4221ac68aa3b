"""Stable-Baselines3's DQN trains on MemphisTrack-v0 unchanged (the env follows the gym API)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import memphis_sumo  # noqa: F401  (registers the env)

sb3 = pytest.importorskip("stable_baselines3")
from stable_baselines3.common.logger import Logger  # noqa: E402


def test_sb3_dqn_trains_a_few_hundred_steps():
    env = gym.make("MemphisTrack-v0", random_spawn=True)
    model = sb3.DQN(
        "MlpPolicy",
        env,
        buffer_size=3000,
        learning_starts=100,
        batch_size=32,
        train_freq=1,
        policy_kwargs={"net_arch": [64, 64]},
        seed=0,
        device="cpu",
    )
    # SB3's default logger makes a folder in the temp directory per model: log nowhere
    model.set_logger(Logger(folder=None, output_formats=[]))
    model.learn(total_timesteps=400)
    assert model.num_timesteps == 400
    assert model._n_updates > 0  # gradient steps happened
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(int(np.asarray(action)))
    env.close()
