"""The training loop of the DQN family, in the style of cleanrl's dqn.py: read it top to bottom.

One loop serves every algorithm; `AgentConfig.flags` decides replay vs online updates, target
network vs none, double targets and the priority factor. Envs are always a gymnasium VectorEnv
(one sub-env by default) with gymnasium's next-step autoreset: the step after an episode ends
is a reset step and is not a transition.

Outputs in the run directory: `config.json` (the resolved config), `episodes.csv`, `tb/`
(TensorBoard), `last.pt` (written atomically after every finished episode; what `--resume`
needs) and `best.pt` (the best periodic greedy evaluation so far).

Resume: `last.pt` holds the online and target weights, optimizer state, counters, epsilon's
inputs, the numpy and torch RNG states, the replay memory and the episode history. Env state is
not saved: a resumed run re-seeds its envs with `seed + 1_000_003 * episodes_done`, so only the
episodes in flight at the kill are lost (and the curve after a resume, while equally valid,
is not bit-identical to an uninterrupted run).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from memphis_sumo.agents.algorithms import AgentConfig, GreedyPolicy, epsilon_at
from memphis_sumo.agents.checkpoint import layout_from_payload, load_checkpoint, model_payload
from memphis_sumo.agents.evaluate import Policy
from memphis_sumo.agents.learner import Learner
from memphis_sumo.agents.priority import PriorityPolicy, priority_actions
from memphis_sumo.agents.run_log import EpisodeLog, rows_from_table
from memphis_sumo.agents.run_state import (
    Budget,
    Counters,
    EpisodeTracker,
    TrainProgress,
    info_array,
    load_resume_state,
    refuse_existing_run,
    save_last,
    write_config_record,
)
from memphis_sumo.agents.selection import BestModelKeeper
from memphis_sumo.agents.self_imitation import LapRecorder
from memphis_sumo.config import to_dict
from memphis_sumo.envs.multi_track import laps_out_of_reach
from memphis_sumo.envs.observation import layout_of
from memphis_sumo.errors import UserError
from memphis_sumo.scenario.factories import EnvFactory, VecFactory

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrainConfig:
    """One training run: the agent's hyperparameters plus how long and where to train."""

    agent: AgentConfig = field(default_factory=AgentConfig)
    seed: int = 0
    episodes: int = 1000  # paper: 1000 episodes
    max_minutes: float | None = None  # wall-clock budget (includes periodic evaluation)
    max_env_steps: int | None = None  # env-step budget (stops at the first step past it)
    num_envs: int = 1
    eval_every_steps: int = 5_000  # greedy evaluation for best.pt every N env steps, and at the end
    eval_episodes: int = 20
    # a periodic evaluation that beats best.pt's score is extended by this many episodes (the
    # seeds after the first eval_episodes'), and only its score on all of them can replace
    # best.pt: the best of many short evaluations is an optimistic pick (0 = off)
    confirm_episodes: int = 200
    eval_seed: int = 10_000  # evaluation episode k uses seed eval_seed + k
    scenario: str | None = None  # scenario file the env came from (recorded only)
    env_options: dict[str, Any] = field(default_factory=dict)  # env overrides (recorded only)
    torch_threads: int = 1

    def validate(self) -> None:
        self.agent.validate()
        if (
            self.episodes < 1
            or self.num_envs < 1
            or min(self.eval_episodes, self.confirm_episodes) < 0
        ):
            raise ValueError("episodes and num_envs must be >= 1, eval and confirm episodes >= 0")
        if self.eval_every_steps < 1:
            raise ValueError(f"eval_every_steps: expected >= 1, got {self.eval_every_steps}")
        if self.max_minutes is not None and self.max_minutes <= 0:
            raise ValueError(f"max_minutes: expected > 0, got {self.max_minutes}")


@dataclass
class TrainResult:
    """What a finished (or budget-stopped) run produced."""

    out_dir: Path
    episodes: int
    global_step: int
    elapsed_s: float
    best_score: float
    history: list[dict[str, Any]]


