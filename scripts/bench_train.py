"""Training throughput: our DQN loop vs Stable-Baselines3's DQN, side by side in one run.

Both train on the same env (MemphisTrack-v0, random spawns) with the same settings: the paper's
network 7-64-64-3, replay 3000, learning starts 500, batch 128, gamma 0.97, one gradient step
per env step, target sync every 500 steps, epsilon decayed linearly, one torch thread. The
figure is env steps per second including the updates (and, for ours, the per-episode atomic
checkpoint and CSV/TensorBoard logging; SB3's excludes building the model). Ours uses its
default update (`fast_update.py`); `--torch-update` adds a run with the torch reference
update (autograd + torch's Adam) per round. Usage:

    python scripts/bench_train.py [--steps 20000] [--rounds 3] [--torch-update]

Each round runs both, in alternating order; the ratio is taken per round (the machine may be
shared, so absolute rates drift) and reported as median and range over the rounds, per
wall-clock second and per CPU second of the process (the latter is less sensitive to other
processes taking the cores; both run single-threaded).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

import gymnasium as gym
import torch


class Rate(NamedTuple):
    """Env steps per second of wall-clock time and of this process's CPU time."""

    wall: float
    cpu: float


def _rate(steps: int, wall_start: float, cpu_start: float) -> Rate:
    return Rate(
        steps / (time.perf_counter() - wall_start), steps / (time.process_time() - cpu_start)
    )


def bench_ours(steps: int, seed: int, torch_update: bool = False) -> Rate:
    """Our training loop's env steps/s; `torch_update`: with the torch reference update."""
    import memphis_sumo.agents.algorithms as algorithms
    from memphis_sumo.agents.algorithms import make_config
    from memphis_sumo.agents.train import TrainConfig, train

    # make_optimizer's default: a torch Adam (not FlatAdam) makes `update` take the torch path
    algorithms.FAST_UPDATE = not torch_update

    config = TrainConfig(
        agent=make_config(
            "dqn",
            "paper",
            train_frequency=1,
            target_sync_interval=500,
            target_sync_unit="step",
            epsilon_start=1.0,
            epsilon_end=0.05,
            epsilon_decay_steps=steps // 2,
        ),
        seed=seed,
        episodes=10**9,
        max_env_steps=steps,
        eval_episodes=0,
    )
    with tempfile.TemporaryDirectory() as tmp:
        wall, cpu = time.perf_counter(), time.process_time()
        result = train(
            config,
            Path(tmp) / "run",
            lambda: gym.make("MemphisTrack-v0", random_spawn=True),
            progress_bar=False,
        )
        rate = _rate(result.global_step, wall, cpu)
    algorithms.FAST_UPDATE = True
    return rate


def bench_sb3(steps: int, seed: int) -> Rate:
    from stable_baselines3 import DQN
    from stable_baselines3.common.logger import Logger

    env = gym.make("MemphisTrack-v0", random_spawn=True)
    model = DQN(
        "MlpPolicy",
        env,
        learning_rate=1e-3,
        buffer_size=3000,
        learning_starts=500,
        batch_size=128,
        gamma=0.97,
        train_freq=1,
        gradient_steps=1,
        target_update_interval=500,
        exploration_fraction=0.5,
        exploration_initial_eps=1.0,
        exploration_final_eps=0.05,
        policy_kwargs={"net_arch": [64, 64]},
        seed=seed,
        device="cpu",
        verbose=0,
    )
    # SB3's default logger makes a folder in the temp directory per model: log nowhere
    model.set_logger(Logger(folder=None, output_formats=[]))
    wall, cpu = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=steps)
    rate = _rate(steps, wall, cpu)
    env.close()
    return rate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000, help="env steps per measurement")
    parser.add_argument("--rounds", type=int, default=3, help="rounds (one run of each per round)")
    parser.add_argument(
        "--torch-update",
        action="store_true",
        help="also run ours with the torch reference update (autograd + torch Adam)",
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    import memphis_sumo  # noqa: F401  (registers the env)

    gym.make("MemphisTrack-v0").close()  # build/cache the track and compile kernels first
    bench_ours(600, seed=0)  # warm-up: numba kernels compiled or loaded from cache, imports done
    bench_sb3(600, seed=0)
    if args.torch_update:
        bench_ours(600, seed=0, torch_update=True)
    ours: list[Rate] = []
    sb3: list[Rate] = []
    ref: list[Rate] = []
    for r in range(args.rounds):
        # alternate which runs first, so a load change on the shared machine hits both alike
        if r % 2 == 0:
            ours.append(bench_ours(args.steps, seed=r))
            sb3.append(bench_sb3(args.steps, seed=r))
        else:
            sb3.append(bench_sb3(args.steps, seed=r))
            ours.append(bench_ours(args.steps, seed=r))
        line = (
            f"round {r}: ours {ours[-1].wall:6.0f} steps/s ({ours[-1].cpu:6.0f} per CPU s)   "
            f"SB3 DQN {sb3[-1].wall:6.0f} ({sb3[-1].cpu:6.0f})   "
            f"ratio {ours[-1].wall / sb3[-1].wall:.2f}x ({ours[-1].cpu / sb3[-1].cpu:.2f}x)"
        )
        if args.torch_update:
            ref.append(bench_ours(args.steps, seed=r, torch_update=True))
            line += f"   ours, torch update {ref[-1].wall:6.0f} ({ref[-1].cpu:6.0f})"
        print(line, flush=True)

    def spread(values: list[float], fmt: str) -> str:
        return (
            f"median {format(statistics.median(values), fmt)}  "
            f"(range {format(min(values), fmt)} - {format(max(values), fmt)})"
        )

    rows = [("ours", ours), ("SB3 DQN", sb3)] + ([("ours, torch update", ref)] if ref else [])
    for clock in ("wall", "cpu"):
        unit = "wall-clock s" if clock == "wall" else "CPU s of the process"
        print(f"env steps per {unit} (incl. updates):")
        for name, rates in rows:
            print(f"  {name:20s} {spread([getattr(x, clock) for x in rates], '.0f')}")
        ratios = [getattr(a, clock) / getattr(b, clock) for a, b in zip(ours, sb3, strict=True)]
        print(f"  {'ratio ours / SB3':20s} {spread(ratios, '.2f')}  (per round)")
    print(
        f"({args.rounds} rounds of {args.steps} steps, batch 128, train every step, "
        f"torch threads 1)"
    )


if __name__ == "__main__":
    main()
