#!/usr/bin/env python
"""Does training in traffic scale with cores? Env steps/s of 1 and 2 envs, in and out of process.

`memphis-sumo train --scenario FILE --num-envs N` (N > 1) steps N traffic envs, one SUMO each:
env 0 in the training process and the others in N - 1 worker processes
(`scenario.make_traffic_vector_env`); "2 envs, 1 in-process" times that for N = 2, from a
process of its own (so that its env 0 gets that process's libsumo). The vector env with every
env in a worker (`local_first=False`) is timed for N = 1 and N = 2 side by side as well: all
are built (and their warm-up states cached) first, then
timed in alternating rounds of `--seconds` each, with the actions a policy in training takes
(uniformly random by default: epsilon = 1; `--policy priority`: the priority rule's steering).
A step counts the transitions it returns, not the reset steps of next-step autoreset. Both
worker counts are also timed with workers that block at once for their next command
(`spin_s=0`) instead of polling for it first (`traffic_vector.WORKER_SPIN_S`). The
in-process env (a SyncVectorEnv of one: what `--num-envs 1` trains on) is timed in the same
rounds as a reference, and so are two in-process envs in two processes that never talk to each
other: their summed rate over one in-process env is what the machine's cores give two SUMOs at
all, the ceiling of any worker scheme (a VM's vCPUs may share a physical core or its caches),
and the in-process env once more while a bare Python loop keeps the other core busy (what a
busy sibling vCPU alone costs a SUMO step).
Medians over rounds; the load average is printed (the machine may be shared).

`--learner` puts a DQN learner (tuned profile) between the steps, as training does (in
"2 envs, 1 in-process" too; "2 independent" times env steps only):
it acts, stores and learns every step, and the 2-worker env is also timed with the learner
learning while the workers step (`step_async`, learn, `step_wait`: what the training loop
could do; today it learns between steps, the workers idle).

    python scripts/bench_traffic_train.py [--scenario scenarios/light_traffic_lanes.toml]
        [--rounds 5] [--seconds 10] [--policy random|priority] [--learner]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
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


def make_policy(kind: str, n_actions: int, n_sensors: int):
    """The actions of a policy in training: uniformly random, or the priority rule's steering."""
    from memphis_sumo.agents.priority import priority_actions

    def policy(obs, rng):
        if kind == "priority":
            return priority_actions(np.asarray(obs)[:, :n_sensors])
        return rng.integers(0, n_actions, size=len(obs))

    return policy


def make_learner(obs_size: int, n_actions: int):
    """The DQN learner of `--learner` (tuned profile, one torch thread, learning at once)."""
    import torch

    from memphis_sumo.agents.algorithms import make_config
    from memphis_sumo.agents.learner import Learner

    torch.set_num_threads(1)
    config = make_config("dqn", "tuned", traffic=True, learning_starts=0)
    return Learner(config, obs_size, n_actions, seed=0)


def _timer_loop(
    conn, scenario: str, policy_args: tuple[str, int, int], num_envs: int, learner: bool
) -> None:
    """A process that times its own vector env on request ((seconds, seed) -> steps/s): one
    env in this process, or `num_envs` from `make_traffic_vector_env` (env 0 here, the rest
    in workers), with a learner between steps if `learner`. Its own process, so that its env 0
    holds this process's libsumo."""
    from memphis_sumo.scenario import load_scenario, make_env, make_traffic_vector_env

    loaded = load_scenario(Path(scenario))
    if num_envs == 1:
        vec = gym.vector.SyncVectorEnv([lambda: make_env(loaded, random_spawn=True)])
    else:
        vec = make_traffic_vector_env(loaded, num_envs, seed=0, random_spawn=True)
    policy = make_policy(*policy_args)
    time_vector(vec, 1.0, np.random.default_rng(0), policy)  # warm-up
    agent = None
    if learner:
        agent = make_learner(int(vec.single_observation_space.shape[0]), policy_args[1])
    conn.send("ready")
    while (request := conn.recv()) is not None:
        seconds, seed = request
        if agent is not None:
            conn.send(time_learning(vec, seconds, agent))
        else:
            conn.send(time_vector(vec, seconds, np.random.default_rng(seed), policy))
    vec.close()