def train(
    config: TrainConfig,
    out_dir: Path,
    make_env: EnvFactory,
    make_vec: VecFactory | None = None,
    resume: bool = False,
    progress_bar: bool = True,
    make_eval_env: EnvFactory | None = None,
    on_evaluation: Callable[[dict[str, Any]], None] | None = None,
) -> TrainResult:
    """Train `config.agent` on envs from `make_env` (or `make_vec(num_envs)`) into `out_dir`.

    Periodic greedy evaluations (for best.pt) run on `make_eval_env()` (default: `make_env()`),
    e.g. full-length episodes while training uses short ones. `on_evaluation(report)` is called
    after each with its first `eval_episodes`' summary plus `episode`, `global_step`, `score`
    (e.g. to report to a sweep scheduler). The rule-based `priority` algo learns nothing: its
    episodes are logged by `log_rule_policy` instead.
    """
    config.validate()
    cfg = config.agent
    run = _Session(config, Path(out_dir), make_env, make_vec, make_eval_env, resume, on_evaluation)
    if cfg.algo == "priority":
        return log_rule_policy(run, progress_bar)
    learner = Learner(cfg, run.obs_size, run.n_actions, config.seed, run.layout)
    if run.saved is not None:
        run.check_saved_fits(learner)
        learner.load_state_dict(run.saved["q_network"], run.saved["training"])
    elif learner.demos is not None:  # DQfD: the scripted driver's steps before the first step
        from memphis_sumo.envs.demonstrations import scripted_transitions

        demo_env = run.make_env()
        try:
            demos = scripted_transitions(
                demo_env, cfg.demo_steps, config.seed, progress_bar, cfg.demo_noise
            )
            learner.add_demonstrations(*demos)
        finally:
            demo_env.close()
    run.open_log()
    policy = GreedyPolicy(learner.policy_net, cfg, run.layout)

    def model() -> dict[str, Any]:
        return model_payload(cfg, learner.policy_net, run.obs_size, run.layout)

    use_laps = cfg.self_imitation and learner.demos is not None
    recorder = LapRecorder(config.num_envs) if use_laps else None
    obs = run.reset_envs()
    progress = TrainProgress(run.budget, run.counters, cfg.algo, progress_bar)
    reset_step = np.zeros(config.num_envs, dtype=bool)  # next-step autoreset: only a reset
    while not run.done:
        # act: epsilon-greedy on Q (+ the priority factor for the modified DQN)
        epsilon = epsilon_at(cfg, run.counters.episode, run.counters.global_step)
        actions = learner.act(obs, epsilon)
        next_obs, rewards, terminated, truncated, infos = run.envs.step(actions)

        # store the real transitions (not the reset steps of next-step autoreset). Only a crash
        # ends the return; a lap that ends the episode (end_on_lap) is stored as truncated, so
        # its value bootstraps like a time limit.
        valid = ~reset_step
        crashed = terminated & info_array(infos, "collision", config.num_envs, 1.0).astype(bool)
        cut = truncated | (terminated & ~crashed)
        n_valid = int(valid.sum())
        if n_valid:
            learner.store(
                obs[valid], actions[valid], rewards[valid], next_obs[valid], crashed[valid],
                cut[valid],
            )  # fmt: skip
        run.counters.global_step += n_valid
        if recorder is not None:  # self_imitation: the episodes that lap become demonstrations
            lapped = info_array(infos, "lap_completed", config.num_envs, 0.0).astype(bool)
            recorder.add(valid, lapped, obs, actions, rewards, next_obs, crashed, cut)
            for episode in recorder.finish((terminated | truncated) & valid):
                learner.add_demonstrations(*(column[-cfg.demo_steps :] for column in episode))

        # learn from replay, then sync the target network
        learner.learn(n_valid)
        ended = run.end_episodes(valid, rewards, terminated, truncated, crashed, infos,
                                 epsilon, learner.last_loss)  # fmt: skip
        learner.sync_target(run.counters.global_step, n_valid, ended)

        # log: evaluate for best.pt when due, checkpoint last.pt, progress bar, budgets
        if ended:
            run.after_episodes(policy, model, learner.state_dict())
            learner.settle(run.keeper.best_lap_rate)  # settle_lap_rate: a smaller step size
            progress.update(run.counters, run.log.last()["reward"], epsilon, run.log.laps)
        run.check_step_budget()
        reset_step = terminated | truncated
        obs = next_obs
    progress.close()
    return run.finish(policy, model, learner.state_dict())


