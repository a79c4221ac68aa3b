"""The paper's priority rule: steer toward the side whose sensors read more free space.

Used two ways: alone, as the rule-based `priority` baseline policy, and inside the modified DQN,
where a priority factor is added to the Q-value of the rule's action during exploitation.
Sensor 0 is the leftmost ray; with an odd count the middle ray belongs to neither side.
"""

from __future__ import annotations

import numpy as np

from memphis_sumo.envs.actions import LEFT, N_ACTIONS, RIGHT, STRAIGHT


def priority_actions(obs: np.ndarray, margin: float = 0.1) -> np.ndarray:
    """The rule's action for each row of `obs` (shape `(N, n_sensors)` or `(n_sensors,)`).

    LEFT when the left half of the sensors reads more free space than the right half by more
    than `margin` (relative to their sum), RIGHT in the mirror case, otherwise STRAIGHT.
    """
    obs = np.asarray(obs, dtype=np.float64)
    rows = obs.reshape(-1, obs.shape[-1])
    half = rows.shape[1] // 2
    if half == 0:  # one sensor: no sides to compare
        return np.full(rows.shape[0], STRAIGHT, dtype=np.int64)
    left = rows[:, :half].sum(axis=1)
    right = rows[:, -half:].sum(axis=1)
    balance = (left - right) / np.maximum(left + right, 1e-9)  # in [-1, 1]
    actions = np.full(rows.shape[0], STRAIGHT, dtype=np.int64)
    actions[balance > margin] = LEFT
    actions[balance < -margin] = RIGHT
    return actions


def priority_bonus(obs: np.ndarray, factor: float, margin: float = 0.1) -> np.ndarray:
    """The priority factor as an `(N, 3)` array to add to Q-values: `factor` on the rule's action."""
    actions = priority_actions(obs, margin)
    bonus = np.zeros((actions.shape[0], N_ACTIONS), dtype=np.float32)
    bonus[np.arange(actions.shape[0]), actions] = factor
    return bonus


class PriorityPolicy:
    """The rule alone, as a policy (no network): the `priority` baseline."""

    name = "priority"

    def __init__(self, obs_size: int = 7, margin: float = 0.1) -> None:
        self.obs_size = int(obs_size)
        self.margin = float(margin)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions, shape `(N,)`, for observations of shape `(N, obs_size)`."""
        return priority_actions(obs, self.margin)