class RemoteTimers:
    """Processes that each time their own vector env (`_timer_loop`), at the same time; no IPC
    between them while they run. `rate()` is their summed env steps/s."""

    def __init__(
        self,
        scenario: Path,
        policy_args: tuple[str, int, int],
        num_envs: list[int],
        learner: bool = False,
    ) -> None:
        ctx = mp.get_context("spawn")
        self.conns, self.procs = [], []
        for n in num_envs:
            parent, child = ctx.Pipe()
            args = (child, str(scenario), policy_args, n, learner)
            proc = ctx.Process(target=_timer_loop, args=args)
            proc.start()
            self.conns.append(parent)
            self.procs.append(proc)
        for conn in self.conns:
            conn.recv()

    def rate(self, seconds: float, seed: int) -> float:
        for k, conn in enumerate(self.conns):
            conn.send((seconds, seed + k))
        return sum(conn.recv() for conn in self.conns)

    def close(self) -> None:
        for conn, proc in zip(self.conns, self.procs, strict=True):
            conn.send(None)
            proc.join()


def beside_busy_loop(timed):
    """`timed()` while another process spins in a bare Python loop (on the other core)."""
    import subprocess
    import sys

    spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.2)
        return timed()
    finally:
        spinner.kill()
        spinner.wait()


