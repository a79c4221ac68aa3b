#!/usr/bin/env python
"""Does training in traffic scale with cores? Env steps/s of 1 and 2 worker processes.

`memphis-sumo train --scenario FILE --num-envs N` (N > 1) steps N traffic envs in N worker
processes, one SUMO each (`scenario.make_traffic_vector_env`). This times that vector env for
N = 1 and N = 2 side by side: both are built (and their warm-up states cached) first, then
timed in alternating rounds of `--seconds` each, with the actions a policy in training takes
(uniformly random by default: epsilon = 1; `--policy priority`: the priority rule's steering).
A step counts the transitions it returns, not the reset steps of next-step autoreset. The
in-process env (a SyncVectorEnv of one: what `--num-envs 1` trains on) is timed in the same
rounds as a reference. Medians over rounds; the load average is printed (the machine may be shared).

    python scripts/bench_traffic_train.py [--scenario scenarios/light_traffic_lanes.toml]
        [--rounds 5] [--seconds 10] [--policy random|priority]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def time_vector(vec, seconds: float, rng: np.random.Generator, policy) -> float:
    """Transitions/s of `vec` over about `seconds` (reset steps not counted)."""
    obs, _ = vec.reset()
    resetting = np.zeros(vec.num_envs, dtype=bool)
    steps = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        obs, _, terminated, truncated, _ = vec.step(policy(obs, rng))
        steps += int((~resetting).sum())
        resetting = terminated | truncated
    return steps / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--scenario", type=Path, default=ROOT / "scenarios" / "light_traffic_lanes.toml"
    )
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--seconds", type=float, default=10.0, help="per run (10)")
    parser.add_argument("--policy", choices=("random", "priority"), default="random")
    args = parser.parse_args()

    from memphis_sumo.agents.priority import priority_actions
    from memphis_sumo.scenario import load_scenario, make_env, make_traffic_vector_env

    scenario = load_scenario(args.scenario)
    probe = make_env(scenario, random_spawn=True)
    n_actions = int(probe.action_space.n)
    n_sensors = probe.config.num_sensors
    probe.close()

    def policy(obs, rng):
        if args.policy == "priority":
            return priority_actions(np.asarray(obs)[:, :n_sensors])
        return rng.integers(0, n_actions, size=len(obs))

    vecs = {
        "in-process": gym.vector.SyncVectorEnv([lambda: make_env(scenario, random_spawn=True)]),
        "1 worker": make_traffic_vector_env(scenario, 1, seed=0, random_spawn=True),
        "2 workers": make_traffic_vector_env(scenario, 2, seed=0, random_spawn=True),
    }
    rates: dict[str, list[float]] = {k: [] for k in vecs}
    print(f"scenario {scenario.name}, {args.policy} actions, {os.cpu_count()} CPUs")
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    try:
        for vec in vecs.values():  # warm-up states cached, first episodes run
            time_vector(vec, 1.0, np.random.default_rng(0), policy)
        keys = list(vecs)
        for r in range(args.rounds):
            rng = np.random.default_rng(r)
            for key in keys if r % 2 == 0 else keys[::-1]:  # alternating order
                rates[key].append(time_vector(vecs[key], args.seconds, rng, policy))
            print(f"round {r + 1}: " + ", ".join(f"{k} {v[-1]:.0f}" for k, v in rates.items()))
    finally:
        for vec in vecs.values():
            vec.close()
    med = {k: statistics.median(v) for k, v in rates.items()}
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    for k, v in med.items():
        print(f"{k:>10} env steps/s : {v:.0f}  (median of {args.rounds})")
    print(f"2 workers / 1 worker    : {med['2 workers'] / med['1 worker']:.2f}x")
    print(f"2 workers / in-process  : {med['2 workers'] / med['in-process']:.2f}x")


if __name__ == "__main__":
    main()
