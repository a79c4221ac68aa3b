"""Frames of an episode: an `on_step` hook for the episode runner, and one-episode videos."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from memphis_sumo.agents.evaluate import EpisodeResult, Policy, run_episode
from memphis_sumo.report.video import write_video


class FrameRecorder:
    """Keeps every `frame_every`-th frame of an rgb_array env (at most `max_frames`), and
    the last one (`finish`)."""

    def __init__(self, frame_every: int, max_frames: int = 400) -> None:
        self.frame_every = frame_every
        self.max_frames = max_frames
        self.frames: list[np.ndarray] = []
        self._last_kept = -1
        self._last_step = -1

    def __call__(self, env: gym.Env, step: int, info: dict[str, Any]) -> None:
        self._last_step = step
        if step % self.frame_every == 0 and len(self.frames) < self.max_frames:
            self.frames.append(np.asarray(env.render(), dtype=np.uint8))
            self._last_kept = step

    def finish(self, env: gym.Env) -> list[np.ndarray]:
        """The frames, ending on the episode's final one."""
        if self._last_step != self._last_kept:
            self.frames.append(np.asarray(env.render(), dtype=np.uint8))
            self._last_kept = self._last_step
        return self.frames


def record_episode_video(
    policy: Policy,
    env: gym.Env,
    path: Path,
    seed: int,
    frame_every: int = 8,
    fps: int = 20,
) -> EpisodeResult:
    """One greedy episode on an `rgb_array` env, written as a GIF/MP4; returns its result."""
    recorder = FrameRecorder(frame_every)
    result = run_episode(policy, env, seed, record_trajectory=True, on_step=recorder)
    write_video(recorder.finish(env), Path(path), fps=fps)
    return result
