"""Learning from the scripted driver (AgentConfig.demo_steps, DQfD's margin loss and its own
memory): the loss, the minibatch mix, the collected transitions and a run that uses them."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from memphis_sumo.agents.algorithms import make_config, margin_loss
from memphis_sumo.agents.learner import Learner
from memphis_sumo.envs.demonstrations import scripted_transitions
from memphis_sumo.errors import UserError

CAMPUS_STREET_CAR = Path(__file__).parent.parent / "scenarios/tracks/campus_loop_street_car.toml"


def test_margin_loss_is_zero_once_the_demonstrated_action_leads_by_the_margin():
    q = torch.tensor([[10.0, 4.0, 6.0], [1.0, 3.0, 2.0], [0.0, 0.0, 9.0]])
    actions = torch.tensor([0, 0, 2])
    expert = torch.tensor([1.0, 1.0, 0.0])  # the last row is the agent's own: no margin term
    # row 0: 10 leads by 4 > 3: max(10, 4 + 3, 6 + 3) - 10 = 0
    # row 1: max(1, 3 + 3, 2 + 3) - 1 = 5
    assert margin_loss(q, actions, expert, 3.0).item() == pytest.approx(5.0 / 3)
    assert margin_loss(q, actions, expert, 0.0).item() == pytest.approx(2.0 / 3)
    assert margin_loss(q, actions, torch.zeros(3), 3.0).item() == 0.0


def _transitions(n: int, obs_size: int, fill: float) -> tuple[np.ndarray, ...]:
    obs = np.full((n, obs_size), fill, np.float32)
    return obs, np.zeros(n, np.int64), np.ones(n, np.float32), obs, np.zeros(n), np.zeros(n)


def test_a_share_of_every_minibatch_is_demonstrations_that_the_agent_never_overwrites():
    config = make_config(
        "modified-dqn", "tuned", demo_steps=50, demo_share=0.25, buffer_capacity=100,
        learning_starts=1,
    )  # fmt: skip
    learner = Learner(config, obs_size=3, n_actions=3, seed=0)
    learner.add_demonstrations(*_transitions(50, 3, fill=1.0))
    for _ in range(5):  # 500 of the agent's own transitions through a memory of 100
        learner.store(*_transitions(100, 3, fill=0.0))
    batch = learner._sample()
    demo_rows = batch.obs[:, 0] == 1.0
    assert batch.expert is not None and int(batch.expert.sum()) == 32  # 0.25 of 128
    assert torch.equal(demo_rows, batch.expert.bool())
    before = learner.q_net.flat.clone()
    learner.learn(4)
    assert not torch.equal(before, learner.q_net.flat)
    # resume: the demonstrations come back with the rest of the training state
    again = Learner(config, obs_size=3, n_actions=3, seed=0)
    again.load_state_dict(learner.policy_net.state_dict(), learner.state_dict())
    assert again.demos is not None and len(again.demos) == 50


def test_demonstrations_need_replay_and_a_track_env():
    assert Learner(make_config("vanilla-nn", "paper", demo_steps=10), 3, 3, 0).demos is None
    with pytest.raises(ValueError, match="demo_share"):
        make_config("dqn", "tuned", demo_steps=10, demo_share=1.0)
    with pytest.raises(ValueError, match="no demonstration memory"):
        Learner(make_config("dqn", "tuned", traffic=True), 3, 3, 0).add_demonstrations(
            *_transitions(1, 3, 0)
        )
    with pytest.raises(UserError, match="track envs only"):
        scripted_transitions(gym.make("CartPole-v1"), 10, seed=0)


def test_the_scripted_driver_laps_the_campus_loop_in_its_demonstrations():
    from memphis_sumo.scenario import env_factories

    make_env, _ = env_factories(CAMPUS_STREET_CAR, random_spawn=True)
    env = make_env()
    obs, actions, rewards, next_obs, terminated, truncated = scripted_transitions(env, 600, seed=3)
    assert obs.shape == next_obs.shape == (600, env.observation_space.shape[0])
    assert terminated.sum() == 0  # the driver does not crash
    assert rewards.mean() > 4.0  # ~5 per step driven on (3.125 per metre, 1.6 m a step)
    assert set(np.unique(actions)) <= {0, 1, 2} and (actions != 2).any()  # it steers
    # consecutive transitions chain: each next observation is the following observation
    assert np.array_equal(next_obs[:-1][truncated[:-1] == 0], obs[1:][truncated[:-1] == 0])


def test_a_run_with_demonstrations_learns_from_them_and_keeps_them_in_last_pt(tmp_path):
    from memphis_sumo.agents.checkpoint import load_checkpoint
    from memphis_sumo.agents.train import TrainConfig, train
    from memphis_sumo.scenario import env_factories

    make_env, make_vec = env_factories(None, random_spawn=True)
    config = TrainConfig(
        agent=make_config("modified-dqn", "tuned", demo_steps=400, learning_starts=100),
        episodes=10_000,
        max_env_steps=300,
        eval_every_steps=1000,
        eval_episodes=1,
        confirm_episodes=0,
    )
    train(config, tmp_path / "run", make_env, make_vec, progress_bar=False)
    saved = load_checkpoint(tmp_path / "run" / "last.pt")["training"]
    assert saved["demos"]["size"] == 400
    assert 0 < saved["buffer"]["size"] <= 300 + 1  # the agent's own memory holds only its own


def test_knocked_demonstrations_store_only_the_drivers_recoveries():
    """demo_noise: knocks (held random steering) are driven, not stored, so the stored chain
    breaks where one was, and the driver's steps after it start nearer the kerb."""
    from memphis_sumo.scenario import env_factories

    make_env, _ = env_factories(CAMPUS_STREET_CAR, random_spawn=True)
    env = make_env()
    clean = scripted_transitions(env, 600, seed=3)
    obs, actions, rewards, next_obs, terminated, truncated = scripted_transitions(
        env, 600, seed=3, noise=0.1
    )
    goes_on = (terminated[:-1] == 0) & (truncated[:-1] == 0)
    breaks = int((np.abs(next_obs[:-1] - obs[1:]).max(axis=1) > 0)[goes_on].sum())
    assert 20 < breaks < 100  # ~0.1 x 600 knocks begin, each one break
    assert rewards.mean() > 3.0  # the driver still drives on between knocks
    rays = 7  # the street car's rays come first in its observation
    assert obs[:, :rays].min(axis=1).mean() < clean[0][:, :rays].min(axis=1).mean()
    with pytest.raises(ValueError, match="demo_noise"):
        make_config("dqn", "tuned", demo_noise=1.0)
