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

import csv
import json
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

from memphis_sumo.agents.algorithms import (
    AgentConfig,
    bootstrap_network,
    epsilon_at,
    make_optimizer,
    select_actions,
    update,
)
from memphis_sumo.agents.buffer import ReplayBuffer, batch_from_arrays
from memphis_sumo.agents.checkpoint import (
    config_from_payload,
    load_checkpoint,
    model_payload,
    save_checkpoint,
)
from memphis_sumo.agents.evaluate import (
    EpisodeResult,
    batched_twin,
    evaluate_batched,
    evaluate_policy,
    score,
    summarise,
)
from memphis_sumo.agents.networks import NumpyActor, QNetwork
from memphis_sumo.agents.priority import priority_actions
from memphis_sumo.atomic import atomic_write_bytes
from memphis_sumo.config import to_dict
from memphis_sumo.errors import UserError

log = logging.getLogger(__name__)

CSV_FIELDS = (
    "episode",
    "global_step",
    "reward",
    "length",
    "epsilon",
    "lap_completed",
    "progress",
    "distance_m",
    "crashed",
    "loss",
    "elapsed_s",
)

EVAL_BATCH = 100  # most cars per batched evaluation round (more episodes: several rounds)

EnvFactory = Callable[[], gym.Env]
VecFactory = Callable[[int], gym.vector.VectorEnv]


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
    env_id: str = "MemphisTrack-v0"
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
    (e.g. to report to a sweep scheduler).
    """
    config.validate()
    cfg = config.agent
    flags = cfg.flags
    out_dir = Path(out_dir)
    torch.set_num_threads(config.torch_threads)

    # ---- a run directory holds one run: resume it, or refuse to overwrite it ----------------
    if resume:
        state = _load_resume_state(out_dir, config)
    elif (out_dir / "last.pt").exists():
        raise UserError(f"{out_dir}: already holds a run (last.pt); use --resume or another --out")

    # ---- envs: a vector env for training, a single env for greedy evaluation --------------
    if make_vec is not None:
        envs = make_vec(config.num_envs)
    else:
        envs = gym.vector.SyncVectorEnv([make_env] * config.num_envs)
    mode = envs.metadata.get("autoreset_mode", gym.vector.AutoresetMode.NEXT_STEP)
    if str(getattr(mode, "value", mode)) != gym.vector.AutoresetMode.NEXT_STEP.value:
        raise UserError(f"vector env autoreset mode {mode!r}: expected next-step autoreset")
    eval_env = (make_eval_env or make_env)()
    # the same evaluation, all episodes side by side, where the eval env is the plain track env
    eval_vecs: dict[int, gym.vector.VectorEnv | None] = {}  # by number of cars; None: no twin
    obs_size = int(np.prod(envs.single_observation_space.shape))
    n_actions = int(envs.single_action_space.n)

    # ---- agent: online + target network, optimizer, replay memory, RNGs -------------------
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    q_net = QNetwork(obs_size, n_actions, cfg.hidden_sizes, cfg.input_transform)
    target_net = QNetwork(obs_size, n_actions, cfg.hidden_sizes, cfg.input_transform)
    target_net.load_state_dict(q_net.state_dict())
    target_net.requires_grad_(False)
    bootstrap_net = bootstrap_network(flags, q_net, target_net)
    actor = NumpyActor(q_net)
    optimizer = make_optimizer(q_net, cfg.learning_rate)
    buffer = ReplayBuffer(cfg.buffer_capacity, obs_size, seed=config.seed + 1)

    episode, global_step, elapsed_before = 0, 0, 0.0
    best_score, history = -math.inf, []
    if resume:
        q_net.load_state_dict(state["q_network"])
        target_net.load_state_dict(state["training"]["target_network"])
        optimizer.load_state_dict(state["training"]["optimizer"])
        buffer.load_state_dict(state["training"]["buffer"])
        tr = state["training"]
        episode, global_step = int(tr["episode"]), int(tr["global_step"])
        elapsed_before, best_score = float(tr["elapsed_s"]), float(tr["best_score"])
        history = history_from_tensor(tr["history"])
        rng.bit_generator.state = tr["rng_numpy"]
        torch.set_rng_state(tr["rng_torch"])
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(
        out_dir / "config.json", json.dumps(_config_record(config), indent=2).encode()
    )

    # ---- logs: CSV rewritten from the saved history (so a resume never duplicates rows) ----
    csv_file = (out_dir / "episodes.csv").open("w", newline="")
    csv_writer = csv.DictWriter(csv_file, fieldnames=CSV_FIELDS)
    csv_writer.writeheader()
    csv_writer.writerows(history)
    csv_file.flush()
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(out_dir / "tb"), purge_step=global_step if resume else None)

    def save_last() -> None:
        payload = model_payload(cfg, None if cfg.algo == "priority" else q_net, obs_size)
        payload["train_config"] = to_dict(config)
        payload["training"] = {
            "target_network": target_net.state_dict(),
            "optimizer": optimizer.state_dict(),
            "buffer": buffer.state_dict(),
            "episode": episode,
            "global_step": global_step,
            "elapsed_s": elapsed_before + (time.perf_counter() - start),
            "best_score": best_score,
            "history": torch.from_numpy(history_array.rows()),
            "rng_numpy": rng.bit_generator.state,
            "rng_torch": torch.get_rng_state(),
        }
        save_checkpoint(out_dir / "last.pt", payload)

    def run_evaluation(policy, episodes: int, first_seed: int) -> list[EpisodeResult]:
        cars = min(episodes, EVAL_BATCH)
        if cars not in eval_vecs:
            eval_vecs[cars] = batched_twin(eval_env, cars)
        vec = eval_vecs[cars]
        if vec is None:  # e.g. a traffic env: one episode after another
            return evaluate_policy(policy, eval_env, episodes, first_seed)
        return evaluate_batched(policy, vec, episodes, first_seed)

    def evaluate_and_keep_best() -> None:
        nonlocal best_score
        if config.eval_episodes == 0:
            return
        policy = _acting_policy(q_net, cfg)
        results = run_evaluation(policy, config.eval_episodes, config.eval_seed)
        summary = summarise(results)
        writer.add_scalar("eval/lap_completion_rate", summary["lap_completion_rate"], global_step)
        writer.add_scalar("eval/mean_progress", summary["mean_progress"], global_step)
        writer.add_scalar("eval/mean_reward", summary["mean_reward"], global_step)
        if on_evaluation is not None:
            report = {k: v for k, v in summary.items() if k != "per_episode"}
            on_evaluation(
                {**report, "episode": episode, "global_step": global_step, "score": score(summary)}
            )
        has_best = (out_dir / "best.pt").exists()
        if config.confirm_episodes > 0 and (score(summary) > best_score or not has_best):
            # a candidate for best.pt: the best of many 20-episode scores is an optimistic
            # estimate, so it must hold up on more (fresh) episodes before it replaces the best
            results += run_evaluation(
                policy, config.confirm_episodes, config.eval_seed + config.eval_episodes
            )
            summary = summarise(results)
            writer.add_scalar(
                "eval/confirmed_lap_completion_rate", summary["lap_completion_rate"], global_step
            )
        now = score(summary)
        if now > best_score or not has_best:
            best_score = max(best_score, now)
            payload = model_payload(cfg, None if cfg.algo == "priority" else q_net, obs_size)
            payload["train_config"] = to_dict(config)
            payload["eval"] = {k: v for k, v in summary.items() if k != "per_episode"}
            payload["eval"]["episode"] = episode
            payload["eval"]["global_step"] = global_step
            save_checkpoint(out_dir / "best.pt", payload)

    # ---- per-env episode accumulators ------------------------------------------------------
    n = config.num_envs
    ep_return = np.zeros(n)
    ep_length = np.zeros(n, dtype=np.int64)
    ep_lap = np.zeros(n, dtype=bool)
    reset_step = np.zeros(n, dtype=bool)  # next-step autoreset: this step only resets the env
    last_loss = math.nan
    steps_owed = 0  # env steps since the last update (train_frequency)

    reset_seed = config.seed + 1_000_003 * episode
    obs, _ = envs.reset(seed=reset_seed)
    start = time.perf_counter()
    bar_steps, bar_time = global_step, start
    budget_s = math.inf if config.max_minutes is None else config.max_minutes * 60.0
    step_budget = config.max_env_steps
    from tqdm.auto import tqdm

    bar = tqdm(
        total=config.episodes if config.max_minutes is None else None,  # time-bounded: a count
        initial=episode,
        desc=f"train {cfg.algo}",
        unit="ep",
        disable=not progress_bar,
        mininterval=1.0,
    )
    laps_total = sum(int(row["lap_completed"]) for row in history)
    history_array = _Rows(len(CSV_FIELDS))
    for row in history:
        history_array.append([row[k] for k in CSV_FIELDS])
    next_eval_step = (global_step // config.eval_every_steps + 1) * config.eval_every_steps
    done_training = episode >= config.episodes
    while not done_training:
        # -- act: epsilon-greedy on Q (+ priority factor), or the rule alone ----------------
        epsilon = epsilon_at(cfg, episode, global_step)
        if cfg.algo == "priority":
            actions = priority_actions(obs, cfg.priority_margin)
        else:
            q_values = actor(obs)  # numpy forward pass on views of q_net's weights
            actions = select_actions(q_values, obs, epsilon, rng, cfg)

        next_obs, rewards, terminated, truncated, infos = envs.step(actions)

        # -- store the real transitions (not the reset steps of next-step autoreset) --------
        # Only a crash ends the return; an episode that ends on a completed lap (end_on_lap)
        # is stored as truncated, so its value bootstraps like a time limit.
        valid = ~reset_step
        n_valid = int(valid.sum())
        crashed = terminated & _info_array(infos, "collision", n, 1.0).astype(bool)
        cut = truncated | (terminated & ~crashed)
        if n_valid and cfg.algo != "priority":
            transitions = (
                obs[valid],
                actions[valid],
                rewards[valid],
                next_obs[valid],
                crashed[valid],
                cut[valid],
            )
            if flags.replay:
                buffer.add(*transitions)
            else:  # vanilla NN: learn online from this step's transitions
                online_batch = batch_from_arrays(*transitions)
                last_loss = update(
                    q_net,
                    q_net,
                    optimizer,
                    online_batch,
                    gamma=cfg.gamma,
                    double_q=False,
                    loss=cfg.loss,
                    max_grad_norm=cfg.max_grad_norm,
                )
        global_step += n_valid

        # -- learn from replay every `train_frequency` env steps ------------------------------
        if flags.replay and cfg.algo != "priority" and len(buffer) >= cfg.learning_starts:
            steps_owed += n_valid
            while steps_owed >= cfg.train_frequency:
                steps_owed -= cfg.train_frequency
                for _ in range(cfg.gradient_steps):
                    last_loss = update(
                        q_net,
                        bootstrap_net,
                        optimizer,
                        buffer.sample(cfg.batch_size),
                        gamma=cfg.gamma,
                        double_q=flags.double_q,
                        loss=cfg.loss,
                        max_grad_norm=cfg.max_grad_norm,
                    )
        if (
            flags.target_network
            and cfg.target_sync_unit == "step"
            and global_step // cfg.target_sync_interval
            != (global_step - n_valid) // cfg.target_sync_interval
        ):
            target_net.load_state_dict(q_net.state_dict())

        # -- episode bookkeeping ----------------------------------------------------------------
        ep_return[valid] += rewards[valid]
        ep_length[valid] += 1
        ep_lap[valid] |= _info_array(infos, "lap_completed", n, False).astype(bool)[valid]
        finished = (terminated | truncated) & valid
        if finished.any():
            progress = _info_array(infos, "progress", n, math.nan)
            distance = _info_array(infos, "distance_m", n, math.nan)
            loss_value = float(last_loss) if not isinstance(last_loss, float) else last_loss
            for i in np.flatnonzero(finished):
                episode += 1
                row = {
                    "episode": episode,
                    "global_step": global_step,
                    "reward": float(ep_return[i]),
                    "length": int(ep_length[i]),
                    "epsilon": round(epsilon, 6),
                    "lap_completed": int(ep_lap[i]),
                    "progress": float(progress[i]),
                    "distance_m": float(distance[i]),
                    "crashed": int(crashed[i]),
                    "loss": loss_value,
                    "elapsed_s": round(elapsed_before + time.perf_counter() - start, 3),
                }
                history.append(row)
                history_array.append([row[k] for k in CSV_FIELDS])
                csv_writer.writerow(row)
                for key in ("reward", "length", "progress", "lap_completed", "epsilon"):
                    writer.add_scalar(f"episode/{key}", row[key], global_step)
                if not math.isnan(loss_value):
                    writer.add_scalar("train/loss", loss_value, global_step)
                laps_total += row["lap_completed"]
                ep_return[i], ep_length[i], ep_lap[i] = 0.0, 0, False
                if (
                    flags.target_network
                    and cfg.target_sync_unit == "episode"
                    and episode % cfg.target_sync_interval == 0
                ):
                    target_net.load_state_dict(q_net.state_dict())
                if episode >= config.episodes:
                    break
            if global_step >= next_eval_step:
                evaluate_and_keep_best()
                next_eval_step = (
                    global_step // config.eval_every_steps + 1
                ) * config.eval_every_steps
            csv_file.flush()
            save_last()
            now = time.perf_counter()
            bar.update(episode - bar.n)
            bar.set_postfix(
                reward=f"{history[-1]['reward']:.0f}",
                eps=f"{epsilon:.3f}",
                laps=laps_total,
                sps=f"{(global_step - bar_steps) / max(now - bar_time, 1e-9):.0f}",
                refresh=False,
            )
            bar_steps, bar_time = global_step, now
            elapsed = elapsed_before + now - start
            done_training = episode >= config.episodes or elapsed >= budget_s
        if step_budget is not None and global_step >= step_budget:
            done_training = True
        reset_step = terminated | truncated
        obs = next_obs

    bar.close()
    evaluate_and_keep_best()
    elapsed = elapsed_before + time.perf_counter() - start
    save_last()
    csv_file.close()
    writer.close()
    envs.close()
    eval_env.close()
    for vec in eval_vecs.values():
        if vec is not None:
            vec.close()
    log.info(
        "trained %s for %d episodes, %d steps, %.1f s", cfg.algo, episode, global_step, elapsed
    )
    return TrainResult(out_dir, episode, global_step, elapsed, best_score, history)


INT_FIELDS = {"episode", "global_step", "length", "lap_completed", "crashed"}


class _Rows:
    """A growing float64 table (the episode history), cheap to snapshot into a checkpoint."""

    def __init__(self, width: int) -> None:
        self.data = np.zeros((256, width))
        self.n = 0

    def append(self, values: list[float]) -> None:
        if self.n == len(self.data):
            self.data = np.concatenate([self.data, np.zeros_like(self.data)])
        self.data[self.n] = values
        self.n += 1

    def rows(self) -> np.ndarray:
        return self.data[: self.n].copy()


def history_from_tensor(table: torch.Tensor) -> list[dict[str, Any]]:
    """Episode rows (CSV_FIELDS) from the `(episodes, fields)` table saved in last.pt."""
    rows = []
    for values in table.tolist():
        row = dict(zip(CSV_FIELDS, values, strict=True))
        for key in INT_FIELDS:
            row[key] = int(row[key])
        rows.append(row)
    return rows


def load_history(path: Path) -> list[dict[str, Any]]:
    """The episode history of a run checkpoint (`last.pt`)."""
    from memphis_sumo.agents.checkpoint import load_checkpoint

    payload = load_checkpoint(Path(path))
    if "training" not in payload:
        raise UserError(f"{path}: a model file, not a run checkpoint (no training history)")
    return history_from_tensor(payload["training"]["history"])


def _acting_policy(q_net: QNetwork, cfg: AgentConfig):
    """The greedy policy of the net being trained (or the rule, for `priority`)."""
    from memphis_sumo.agents.algorithms import GreedyPolicy
    from memphis_sumo.agents.priority import PriorityPolicy

    if cfg.algo == "priority":
        return PriorityPolicy(q_net.obs_size, cfg.priority_margin)
    policy = GreedyPolicy(q_net, cfg)
    return policy


def _info_array(infos: dict[str, Any], key: str, n: int, default: float) -> np.ndarray:
    """A per-env array from vector-env infos (`default` where an env did not report `key`)."""
    if key not in infos:
        return np.full(n, default, dtype=np.float64)
    values = np.asarray(infos[key], dtype=np.float64)
    mask = np.asarray(infos.get(f"_{key}", np.ones(n, dtype=bool)), dtype=bool)
    return np.where(mask, values, default)


def _config_record(config: TrainConfig) -> dict[str, Any]:
    """The resolved config as saved in config.json (with the algorithm's flags spelled out)."""
    record = to_dict(config)
    record["agent"]["flags"] = config.agent.flags._asdict()
    return record


def _load_resume_state(out_dir: Path, config: TrainConfig) -> dict[str, Any]:
    """`last.pt` of `out_dir`, checked to belong to the same algorithm and agent config."""
    path = out_dir / "last.pt"
    if not path.exists():
        raise UserError(f"{path}: nothing to resume (no checkpoint in {out_dir})")
    payload = load_checkpoint(path)
    if "training" not in payload:
        raise UserError(f"{path}: a model file, not a run checkpoint (no training state)")
    saved = config_from_payload(payload, path)
    if saved != config.agent:
        diff = [
            f"{k}={getattr(saved, k)!r} (now {getattr(config.agent, k)!r})"
            for k in to_dict(saved)
            if getattr(saved, k) != getattr(config.agent, k)
        ]
        raise UserError(f"{path}: saved run has a different agent config: {', '.join(diff[:3])}")
    return payload
