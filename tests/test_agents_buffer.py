"""Replay buffer: preallocation, FIFO wraparound, terminated vs truncated, batches, state."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from memphis_sumo.agents.buffer import Batch, ReplayBuffer


def _fill(buf: ReplayBuffer, start: int, count: int) -> None:
    for i in range(start, start + count):
        buf.add(np.full(3, i), i % 3, float(i), np.full(3, i + 0.5), i % 5 == 0, i % 7 == 0)


def test_wraparound_overwrites_oldest_first():
    buf = ReplayBuffer(capacity=5, obs_size=3, seed=0)
    _fill(buf, 0, 7)  # 0..6 -> slots hold 5, 6, 2, 3, 4
    assert len(buf) == 5
    assert buf.pos == 2
    assert sorted(buf.rewards.tolist()) == [2.0, 3.0, 4.0, 5.0, 6.0]
    assert buf.obs[0].tolist() == [5.0, 5.0, 5.0]
    assert buf.next_obs[1].tolist() == [6.5, 6.5, 6.5]


def test_batched_add_wraps_and_keeps_rows_together():
    buf = ReplayBuffer(capacity=4, obs_size=2, seed=0)
    buf.add(np.zeros((3, 2)), [0, 1, 2], [1, 2, 3], np.ones((3, 2)), [0, 0, 1], [0, 1, 0])
    buf.add(np.full((2, 2), 9.0), [2, 2], [7, 8], np.full((2, 2), 9.5), [1, 0], [0, 0])
    assert len(buf) == 4 and buf.pos == 1
    assert buf.rewards.tolist() == [8.0, 2.0, 3.0, 7.0]
    assert buf.terminated.tolist() == [0.0, 0.0, 1.0, 1.0]
    assert buf.truncated.tolist() == [0.0, 1.0, 0.0, 0.0]


def test_terminated_and_truncated_stay_apart_in_samples():
    buf = ReplayBuffer(capacity=100, obs_size=1, seed=1)
    for i in range(100):
        # reward encodes the flags: 1 = crash (terminated), 2 = time limit (truncated)
        kind = i % 3
        buf.add([i], 0, float(kind), [i], kind == 1, kind == 2)
    batch = buf.sample(512)
    assert isinstance(batch, Batch)
    crash = batch.rewards == 1.0
    limit = batch.rewards == 2.0
    assert torch.all(batch.terminated[crash] == 1) and torch.all(batch.truncated[crash] == 0)
    assert torch.all(batch.terminated[limit] == 0) and torch.all(batch.truncated[limit] == 1)
    assert torch.all(batch.terminated[~crash & ~limit] == 0)


def test_sample_shapes_types_and_only_valid_rows():
    buf = ReplayBuffer(capacity=3000, obs_size=7, seed=2)
    _fill_obs = np.arange(7, dtype=np.float32)
    for i in range(10):
        buf.add(_fill_obs + i, 1, 5.0, _fill_obs, False, False)
    batch = buf.sample(128)
    assert batch.obs.shape == (128, 7) and batch.obs.dtype == torch.float32
    assert batch.actions.dtype == torch.int64 and batch.actions.shape == (128,)
    assert set(batch.obs[:, 0].tolist()) <= set(range(10))
    assert batch.obs[:, 0].max() <= 9


def test_state_round_trip_restores_contents_and_sampling():
    buf = ReplayBuffer(capacity=6, obs_size=3, seed=3)
    _fill(buf, 0, 9)
    state = buf.state_dict()
    copy = ReplayBuffer(capacity=6, obs_size=3, seed=99)
    copy.load_state_dict(state)
    assert copy.pos == buf.pos and len(copy) == len(buf)
    a, b = buf.sample(16), copy.sample(16)
    for x, y in zip(a, b, strict=True):
        assert (x is None and y is None) or torch.equal(x, y)  # expert: None, not demos
    with pytest.raises(ValueError, match="mismatch"):
        ReplayBuffer(capacity=5, obs_size=3).load_state_dict(state)


def test_empty_and_oversized_adds_are_errors():
    buf = ReplayBuffer(capacity=2, obs_size=1)
    with pytest.raises(ValueError, match="empty"):
        buf.sample(1)
    with pytest.raises(ValueError, match="cannot add"):
        buf.add(np.zeros((3, 1)), [0] * 3, [0] * 3, np.zeros((3, 1)), [0] * 3, [0] * 3)