def log_rule_policy(run: _Session, progress_bar: bool) -> TrainResult:
    """The `priority` rule's episodes in the same logs as a training run (it learns nothing)."""
    cfg = run.config.agent
    policy = PriorityPolicy(run.layout, cfg.priority_margin)
    run.open_log()

    def model() -> dict[str, Any]:
        return model_payload(cfg, None, run.obs_size, run.layout)

    obs = run.reset_envs()
    progress = TrainProgress(run.budget, run.counters, cfg.algo, progress_bar)
    reset_step = np.zeros(run.config.num_envs, dtype=bool)
    while not run.done:
        epsilon = epsilon_at(cfg, run.counters.episode, run.counters.global_step)
        obs, rewards, terminated, truncated, infos = run.envs.step(
            priority_actions(obs, cfg.priority_margin, run.layout)
        )
        valid = ~reset_step
        crashed = terminated & info_array(infos, "collision", run.config.num_envs, 1.0).astype(bool)
        run.counters.global_step += int(valid.sum())
        if run.end_episodes(
            valid, rewards, terminated, truncated, crashed, infos, epsilon, math.nan
        ):
            run.after_episodes(policy, model, {})
            progress.update(run.counters, run.log.last()["reward"], epsilon, run.log.laps)
        run.check_step_budget()
        reset_step = terminated | truncated
    progress.close()
    return run.finish(policy, model, {})


