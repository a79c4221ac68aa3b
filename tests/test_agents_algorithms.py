"""The DQN family's update: network sizes, TD targets per algorithm vs hand-computed values."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from torch import nn

from memphis_sumo.agents.algorithms import (
    ALGORITHMS,
    TUNED,
    TUNED_TRACK,
    AgentConfig,
    bootstrap_network,
    epsilon_at,
    make_config,
    make_optimizer,
    select_actions,
    td_targets,
    update,
)
from memphis_sumo.agents.buffer import Batch
from memphis_sumo.agents.networks import NumpyActor, QNetwork, layer_parameter_counts


class TableNet(nn.Module):
    """Q-values looked up by the integer in obs[:, 0] (for hand-computed targets)."""

    def __init__(self, table: list[list[float]]) -> None:
        super().__init__()
        self.table = torch.tensor(table)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.table[obs[:, 0].long()]


def _batch(terminated: float, truncated: float) -> Batch:
    return Batch(
        obs=torch.zeros(1, 1),
        actions=torch.zeros(1, dtype=torch.int64),
        rewards=torch.tensor([1.0]),
        next_obs=torch.ones(1, 1),  # row 1 of the tables
        terminated=torch.tensor([terminated]),
        truncated=torch.tensor([truncated]),
    )


ONLINE = TableNet([[0, 0, 0], [4, 2, 0]])  # online picks action 0 in the next state
TARGET = TableNet([[0, 0, 0], [1, 5, 3]])  # target's max is action 1
GAMMA = 0.97
# hand-computed: r + gamma * V(s') with r = 1
EXPECTED = {
    "dqn": 1 + GAMMA * 5,  # max_a Q_target(s', a) = 5
    "modified-dqn": 1 + GAMMA * 5,  # same targets as DQN (the priority acts only)
    "double-dqn": 1 + GAMMA * 1,  # Q_target(s', argmax_a Q_online(s', a) = 0) = 1
    "vanilla-nn": 1 + GAMMA * 4,  # no target network: max_a Q_online(s', a) = 4
}


def test_paper_network_parameter_counts():
    net = QNetwork()
    assert layer_parameter_counts(net) == [512, 4160, 195]
    assert net(torch.zeros(5, 7)).shape == (5, 3)
    assert layer_parameter_counts(QNetwork(5, 4, (16,))) == [96, 68]


@pytest.mark.parametrize("algo", sorted(EXPECTED))
def test_td_target_of_each_algorithm(algo):
    flags = ALGORITHMS[algo]
    bootstrap = bootstrap_network(flags, ONLINE, TARGET)
    got = td_targets(_batch(0.0, 0.0), ONLINE, bootstrap, GAMMA, flags.double_q)
    assert got.item() == pytest.approx(EXPECTED[algo])
    # a time limit still bootstraps; a crash does not
    truncated = td_targets(_batch(0.0, 1.0), ONLINE, bootstrap, GAMMA, flags.double_q)
    assert truncated.item() == pytest.approx(EXPECTED[algo])
    crashed = td_targets(_batch(1.0, 0.0), ONLINE, bootstrap, GAMMA, flags.double_q)
    assert crashed.item() == pytest.approx(1.0)


def test_advantage_learning_lowers_a_target_by_its_gap_to_the_best_action():
    target = TableNet([[7, 3, 6], [1, 5, 3]])  # in s, action 0 is best, action 1 is 4 behind
    batch = _batch(0.0, 0.0)
    plain = 1 + GAMMA * 5
    for action, gap in ((0, 0.0), (1, 4.0), (2, 1.0)):
        taken = batch._replace(actions=torch.tensor([action]))
        got = td_targets(taken, ONLINE, target, GAMMA, False, advantage=0.5)
        assert got.item() == pytest.approx(plain - 0.5 * gap)
    assert td_targets(batch, ONLINE, target, GAMMA, False).item() == pytest.approx(plain)


def test_update_reports_mse_and_reduces_it():
    torch.manual_seed(0)
    net, target = QNetwork(), QNetwork()
    opt = make_optimizer(net, 1e-2)
    gen = torch.Generator().manual_seed(1)
    batch = Batch(
        obs=torch.rand(32, 7, generator=gen),
        actions=torch.randint(0, 3, (32,), generator=gen),
        rewards=torch.full((32,), 5.0),
        next_obs=torch.rand(32, 7, generator=gen),
        terminated=torch.zeros(32),
        truncated=torch.zeros(32),
    )
    with torch.no_grad():
        y = batch.rewards + 0.97 * target(batch.next_obs).max(1).values
        q = net(batch.obs).gather(1, batch.actions[:, None]).squeeze(1)
        expected = ((q - y) ** 2).mean().item()
    first = update(net, target, opt, batch, gamma=0.97, double_q=False).item()
    assert first == pytest.approx(expected, rel=1e-5)
    for _ in range(50):
        last = update(net, target, opt, batch, gamma=0.97, double_q=False).item()
    assert last < 0.1 * first


def test_paper_defaults_and_tuned_differences():
    paper = make_config("dqn")
    assert (paper.buffer_capacity, paper.learning_starts, paper.batch_size) == (3000, 500, 128)
    assert (paper.gamma, paper.epsilon_start, paper.epsilon_end) == (0.97, 0.99, 0.001)
    assert paper.loss == "mse" and paper.train_frequency == 1 and paper.hidden_sizes == (64, 64)
    tuned = make_config("modified-dqn", "tuned")
    for name, value in {**TUNED, **TUNED_TRACK}.items():
        assert getattr(tuned, name) == value
    # in SUMO traffic, and without a replay memory, the tuned profile has no demonstrations
    for config in (make_config("dqn", "tuned", traffic=True), make_config("vanilla-nn", "tuned")):
        assert (config.demo_steps, config.self_imitation, config.value_init) == (0, False, "zero")
        assert config.learning_rate == TUNED["learning_rate"]
    # the tuned profile keeps the paper's network, batch and discount
    assert (tuned.hidden_sizes, tuned.batch_size, tuned.gamma) == ((64, 64), 128, 0.97)
    with pytest.raises(ValueError, match="gamma"):
        make_config("dqn", gamma=1.5)
    with pytest.raises(ValueError, match="profile"):
        make_config("dqn", "fast")
    with pytest.raises(dataclasses.FrozenInstanceError):
        paper.gamma = 0.5  # type: ignore[misc]


def test_epsilon_schedules():
    paper = AgentConfig()
    assert epsilon_at(paper, 0, 0) == pytest.approx(0.99)
    assert epsilon_at(paper, 100, 0) == pytest.approx(0.99 * 0.993**100)
    assert epsilon_at(paper, 5000, 0) == pytest.approx(0.001)
    linear = make_config("dqn", epsilon_decay_steps=100, epsilon_start=1.0, epsilon_end=0.0)
    assert epsilon_at(linear, 7, 50) == pytest.approx(0.5)
    assert epsilon_at(linear, 7, 10_000) == pytest.approx(0.0)


def test_select_actions_greedy_and_random():
    cfg = make_config("dqn")
    q = np.array([[0.0, 2.0, 1.0]] * 1000, dtype=np.float32)
    obs = np.zeros((1000, 7), dtype=np.float32)
    rng = np.random.default_rng(0)
    assert (select_actions(q, obs, 0.0, rng, cfg) == 1).all()
    random = select_actions(q, obs, 1.0, rng, cfg)
    assert set(np.unique(random)) == {0, 1, 2}


@pytest.mark.parametrize("transform", ["identity", "log"])
def test_numpy_actor_matches_torch_and_follows_updates(transform):
    torch.manual_seed(0)
    net = QNetwork(input_transform=transform)
    actor = NumpyActor(net)
    obs = np.random.default_rng(0).random((16, 7), dtype=np.float32)
    np.testing.assert_allclose(actor(obs), net(torch.from_numpy(obs)).detach().numpy(), atol=1e-5)
    opt = make_optimizer(net, 0.1)
    net(torch.from_numpy(obs)).sum().backward()
    opt.step()  # in-place update: the actor's views must see it
    np.testing.assert_allclose(actor(obs), net(torch.from_numpy(obs)).detach().numpy(), atol=1e-5)
    net.load_state_dict(QNetwork(input_transform=transform).state_dict())
    np.testing.assert_allclose(actor(obs), net(torch.from_numpy(obs)).detach().numpy(), atol=1e-5)


def test_log_input_transform_spreads_near_readings():
    net = QNetwork(input_transform="log")
    with pytest.raises(ValueError, match="input_transform"):
        QNetwork(input_transform="sqrt")
    assert layer_parameter_counts(net) == [512, 4160, 195]  # no extra parameters


@pytest.mark.parametrize("value", [-0.1, 1.0])
def test_advantage_learning_outside_0_1_is_refused(value):
    with pytest.raises(ValueError, match="advantage_learning"):
        make_config("dqn", "tuned", advantage_learning=value)
