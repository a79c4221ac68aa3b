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
shared, so absolute rates drift) and reported as median and range over the rounds.
"""

from __future__ import annotations

import argparse
import functools
import statistics
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import torch


def bench_ours(steps: int, seed: int, torch_update: bool = False) -> float:
    """Our training loop's env steps/s; `torch_update`: with the torch reference update."""
    import memphis_sumo.agents.train as train_module
    from memphis_sumo.agents.algorithms import make_config, make_optimizer
    from memphis_sumo.agents.train import TrainConfig, train

    # the loop calls make_optimizer(net, lr); a torch Adam makes `update` take the torch path
    train_module.make_optimizer = functools.partial(make_optimizer, fast=not torch_update)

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
        start = time.perf_counter()
        result = train(
            config,
            Path(tmp) / "run",
            lambda: gym.make("MemphisTrack-v0", random_spawn=True),
            progress_bar=False,
        )
        elapsed = time.perf_counter() - start
    train_module.make_optimizer = make_optimizer
    return result.global_step / elapsed


def bench_sb3(steps: int, seed: int) -> float:
    from stable_baselines3 import DQN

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
    start = time.perf_counter()
    model.learn(total_timesteps=steps)
    elapsed = time.perf_counter() - start
    env.close()
    return steps / elapsed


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
    ours, sb3, ratios, ref = [], [], [], []
    for r in range(args.rounds):
        # alternate which runs first, so a load change on the shared machine hits both alike
        if r % 2 == 0:
            a = bench_ours(args.steps, seed=r)
            b = bench_sb3(args.steps, seed=r)
        else:
            b = bench_sb3(args.steps, seed=r)
            a = bench_ours(args.steps, seed=r)
        ours.append(a)
        sb3.append(b)
        ratios.append(a / b)
        line = f"round {r}: ours {a:7.0f} steps/s   SB3 DQN {b:7.0f} steps/s   ratio {a / b:.2f}x"
        if args.torch_update:
            ref.append(bench_ours(args.steps, seed=r, torch_update=True))
            line += f"   ours with the torch update {ref[-1]:7.0f} steps/s"
        print(line, flush=True)

    def spread(values: list[float], fmt: str) -> str:
        return (
            f"median {format(statistics.median(values), fmt)}  "
            f"(range {format(min(values), fmt)} - {format(max(values), fmt)})"
        )

    print(f"ours     env steps/s (incl. updates): {spread(ours, '.0f')}")
    print(f"SB3 DQN  env steps/s (incl. updates): {spread(sb3, '.0f')}")
    if ref:
        print(f"ours, torch update (reference):       {spread(ref, '.0f')}")
    print(
        f"ratio ours / SB3 per round: {spread(ratios, '.2f')}  ({args.rounds} rounds of "
        f"{args.steps} steps, batch 128, train every step, torch threads 1)"
    )


if __name__ == "__main__":
    main()