class _Session:
    """What a run's loop shares with every algorithm: the run directory and its resume state,
    the envs, the counters and budgets, the episode log and the best-model keeper."""

    def __init__(
        self,
        config: TrainConfig,
        out_dir: Path,
        make_env: EnvFactory,
        make_vec: VecFactory | None,
        make_eval_env: EnvFactory | None,
        resume: bool,
        on_evaluation: Callable[[dict[str, Any]], None] | None,
    ) -> None:
        self.config = config
        self.out_dir = out_dir
        self.make_env = make_env
        torch.set_num_threads(config.torch_threads)
        self.saved = load_resume_state(out_dir, config.agent) if resume else None
        if not resume:
            refuse_existing_run(out_dir)
        self.envs = make_vec(config.num_envs) if make_vec is not None else None
        if self.envs is None:
            self.envs = gym.vector.SyncVectorEnv([make_env] * config.num_envs)
        mode = self.envs.metadata.get("autoreset_mode", gym.vector.AutoresetMode.NEXT_STEP)
        if str(getattr(mode, "value", mode)) != gym.vector.AutoresetMode.NEXT_STEP.value:
            raise UserError(f"vector env autoreset mode {mode!r}: expected next-step autoreset")
        self.eval_env = (make_eval_env or make_env)()
        for line in laps_out_of_reach(self.eval_env):  # best.pt would be picked on 0 laps there
            log.warning("evaluation: %s", line)
        self.obs_size = int(np.prod(self.envs.single_observation_space.shape))
        self.layout = layout_of(self.envs, self.obs_size)
        self.n_actions = int(self.envs.single_action_space.n)
        self.budget = Budget(config.episodes, config.max_minutes, config.max_env_steps)
        self.counters = Counters()
        self.best_score = -math.inf
        self.best_lap_rate = 0.0
        if self.saved is not None:
            state = self.saved["training"]
            self.counters.episode = int(state["episode"])
            self.counters.global_step = int(state["global_step"])
            self.counters.elapsed_before_s = float(state["elapsed_s"])
            self.best_score = float(state["best_score"])
            self.best_lap_rate = float(state.get("best_lap_rate", 0.0))  # older runs: none
        self.on_evaluation = on_evaluation
        self.tracker = EpisodeTracker(config.num_envs)
        self.done = self.budget.episodes_done(self.counters)
        self._next_eval_step = self._eval_step_after(self.counters.global_step)

    def check_saved_fits(self, learner: Learner) -> None:
        """A resumed run's saved network must fit these envs (e.g. the same sensor count)."""
        saved = (int(self.saved["obs_size"]), int(self.saved["n_actions"]))
        now = (learner.q_net.obs_size, learner.q_net.n_actions)
        if saved != now:
            raise UserError(
                f"{self.out_dir / 'last.pt'}: the saved run observes {saved[0]} values and has "
                f"{saved[1]} actions, these envs {now[0]} and {now[1]}; resume with the run's own "
                "scenario, or train into another --out"
            )
        saved_layout = layout_from_payload(self.saved, self.out_dir / "last.pt")
        if saved_layout != self.layout:
            raise UserError(
                f"{self.out_dir / 'last.pt'}: the saved run observes {saved_layout}, these "
                f"envs {self.layout}; resume with the run's own scenario, or train into "
                "another --out"
            )

    def open_log(self) -> None:
        """config.json, episodes.csv (rewritten from the saved history) and TensorBoard."""
        write_config_record(self.out_dir, self.config)
        saved = None if self.saved is None else self.saved["training"]["history"]
        resume_step = None if self.saved is None else self.counters.global_step
        self.log = EpisodeLog(self.out_dir, saved, resume_step)
        self.keeper = BestModelKeeper(
            self.out_dir,
            self.eval_env,
            self.config.eval_episodes,
            self.config.confirm_episodes,
            self.config.eval_seed,
            self.log,
            self.best_score,
            self.on_evaluation,
            self.best_lap_rate,
        )

    def reset_envs(self) -> np.ndarray:
        """Reset the training envs (a resumed run re-seeds them past the episodes it did)."""
        obs, _ = self.envs.reset(seed=self.config.seed + 1_000_003 * self.counters.episode)
        self.counters.started = time.perf_counter()
        return obs

    def _eval_step_after(self, step: int) -> int:
        every = self.config.eval_every_steps
        return (step // every + 1) * every

    def end_episodes(
        self,
        valid: np.ndarray,
        rewards: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
        crashed: np.ndarray,
        infos: dict[str, Any],
        epsilon: float,
        loss: float,
    ) -> range:
        """Add this step to the running episodes and log those that ended; returns the
        numbers of the episodes that ended (empty: none)."""
        n = self.config.num_envs
        self.tracker.add(valid, rewards, info_array(infos, "lap_completed", n, False).astype(bool))
        finished = (terminated | truncated) & valid
        first = self.counters.episode + 1
        if not finished.any():
            return range(first, first)
        progress = info_array(infos, "progress", n, math.nan)
        distance = info_array(infos, "distance_m", n, math.nan)
        for i in np.flatnonzero(finished):
            self.counters.episode += 1
            reward, length, lap = self.tracker.pop(i)
            self.log.record(
                {
                    "episode": self.counters.episode,
                    "global_step": self.counters.global_step,
                    "reward": reward,
                    "length": length,
                    "epsilon": round(epsilon, 6),
                    "lap_completed": int(lap),
                    "progress": float(progress[i]),
                    "distance_m": float(distance[i]),
                    "crashed": int(crashed[i]),
                    "loss": loss,
                    "elapsed_s": round(self.counters.elapsed_s(), 3),
                }
            )
            if self.budget.episodes_done(self.counters):
                break
        return range(first, self.counters.episode + 1)

    def after_episodes(
        self, policy: Policy, model: Callable[[], dict[str, Any]], learner_state: dict[str, Any]
    ) -> None:
        """After a step that ended episodes: the periodic evaluation when due, last.pt, and
        whether a budget is spent."""
        if self.counters.global_step >= self._next_eval_step:
            self._evaluate(policy, model, confirm=True)
            self._next_eval_step = self._eval_step_after(self.counters.global_step)
        self.log.flush()
        self._save_last(model, learner_state)
        self.done = self.budget.episodes_done(self.counters) or self.budget.time_is_up(
            self.counters
        )

    def check_step_budget(self) -> None:
        self.done = self.done or self.budget.steps_done(self.counters)

    def _evaluate(self, policy: Policy, model: Callable[[], dict[str, Any]], confirm: bool):
        def payload() -> dict[str, Any]:
            record = model()
            record["train_config"] = to_dict(self.config)
            return record

        c = self.counters
        self.keeper.evaluate(
            policy, payload, c.episode, c.global_step, confirm=confirm, elapsed_s=c.elapsed_s()
        )

    def _save_last(self, model: Callable[[], dict[str, Any]], learner_state: dict[str, Any]):
        save_last(
            self.out_dir, model(), self.config, self.counters, self.keeper.best_score,
            self.keeper.best_lap_rate, self.log.table(), learner_state,
        )  # fmt: skip

    def finish(
        self, policy: Policy, model: Callable[[], dict[str, Any]], learner_state: dict[str, Any]
    ) -> TrainResult:
        """The final evaluation (without confirmation episodes once the time budget is spent:
        the budget counts it), last.pt, and closing everything."""
        self._evaluate(policy, model, confirm=not self.budget.time_is_up(self.counters))
        self._save_last(model, learner_state)
        self.log.close()
        self.envs.close()
        self.keeper.close()
        c = self.counters
        log.info(
            "trained %s for %d episodes, %d steps, %.1f s",
            self.config.agent.algo, c.episode, c.global_step, c.elapsed_s(),
        )  # fmt: skip
        return TrainResult(
            self.out_dir, c.episode, c.global_step, c.elapsed_s(), self.keeper.best_score,
            self.log.rows(),
        )  # fmt: skip


def load_history(path: Path) -> list[dict[str, Any]]:
    """The episode history of a run checkpoint (`last.pt`)."""
    payload = load_checkpoint(Path(path))
    if "training" not in payload:
        raise UserError(f"{path}: a model file, not a run checkpoint (no training history)")
    return rows_from_table(payload["training"]["history"])
