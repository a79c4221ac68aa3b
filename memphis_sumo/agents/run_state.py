"""A run directory's counters, its resume checkpoint (last.pt), its progress bar and budgets.

last.pt holds the model payload (`checkpoint.model_payload`), the run's TrainConfig, the
counters, the best score, the episode history table and the learner's state (target network,
optimizer, replay memory, RNGs); it is written atomically after every finished episode.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from memphis_sumo.agents.algorithms import AgentConfig
from memphis_sumo.agents.checkpoint import config_from_payload, load_checkpoint, save_checkpoint
from memphis_sumo.atomic import atomic_write_bytes, claim_directory
from memphis_sumo.config import to_dict
from memphis_sumo.errors import UserError

RUN_KIND = "training run"  # the owner-marker kind of a run directory


@dataclass
class Counters:
    """How far a run is: finished episodes, env steps, and wall time (resumes add up)."""

    episode: int = 0
    global_step: int = 0
    elapsed_before_s: float = 0.0  # wall time of the sessions before a resume
    started: float = field(default_factory=time.perf_counter)

    def elapsed_s(self) -> float:
        return self.elapsed_before_s + time.perf_counter() - self.started


@dataclass(frozen=True)
class Budget:
    """When a run stops: episodes, wall-clock minutes, env steps (None: unbounded)."""

    episodes: int
    max_minutes: float | None
    max_env_steps: int | None

    def time_is_up(self, counters: Counters) -> bool:
        return self.max_minutes is not None and counters.elapsed_s() >= self.max_minutes * 60.0

    def episodes_done(self, counters: Counters) -> bool:
        return counters.episode >= self.episodes

    def steps_done(self, counters: Counters) -> bool:
        return self.max_env_steps is not None and counters.global_step >= self.max_env_steps


def load_resume_state(out_dir: Path, agent: AgentConfig) -> dict[str, Any]:
    """`last.pt` of `out_dir`, checked to belong to the same algorithm and agent config."""
    path = out_dir / "last.pt"
    if not path.exists():
        raise UserError(f"{path}: nothing to resume (no checkpoint in {out_dir})")
    payload = load_checkpoint(path)
    if "training" not in payload:
        raise UserError(f"{path}: a model file, not a run checkpoint (no training state)")
    saved = config_from_payload(payload, path)
    if saved != agent:
        diff = [
            f"{k}={getattr(saved, k)!r} (now {getattr(agent, k)!r})"
            for k in to_dict(saved)
            if getattr(saved, k) != getattr(agent, k)
        ]
        raise UserError(f"{path}: saved run has a different agent config: {', '.join(diff[:3])}")
    return payload


def refuse_existing_run(out_dir: Path) -> None:
    """A run directory holds one run: a second one must resume it or go elsewhere; and a
    directory of someone else's files is never written into."""
    if (out_dir / "last.pt").exists():
        raise UserError(f"{out_dir}: already holds a run (last.pt); use --resume or another --out")
    claim_directory(out_dir, RUN_KIND)


def write_config_record(out_dir: Path, config: Any) -> None:
    """config.json: the resolved TrainConfig, with the algorithm's flags spelled out."""
    record = to_dict(config)
    record["agent"]["flags"] = config.agent.flags._asdict()
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out_dir / "config.json", json.dumps(record, indent=2).encode())


def save_last(
    out_dir: Path,
    model: dict[str, Any],
    config: Any,
    counters: Counters,
    best_score: float,
    best_lap_rate: float,
    history: Any,
    learner_state: dict[str, Any],
) -> None:
    """Write last.pt: everything `--resume` needs to continue the run."""
    payload = dict(model)
    payload["train_config"] = to_dict(config)
    payload["training"] = {
        **learner_state,
        "episode": counters.episode,
        "global_step": counters.global_step,
        "elapsed_s": counters.elapsed_s(),
        "best_score": best_score,
        "best_lap_rate": best_lap_rate,
        "history": history,
    }
    save_checkpoint(out_dir / "last.pt", payload)


class TrainProgress:
    """The run's tqdm bar: episodes (of the budget, or a count when time-bounded) and rates."""

    def __init__(self, budget: Budget, counters: Counters, algo: str, enabled: bool) -> None:
        from tqdm.auto import tqdm

        self._bar = tqdm(
            total=budget.episodes if budget.max_minutes is None else None,
            initial=counters.episode,
            desc=f"train {algo}",
            unit="ep",
            disable=not enabled,
            mininterval=1.0,
        )
        self._since = (counters.global_step, time.perf_counter())

    def update(self, counters: Counters, last_reward: float, epsilon: float, laps: int) -> None:
        steps, then = self._since
        now = time.perf_counter()
        self._bar.update(counters.episode - self._bar.n)
        self._bar.set_postfix(
            reward=f"{last_reward:.0f}",
            eps=f"{epsilon:.3f}",
            laps=laps,
            sps=f"{(counters.global_step - steps) / max(now - then, 1e-9):.0f}",
            refresh=False,
        )
        self._since = (counters.global_step, now)

    def close(self) -> None:
        self._bar.close()


class EpisodeTracker:
    """Running return, length and lap flag of each sub-env's current episode."""

    def __init__(self, num_envs: int) -> None:
        self.returns = np.zeros(num_envs)
        self.lengths = np.zeros(num_envs, dtype=np.int64)
        self.laps = np.zeros(num_envs, dtype=bool)

    def add(self, valid: np.ndarray, rewards: np.ndarray, laps: np.ndarray) -> None:
        self.returns[valid] += rewards[valid]
        self.lengths[valid] += 1
        self.laps[valid] |= laps[valid]

    def pop(self, i: int) -> tuple[float, int, bool]:
        """Sub-env i's finished episode (return, length, lap), and a fresh start for it."""
        done = (float(self.returns[i]), int(self.lengths[i]), bool(self.laps[i]))
        self.returns[i], self.lengths[i], self.laps[i] = 0.0, 0, False
        return done


def info_array(infos: dict[str, Any], key: str, n: int, default: float) -> np.ndarray:
    """A per-env array from vector-env infos (`default` where an env did not report `key`)."""
    if key not in infos:
        return np.full(n, default, dtype=np.float64)
    values = np.asarray(infos[key], dtype=np.float64)
    mask = np.asarray(infos.get(f"_{key}", np.ones(n, dtype=bool)), dtype=bool)
    return np.where(mask, values, default)
