"""best.pt: periodic greedy evaluation of the model being trained, and keeping the best one.

The best of many short evaluations is an optimistic pick, so a candidate that beats the best
score must hold up on `confirm_episodes` more (fresh) episodes, and only its score on all of
them can replace best.pt. Evaluations run side by side in the batched track env where the eval
env is the plain track env or a track set (the same episodes as one after another, much faster).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym

from memphis_sumo.agents.checkpoint import save_checkpoint
from memphis_sumo.agents.evaluate import (
    EpisodeResult,
    Policy,
    evaluate_batched,
    evaluate_policy,
    evaluate_track_set_batched,
    score,
    summarise,
    vector_env_like,
)
from memphis_sumo.agents.run_log import EpisodeLog
from memphis_sumo.envs.multi_track import MultiTrackEnv

EVAL_BATCH = 100  # most cars per batched evaluation round (more episodes: several rounds)


class BestModelKeeper:
    """Evaluates a policy on `eval_env` and writes best.pt when it beats the best so far."""

    def __init__(
        self,
        out_dir: Path,
        eval_env: gym.Env,
        episodes: int,
        confirm_episodes: int,
        first_seed: int,
        log: EpisodeLog,
        best_score: float = -math.inf,
        on_evaluation: Callable[[dict[str, Any]], None] | None = None,
        best_lap_rate: float = 0.0,
    ) -> None:
        self.path = Path(out_dir) / "best.pt"
        self.eval_env = eval_env
        self.episodes = episodes
        self.confirm_episodes = confirm_episodes
        self.first_seed = first_seed
        self.log = log
        self.best_score = best_score
        # the highest lap rate of any model written to best.pt (over all its episodes)
        self.best_lap_rate = best_lap_rate
        self.on_evaluation = on_evaluation
        self._vector_envs: dict[int, gym.vector.VectorEnv | None] = {}  # by cars; None: no twin
        self._track_twins: dict[tuple[int, int], gym.vector.VectorEnv] = {}  # by (track, cars)

    def run(self, policy: Policy, episodes: int, first_seed: int) -> list[EpisodeResult]:
        """Greedy episodes `first_seed + k`, batched where the eval env allows it."""
        base = self.eval_env.unwrapped
        if isinstance(base, MultiTrackEnv):
            return evaluate_track_set_batched(policy, base, episodes, first_seed, self._twin)
        cars = min(episodes, EVAL_BATCH)
        if cars not in self._vector_envs:
            self._vector_envs[cars] = vector_env_like(self.eval_env, cars)
        vec = self._vector_envs[cars]
        if vec is None:  # e.g. a traffic env: one episode after another
            return evaluate_policy(policy, self.eval_env, episodes, first_seed)
        return evaluate_batched(policy, vec, episodes, first_seed)

    def _twin(self, track: int, episodes: int) -> gym.vector.VectorEnv:
        """A vector env of one track of the eval track set (kept for the next evaluation)."""
        cars = min(episodes, EVAL_BATCH)
        key = (track, cars)
        if key not in self._track_twins:
            self._track_twins[key] = vector_env_like(self.eval_env.unwrapped.envs[track], cars)
        return self._track_twins[key]

    def evaluate(
        self,
        policy: Policy,
        payload: Callable[[], dict[str, Any]],
        episode: int,
        global_step: int,
        confirm: bool = True,
        elapsed_s: float = math.nan,
    ) -> None:
        """Evaluate `policy`; write `payload()` plus the evaluation to best.pt if it is the best.
        `confirm=False` skips the confirmation episodes (a run past its time budget)."""
        if self.episodes == 0:
            return
        results = self.run(policy, self.episodes, self.first_seed)
        summary = summarise(results)
        self.log.evaluation(global_step, episode, elapsed_s, summary)
        if self.on_evaluation is not None:
            report = {k: v for k, v in summary.items() if k != "per_episode"}
            self.on_evaluation(
                {**report, "episode": episode, "global_step": global_step, "score": score(summary)}
            )
        has_best = self.path.exists()
        if (
            confirm
            and self.confirm_episodes > 0
            and (score(summary) > self.best_score or not has_best)
        ):
            results += self.run(policy, self.confirm_episodes, self.first_seed + self.episodes)
            summary = summarise(results)
            self.log.scalar(
                "eval/confirmed_lap_completion_rate", summary["lap_completion_rate"], global_step
            )
        now = score(summary)
        if now > self.best_score or not has_best:
            self.best_score = max(self.best_score, now)
            self.best_lap_rate = max(self.best_lap_rate, summary["lap_completion_rate"])
            record = payload()
            record["eval"] = {k: v for k, v in summary.items() if k != "per_episode"}
            record["eval"]["episode"] = episode
            record["eval"]["global_step"] = global_step
            save_checkpoint(self.path, record)

    def close(self) -> None:
        for vec in [*self._vector_envs.values(), *self._track_twins.values()]:
            if vec is not None:
                vec.close()
        self.eval_env.close()
