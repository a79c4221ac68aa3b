"""Training throughput: our DQN loop vs Stable-Baselines3's DQN, side by side in one run.

Both train on the same env (MemphisTrack-v0, random spawns) with the same settings: the paper's
network 7-64-64-3, replay 3000, learning starts 500, batch 128, gamma 0.97, one gradient step
per env step, target sync every 500 steps, epsilon decayed linearly, one torch thread. The
figure is env steps per second including the updates (and, for ours, the per-episode atomic
checkpoint and CSV/TensorBoard logging). Usage:

    python scripts/bench_train.py [--steps 20000] [--repeats 1]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import torch


def bench_ours(steps: int, seed: int) -> float:
    from memphis_sumo.agents.algorithms import make_config
    from memphis_sumo.agents.train import TrainConfig, train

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
    parser.add_argument("--repeats", type=int, default=1, help="alternating measurements each")
    args = parser.parse_args()
    torch.set_num_threads(1)
    import memphis_sumo  # noqa: F401  (registers the env)

    gym.make("MemphisTrack-v0").close()  # build/cache the track and compile kernels first
    ours, sb3 = [], []
    for r in range(args.repeats):
        ours.append(bench_ours(args.steps, seed=r))
        sb3.append(bench_sb3(args.steps, seed=r))
        print(f"repeat {r}: ours {ours[-1]:8.0f} steps/s   SB3 DQN {sb3[-1]:8.0f} steps/s")
    best_ours, best_sb3 = max(ours), max(sb3)
    print(f"{'':10}{'env steps/s (incl. updates)':>30}")
    print(f"{'ours':10}{best_ours:>30.0f}")
    print(f"{'SB3 DQN':10}{best_sb3:>30.0f}")
    print(
        f"ratio ours / SB3: {best_ours / best_sb3:.2f}x  ({args.steps} steps, batch 128, "
        f"train every step, torch threads 1)"
    )


if __name__ == "__main__":
    main()
