"""The Learner's policy averaging (the greedy policy's network is a running average of the
online one, and both survive a checkpoint round trip), its survival value init and its settled
learning rate."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from memphis_sumo.agents.algorithms import make_config
from memphis_sumo.agents.learner import Learner


def _filled_learner(averaging: float, **overrides: object) -> Learner:
    overrides = {"value_init": "zero", **overrides}  # the biases as torch starts them
    config = make_config("dqn", "tuned", learning_starts=8, batch_size=8, train_frequency=1,
                         policy_averaging=averaging, **overrides)  # fmt: skip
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


def _survival_learner(averaging: float = 0.0, train_frequency: int = 1) -> Learner:
    """A learner with value_init 'survival' (gamma 0.9) and 4 transitions: rewards 1, 2, 3 that
    go on and a crash (-20); `train_frequency` 10**9: it never updates."""
    config = make_config("dqn", "tuned", learning_starts=4, batch_size=4, gamma=0.9,
                         train_frequency=train_frequency, policy_averaging=averaging,
                         value_init="survival")  # fmt: skip
    learner = Learner(config, obs_size=7, n_actions=3, seed=0)
    obs = np.random.default_rng(1).random((4, 7), dtype=np.float32)
    learner.store(obs, np.zeros(4, np.int64), np.array([1.0, 2.0, 3.0, -20.0], np.float32),
                  obs, np.array([False, False, False, True]), np.zeros(4, bool))  # fmt: skip
    return learner


def _output_bias(net) -> torch.Tensor:
    return net.layers[-1].bias.detach().clone()


def test_survival_value_init_starts_every_network_at_the_value_of_going_on():
    learner = _survival_learner(averaging=0.5, train_frequency=10**9)
    assert not torch.allclose(_output_bias(learner.q_net), torch.full((3,), 20.0))
    learner.learn(1)  # the memory holds learning_starts: the init, and no update
    expected = torch.full((3,), 2.0 / (1 - 0.9))  # mean of 1, 2, 3 (not the crash) / (1 - gamma)
    for net in (learner.q_net, learner.target_net, learner.policy_net):
        torch.testing.assert_close(_output_bias(net), expected)


def test_survival_value_init_happens_once_and_survives_a_checkpoint():
    learner = _survival_learner()
    learner.learn(1)  # the init, then an update moves the biases off it
    after_update = _output_bias(learner.q_net)
    assert not torch.allclose(after_update, torch.full((3,), 20.0))
    fresh = _survival_learner(train_frequency=10**9)
    fresh.load_state_dict(learner.q_net.state_dict(), learner.state_dict())
    fresh.learn(1)  # no update, and no second init
    assert torch.equal(_output_bias(fresh.q_net), after_update)


def test_survival_value_init_needs_a_discount_below_one():
    with pytest.raises(ValueError, match="gamma < 1"):
        make_config("dqn", "tuned", value_init="survival", gamma=1.0)


def test_settle_drops_the_learning_rate_once_best_laps_enough():
    learner = _filled_learner(0.0, settle_lap_rate=0.9, settled_learning_rate=5e-5)
    learner.settle(0.85)  # best.pt laps too rarely: the tuned rate stays
    assert learner.optimizer.param_groups[0]["lr"] == pytest.approx(5e-4)
    before = learner.q_net.flat.clone()
    learner.learn(1)
    full_step = float((learner.q_net.flat - before).abs().max())
    learner = _filled_learner(0.0, settle_lap_rate=0.9, settled_learning_rate=5e-5)
    learner.settle(0.95)
    assert learner.optimizer.param_groups[0]["lr"] == pytest.approx(5e-5)
    before = learner.q_net.flat.clone()
    learner.learn(1)
    settled_step = float((learner.q_net.flat - before).abs().max())
    assert settled_step == pytest.approx(full_step / 10, rel=1e-3)  # Adam's first step ~ lr


def test_settle_is_off_by_default():
    learner = _filled_learner(0.0)
    learner.settle(1.0)
    assert learner.optimizer.param_groups[0]["lr"] == pytest.approx(5e-4)


def test_settle_lap_rate_outside_0_1_is_rejected():
    with pytest.raises(ValueError, match="settle_lap_rate"):
        make_config("dqn", "tuned", settle_lap_rate=1.5)