def time_learning(vec, seconds: float, learner, overlap: bool = False) -> float:
    """Transitions/s with `learner` acting, storing and learning every step (epsilon 1, as
    early in training); `overlap`: it learns while the workers step."""
    obs, _ = vec.reset()
    resetting = np.zeros(vec.num_envs, dtype=bool)
    steps = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        actions = learner.act(obs, 1.0)
        if overlap:
            vec.step_async(actions)
            learner.learn(int((~resetting).sum()))
            next_obs, rewards, terminated, truncated, _ = vec.step_wait()
        else:
            next_obs, rewards, terminated, truncated, _ = vec.step(actions)
        valid = ~resetting
        learner.store(obs[valid], actions[valid], rewards[valid], next_obs[valid],
                      terminated[valid], truncated[valid])  # fmt: skip
        if not overlap:
            learner.learn(int(valid.sum()))
        steps += int(valid.sum())
        resetting = terminated | truncated
        obs = next_obs
    return steps / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--scenario", type=Path, default=ROOT / "scenarios" / "light_traffic_lanes.toml"
    )
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--seconds", type=float, default=10.0, help="per run (10)")
    parser.add_argument("--policy", choices=("random", "priority"), default="random")
    parser.add_argument("--learner", action="store_true", help="a DQN learner between steps")
    args = parser.parse_args()

    from memphis_sumo.scenario import load_scenario, make_env, make_traffic_vector_env

    scenario = load_scenario(args.scenario)
    probe = make_env(scenario, random_spawn=True)
    n_actions = int(probe.action_space.n)
    n_sensors = probe.config.num_sensors
    obs_size = int(probe.observation_space.shape[0])
    probe.close()

    workers_only = {"local_first": False, "random_spawn": True}
    policy_args = (args.policy, n_actions, n_sensors)
    policy = make_policy(*policy_args)
    vecs = {
        "in-process": gym.vector.SyncVectorEnv([lambda: make_env(scenario, random_spawn=True)]),
        "1 worker": make_traffic_vector_env(scenario, 1, seed=0, **workers_only),
        "2 workers": make_traffic_vector_env(scenario, 2, seed=0, **workers_only),
        # workers that block at once for their next command, as before they polled first
        "1 worker, blocking": make_traffic_vector_env(
            scenario, 1, seed=0, spin_s=0.0, **workers_only
        ),
        "2 workers, blocking": make_traffic_vector_env(
            scenario, 2, seed=0, spin_s=0.0, **workers_only
        ),
    }
    timers = {k: (lambda vec, rng: time_vector(vec, args.seconds, rng, policy)) for k in vecs}
    if args.learner:
        learner = make_learner(obs_size, n_actions)
        timers = {k: (lambda vec, rng: time_learning(vec, args.seconds, learner)) for k in vecs}
        vecs["2 workers, overlapped"] = vecs["2 workers"]
        timers["2 workers, overlapped"] = lambda vec, rng: time_learning(
            vec, args.seconds, learner, overlap=True
        )
    # the in-process env again with the other core kept busy by a bare Python loop: how much a
    # busy sibling vCPU alone slows a SUMO step (any two-process scheme has one)
    vecs["in-process, other core busy"] = vecs["in-process"]
    timers["in-process, other core busy"] = lambda vec, rng: beside_busy_loop(
        lambda: timers["in-process"](vec, rng)
    )
    # the ceiling: two envs that never talk, side by side (their steps, no learner)
    vecs["2 independent"] = RemoteTimers(args.scenario, policy_args, [1, 1])
    # what `train --num-envs 2` steps: env 0 in the training process, env 1 in a worker (timed
    # from a process of its own, whose libsumo this process's in-process env does not hold)
    vecs["2 envs, 1 in-process"] = RemoteTimers(args.scenario, policy_args, [2], args.learner)
    for key in ("2 independent", "2 envs, 1 in-process"):
        timers[key] = lambda timer, rng: timer.rate(args.seconds, int(rng.integers(2**31)))
    rates: dict[str, list[float]] = {k: [] for k in vecs}
    print(f"scenario {scenario.name}, {args.policy} actions, {os.cpu_count()} CPUs")
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    try:
        for vec in vecs.values():  # warm-up states cached, first episodes run
            if not isinstance(vec, RemoteTimers):  # warmed up in their own processes
                time_vector(vec, 1.0, np.random.default_rng(0), policy)
        keys = list(vecs)
        for r in range(args.rounds):
            rng = np.random.default_rng(r)
            for key in keys if r % 2 == 0 else keys[::-1]:  # alternating order
                rates[key].append(timers[key](vecs[key], rng))
            print(f"round {r + 1}: " + ", ".join(f"{k} {v[-1]:.0f}" for k, v in rates.items()))
    finally:
        for vec in set(vecs.values()):
            vec.close()
    med = {k: statistics.median(v) for k, v in rates.items()}
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    for k, v in med.items():
        print(f"{k:>13} env steps/s : {v:.0f}  (median of {args.rounds})")
    print(f"2 workers / 1 worker    : {med['2 workers'] / med['1 worker']:.2f}x")
    print(f"  (blocking workers     : "
          f"{med['2 workers, blocking'] / med['1 worker, blocking']:.2f}x)")  # fmt: skip
    print(f"2 workers / 2 blocking  : {med['2 workers'] / med['2 workers, blocking']:.2f}x "
          "(polling for the next command against blocking at once)")  # fmt: skip
    print(f"2 workers / in-process  : {med['2 workers'] / med['in-process']:.2f}x")
    hybrid = med["2 envs, 1 in-process"]
    print(f"2 envs, 1 in-process / in-process: {hybrid / med['in-process']:.2f}x "
          "(train --num-envs 2 against --num-envs 1)")  # fmt: skip
    print(f"2 envs, 1 in-process / 1 worker  : {hybrid / med['1 worker']:.2f}x")
    busy = med["in-process, other core busy"] / med["in-process"]
    print(f"in-process, other core busy / in-process: {busy:.2f}x (a busy sibling vCPU alone)")
    ceiling = med["2 independent"] / med["in-process"]
    print(f"2 independent / in-process: {ceiling:.2f}x (what 2 SUMOs get from these cores)")
    if args.learner:
        print(f"overlapped / 2 workers  : {med['2 workers, overlapped'] / med['2 workers']:.2f}x")


if __name__ == "__main__":
    main()
