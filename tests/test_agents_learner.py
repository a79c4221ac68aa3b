"""The Learner's policy averaging: the greedy policy's network is a running average of the
online one, and both survive a checkpoint round trip."""

from __future__ import annotations

import numpy as np
import torch

from memphis_sumo.agents.algorithms import make_config
from memphis_sumo.agents.learner import Learner


def _filled_learner(averaging: float) -> Learner:
    config = make_config("dqn", "tuned", learning_starts=8, batch_size=8, train_frequency=1,
                         policy_averaging=averaging)  # fmt: skip
    learner = Learner(config, obs_size=7, n_actions=3, seed=0)
    rng = np.random.default_rng(1)
    n = 32
    learner.store(
        rng.random((n, 7), dtype=np.float32), rng.integers(0, 3, n), rng.random(n, dtype=np.float32),
        rng.random((n, 7), dtype=np.float32), np.zeros(n, bool), np.zeros(n, bool),
    )  # fmt: skip
    return learner


def test_without_averaging_the_policy_is_the_online_network():
    learner = _filled_learner(0.0)
    assert learner.policy_net is learner.q_net
    assert "online_network" not in learner.state_dict()


def test_each_update_moves_the_average_by_the_given_fraction():
    learner = _filled_learner(0.25)
    before = learner.policy_net.flat.clone()
    assert torch.equal(before, learner.q_net.flat)  # starts as a copy
    learner.learn(1)  # one update
    online = learner.q_net.flat
    assert not torch.equal(online, before)
    torch.testing.assert_close(learner.policy_net.flat, before + 0.25 * (online - before))
    learner.learn(3)
    assert not torch.allclose(learner.policy_net.flat, learner.q_net.flat)


def test_checkpoint_keeps_the_policy_and_the_online_network_apart():
    learner = _filled_learner(0.25)
    learner.learn(4)
    policy, training = learner.policy_net.state_dict(), learner.state_dict()
    fresh = _filled_learner(0.25)
    fresh.load_state_dict(policy, training)
    assert torch.equal(fresh.policy_net.flat, learner.policy_net.flat)
    assert torch.equal(fresh.q_net.flat, learner.q_net.flat)
    assert not torch.equal(fresh.policy_net.flat, fresh.q_net.flat)
