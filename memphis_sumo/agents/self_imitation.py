"""Self-imitation: the agent's own training episodes that lap join its demonstration memory.

`AgentConfig.self_imitation`. The scripted driver's demonstrations (DQfD's margin loss) anchor the
Q-network on the driver's line; once the agent laps, its own line is the one to keep, so each
lapped episode is handed to `Learner.add_demonstrations` (as in self-imitation learning, Oh et
al. 2018, there on the returns of good episodes). Ours because no library records per-env
episodes of a gymnasium vector env for a replay memory of our own.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np


class LapRecorder:
    """Each env's transitions of its running episode, and whether it has lapped yet."""

    def __init__(self, num_envs: int) -> None:
        self._steps: list[list[tuple[np.ndarray, ...]]] = [[] for _ in range(num_envs)]
        self._lapped = np.zeros(num_envs, dtype=bool)

    def add(self, valid: np.ndarray, lapped: np.ndarray, *transitions: np.ndarray) -> None:
        """This step's (obs, actions, rewards, next_obs, terminated, truncated), one row per
        env, copied where `valid` (a vector env may reuse its arrays); `lapped` marks the envs
        whose car completed a lap in it."""
        for i in np.flatnonzero(valid):
            self._steps[i].append(tuple(np.array(column[i]) for column in transitions))
        self._lapped |= lapped & valid

    def finish(self, ended: np.ndarray) -> Iterator[tuple[np.ndarray, ...]]:
        """The transitions (stacked columns) of each episode that ended here with a lap; every
        ended env starts a new, empty episode."""
        for i in np.flatnonzero(ended):
            steps, self._steps[i] = self._steps[i], []
            lapped, self._lapped[i] = bool(self._lapped[i]), False
            if lapped and steps:
                yield tuple(np.stack(column) for column in zip(*steps, strict=True))
