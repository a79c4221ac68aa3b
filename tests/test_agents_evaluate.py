"""Batched greedy evaluation gives the sequential evaluation's episodes, result for result."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from memphis_sumo.agents.algorithms import GreedyPolicy, make_config
from memphis_sumo.agents.evaluate import (
    evaluate_batched,
    evaluate_policy,
    seeded_spawn_poses_m,
    vector_env_like,
)
from memphis_sumo.agents.networks import NumpyActor, QNetwork
from memphis_sumo.agents.priority import PriorityPolicy
from memphis_sumo.scenario import env_factories


def _modified_dqn_policy(seed: int = 3) -> GreedyPolicy:
    """A modified-DQN greedy policy on an untrained net (Q-values plus the priority factor)."""
    torch.manual_seed(seed)
    config = make_config("modified-dqn", "tuned")
    net = QNetwork(7, 3, config.hidden_sizes, config.input_transform)
    return GreedyPolicy(net, config)


@pytest.mark.parametrize("policy", [PriorityPolicy(), _modified_dqn_policy()], ids=type)
def test_batched_evaluation_matches_sequential_episode_by_episode(policy):
    # a short time limit so that episodes end on crashes, laps' absence and truncation alike
    make_env, _ = env_factories(None, random_spawn=True, max_steps=400)
    env = make_env()
    sequential = evaluate_policy(policy, env, 7, seed=500)
    batched = evaluate_batched(policy, vector_env_like(env, 3), 7, seed=500)  # rounds of 3, 3, 1
    assert [r.to_json() for r in batched] == [r.to_json() for r in sequential]
    assert [r.seed for r in batched] == list(range(500, 507))
    assert len({r.steps for r in sequential}) > 1  # not all alike: the check means something


def test_batched_evaluation_of_a_lapping_policy_matches_sequential():
    """The rule laps from some spawns: whole laps, not only early crashes, must agree."""
    make_env, _ = env_factories(None, random_spawn=True)
    env = make_env()
    policy = PriorityPolicy()
    sequential = evaluate_policy(policy, env, 40, seed=0)
    assert any(r.lap_completed for r in sequential)  # seeds chosen so one lap is among them
    batched = evaluate_batched(policy, vector_env_like(env, 40), 40, seed=0)
    assert [r.to_json() for r in batched] == [r.to_json() for r in sequential]


def test_seeded_spawns_are_the_single_envs_and_differ_by_seed():
    make_env, _ = env_factories(None, random_spawn=True)
    env = make_env()
    vec = vector_env_like(env, 2)
    poses = seeded_spawn_poses_m(vec, [11, 12, 11])
    assert np.array_equal(poses[0], poses[2]) and not np.array_equal(poses[0], poses[1])
    for s, pose in zip((11, 12), poses, strict=False):
        obs, info = env.reset(seed=s)
        vec_obs, vec_info = vec.reset(options={"poses_m": np.stack([pose, pose])})
        assert np.array_equal(vec_obs[0], obs)
        assert (vec_info["x_m"][0], vec_info["y_m"][0]) == (info["x_m"], info["y_m"])


def test_no_vector_env_like_for_envs_with_traffic_or_no_episodes():
    make_env, _ = env_factories(None, random_spawn=True)
    assert vector_env_like(make_env(), 0) is None

    class Subclass(type(make_env().unwrapped)):  # e.g. the traffic env
        pass

    assert vector_env_like(Subclass(random_spawn=True), 4) is None


def test_numpy_actor_rows_do_not_depend_on_the_rest_of_the_batch():
    torch.manual_seed(0)
    actor = NumpyActor(QNetwork(7, 3, (64, 64), "log"))
    obs = np.random.default_rng(0).random((33, 7)).astype(np.float32)
    together = actor(obs)
    one_by_one = np.concatenate([actor(obs[i : i + 1]) for i in range(len(obs))])
    assert np.array_equal(together, one_by_one)  # bit for bit, not approximately
