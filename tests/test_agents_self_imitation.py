"""Self-imitation's recorder: which episodes become demonstrations, and what they hold."""

from __future__ import annotations

import numpy as np

from memphis_sumo.agents.algorithms import make_config
from memphis_sumo.agents.learner import Learner
from memphis_sumo.agents.self_imitation import LapRecorder


def _step(recorder: LapRecorder, t: int, valid, lapped) -> None:
    obs = np.full((2, 7), float(t), dtype=np.float32)
    columns = (
        obs,
        np.array([t % 3, t % 3]),
        np.array([5.0, 5.0]),
        obs + 1,
        np.zeros(2),
        np.zeros(2),
    )
    recorder.add(np.array(valid), np.array(lapped), *columns)
    obs[:] = -1.0  # the env writes its next observation into the same array


def test_only_an_episode_that_lapped_is_handed_over_whole():
    recorder = LapRecorder(2)
    _step(recorder, 0, [True, True], [False, False])
    _step(recorder, 1, [True, False], [True, False])  # env 0 laps; env 1's step is a reset
    _step(recorder, 2, [True, True], [False, False])
    episodes = list(recorder.finish(np.array([True, True])))
    assert len(episodes) == 1  # env 1 never lapped
    obs, actions, rewards, next_obs, terminated, truncated = episodes[0]
    assert obs.shape == (3, 7) and obs[:, 0].tolist() == [0.0, 1.0, 2.0]  # copies, not views
    assert actions.tolist() == [0, 1, 2] and next_obs[:, 0].tolist() == [1.0, 2.0, 3.0]
    # both envs start afresh: the lap flag does not carry into the next episode
    _step(recorder, 3, [True, True], [False, False])
    assert list(recorder.finish(np.array([True, True]))) == []


def test_self_imitation_without_a_demonstration_memory_has_nothing_to_join():
    """`--agent demo_steps=0` over the tuned profile turns self-imitation off with it."""
    config = make_config("modified-dqn", "tuned", demo_steps=0)
    assert config.self_imitation and Learner(config, 7, 3, 0).demos is None
    with_memory = make_config("modified-dqn", "tuned", demo_steps=100)
    assert Learner(with_memory, 7, 3, 0).demos is not None
