"""The paper's priority rule on raw sensor readings, and its use inside the modified DQN."""

from __future__ import annotations

import numpy as np
import pytest

from memphis_sumo.agents.algorithms import GreedyPolicy, greedy_actions, make_config
from memphis_sumo.agents.networks import QNetwork
from memphis_sumo.agents.priority import PriorityPolicy, priority_actions, priority_bonus
from memphis_sumo.envs.actions import LEFT, RIGHT, STRAIGHT


def test_rule_favours_the_side_with_more_free_space():
    obs = np.array(
        [
            [0.9, 0.8, 0.7, 0.5, 0.2, 0.1, 0.1],  # open on the left (sensor 0 is leftmost)
            [0.1, 0.1, 0.2, 0.5, 0.7, 0.8, 0.9],  # open on the right
            [0.3, 0.3, 0.3, 0.9, 0.3, 0.3, 0.3],  # balanced: straight
            [0.3, 0.3, 0.3, 0.0, 0.3, 0.3, 0.32],  # within the margin: straight
        ]
    )
    assert priority_actions(obs).tolist() == [LEFT, RIGHT, STRAIGHT, STRAIGHT]


def test_middle_sensor_is_ignored_and_single_rows_work():
    base = np.array([0.2, 0.2, 0.2, 0.0, 0.6, 0.6, 0.6])
    assert priority_actions(base).tolist() == [RIGHT]
    base[3] = 1.0  # the middle ray belongs to neither side
    assert priority_actions(base).tolist() == [RIGHT]
    assert priority_actions(np.array([[0.5]])).tolist() == [STRAIGHT]
    assert priority_actions(np.array([[0.9, 0.1]])).tolist() == [LEFT]  # even count: halves


def test_margin_controls_what_counts_as_a_side():
    obs = np.array([[0.5, 0.5, 0.5, 0.5, 0.4, 0.4, 0.4]])  # balance = 0.1/0.9 = 0.111
    assert priority_actions(obs, margin=0.05).tolist() == [LEFT]
    assert priority_actions(obs, margin=0.2).tolist() == [STRAIGHT]


def test_bonus_and_modified_dqn_action_selection():
    obs = np.array([[0.9, 0.9, 0.9, 0.5, 0.1, 0.1, 0.1]] * 2)  # rule says LEFT
    bonus = priority_bonus(obs, factor=5.0)
    assert bonus.tolist() == [[5.0, 0.0, 0.0]] * 2
    cfg = make_config("modified-dqn", priority_factor=5.0)
    q = np.array([[10.0, 12.0, 11.0], [10.0, 30.0, 11.0]], dtype=np.float32)
    # close Q-values: the priority factor decides; a clear Q preference still wins
    assert greedy_actions(q, obs, cfg).tolist() == [LEFT, RIGHT]
    # plain DQN ignores the rule
    assert greedy_actions(q, obs, make_config("dqn")).tolist() == [RIGHT, RIGHT]


def test_priority_policy_and_greedy_policy_interfaces():
    obs = np.array([[0.1, 0.1, 0.1, 0.5, 0.9, 0.9, 0.9]], dtype=np.float32)
    assert PriorityPolicy().act(obs).tolist() == [RIGHT]
    net = QNetwork()
    policy = GreedyPolicy(net, make_config("modified-dqn", priority_factor=1e6))
    assert policy.act(obs).tolist() == [RIGHT]
    with pytest.raises(ValueError, match="3 steering actions"):
        greedy_actions(np.zeros((1, 2)), obs, make_config("modified-dqn"))
