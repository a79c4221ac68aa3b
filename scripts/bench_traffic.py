#!/usr/bin/env python
"""Traffic env throughput on the rush-hour scenario, side by side in one run.

Three figures on the same traffic (same net, routes, SUMO seed, step length, warmed-up state):
  bare   SUMO's own `simulationStep` rate through libsumo, no ego, nothing else;
  env    `MemphisTraffic-v0` steps/s under libsumo (ego pushed, context read, rays, collision);
  traci  the same env under traci.
Env figures time `env.step` only (the policy's forward pass is timed apart). An episode that
ends is followed by an unseeded reset, which keeps the same SUMO run going, so all three cover
the same stretch of simulated traffic. The machine may be shared, so the runs are interleaved
in rounds (bare, libsumo env, traci env, libsumo env again, bare again) and each round's ratio
uses the two bare runs around it; medians over rounds are reported.

The breakdown explains the ratio: the libsumo env run splits its step time in-process into
SUMO's `simulationStep` and everything else (the env's own work), and the second libsumo env
run of a round replays the first one's actions (same observations, checked) without calling
the policy, to separate the policy's share of the step's excess over bare (its work between
steps leaves the CPU caches cold for SUMO) from the env's. On a shared machine the round-to-
round spread (printed with the ratio) can exceed that share: compare medians of many rounds.
Targets: env >= 80% of bare, env >= 300 steps/s, libsumo faster than traci.

Measured with callgrind (300 steps, same actions): SUMO's step inside the env executes within
0.5% of the instructions of a bare step (the ego's remote control and the context subscription
cost SUMO ~10k of ~2.6M instructions a step), and the env's work outside SUMO, policy and
harness included, is ~245k instructions a step, of which moveToXY's map matching is ~50k.
So the wall-clock excess of SUMO's step inside the env is not extra work; it is presumably CPU
caches left cold by what runs between steps (this VM has no hardware counters to confirm it),
which fits a replay of the env's ego poses into bare SUMO: summing a 2 MB numpy array between
its steps slowed SUMO's step by ~15%, the priority policy's act() by ~8%.

    python scripts/bench_traffic.py [--steps 2000] [--rounds 5] [--scenario FILE]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def bare_rate(args: list[str], state: Path, steps: int) -> tuple[float, float]:
    """libsumo simulationStep/s from the warmed-up state, no ego; mean vehicles running."""
    from memphis_sumo.sumo.backend import Backend

    be = Backend("libsumo")
    be.start([*args, "--load-state", str(state)])
    try:
        running = []
        t0 = time.perf_counter()
        for i in range(steps):
            be.step()
            if i % 50 == 0:
                running.append(be.running_count())
        elapsed = time.perf_counter() - t0
    finally:
        be.close()
    return steps / elapsed, float(np.mean(running))


def env_rate(
    scenario, backend: str, steps: int, seed: int, replay: dict[str, Any] | None = None
) -> dict[str, Any]:
    """env.step/s for the priority policy, and the share of it spent in SUMO's step.

    With `replay` (an earlier result on the same seed) the env is driven by that run's recorded
    actions instead of calling the policy: the same steps with nothing between them, which
    isolates how much the policy's own work between steps (cold CPU caches) slows the env's
    SUMO step. The replay checks that it reproduced the recorded observations exactly.
    """
    from memphis_sumo.agents.priority import PriorityPolicy
    from memphis_sumo.scenario import make_env

    env = make_env(scenario, backend=backend)
    policy = PriorityPolicy(int(env.observation_space.shape[0]))
    try:
        obs, info = env.reset(seed=seed)  # SUMO seed = seed: the bare run's warmed-up state
        be = env.backend
        sumo_step = be.step
        in_sumo = [0.0]

        def timed_step() -> None:
            t = time.perf_counter()
            sumo_step()
            in_sumo[0] += time.perf_counter() - t

        be.step = timed_step  # instance attribute: times SUMO's share of each env.step
        step_s = act_s = sumo_s = 0.0
        running, nearby, episodes = [], [], 1
        actions, observations = [], []
        for i in range(steps):
            t0 = time.perf_counter()
            action = replay["actions"][i] if replay else int(policy.act(obs[None])[0])
            t1 = time.perf_counter()
            in_sumo[0] = 0.0
            obs, _, terminated, truncated, info = env.step(action)
            t2 = time.perf_counter()
            act_s += t1 - t0
            step_s += t2 - t1
            sumo_s += in_sumo[0]
            running.append(info["sumo_running"])
            nearby.append(info["vehicles_nearby"])
            actions.append(action)
            observations.append(obs)
            if terminated or truncated:
                obs, info = env.reset()
                episodes += 1
    finally:
        env.close()
    return {
        "steps_per_s": steps / step_s,
        "step_us": 1e6 * step_s / steps,
        "own_us": 1e6 * (step_s - sumo_s) / steps,
        "sumo_us": 1e6 * sumo_s / steps,
        "policy_us": 1e6 * act_s / steps,
        "running": float(np.mean(running)),
        "nearby": float(np.mean(nearby)),
        "episodes": episodes,
        "actions": actions,
        "observations": observations,
        "exact": replay is None
        or all(
            np.array_equal(a, b) for a, b in zip(observations, replay["observations"], strict=True)
        ),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--steps", type=int, default=2000, help="timed steps per run (default 2000)"
    )
    parser.add_argument(
        "--rounds", type=int, default=5, help="interleaved rounds; medians are reported (default 5)"
    )
    parser.add_argument(
        "--scenario",
        type=Path,
        default=ROOT / "scenarios" / "rush_hour.toml",
        help="scenario file (default scenarios/rush_hour.toml)",
    )
    parser.add_argument("--seed", type=int, default=7, help="SUMO seed for all runs (default 7)")
    args = parser.parse_args()

    import torch

    torch.set_num_threads(1)
    from memphis_sumo.scenario import load_scenario, make_env
    from memphis_sumo.sumo.backend import sumo_args
    from memphis_sumo.sumo.warm_states import warm_state_file

    scenario = load_scenario(args.scenario)
    print(f"scenario {scenario.name}: {scenario.description}")
    env = make_env(scenario)  # build the network, rasterise the track, compile the kernels
    env.reset(seed=args.seed)  # ... and cache the warmed-up SUMO state for this seed
    env.close()
    files = scenario.sumo_files()
    dt = scenario.env.dt_s
    run_args = sumo_args(
        str(files.net_file), str(files.routes_file), step_length_s=dt, seed=args.seed
    )
    state = warm_state_file(run_args, int(round(scenario.traffic.warmup_s / dt)))
    print(f"{args.steps} timed steps per run, {args.rounds} rounds, dt {dt} s, "
          f"after {scenario.traffic.warmup_s:g} s of warm-up")  # fmt: skip

    rows = []
    for r in range(args.rounds):
        b1, running = bare_rate(run_args, state, args.steps)
        lib = env_rate(scenario, "libsumo", args.steps, args.seed)
        tra = env_rate(scenario, "traci", args.steps, args.seed)
        alone = env_rate(scenario, "libsumo", args.steps, args.seed, replay=lib)
        b2, _ = bare_rate(run_args, state, args.steps)
        bare = 0.5 * (b1 + b2)
        rows.append((bare, running, lib, tra, alone))
        print(f"round {r + 1}: bare {b1:.0f}/{b2:.0f}, libsumo env {lib['steps_per_s']:.0f}, "
              f"traci env {tra['steps_per_s']:.0f}, libsumo env replaying the policy's actions "
              f"{alone['steps_per_s']:.0f} steps/s; libsumo env / bare "
              f"{lib['steps_per_s'] / bare:.2f}")  # fmt: skip

    def med(values) -> float:
        return float(statistics.median(values))

    bare = med(r[0] for r in rows)
    lib_rate = med(r[2]["steps_per_s"] for r in rows)
    tra_rate = med(r[3]["steps_per_s"] for r in rows)
    ratio_bare = med(r[2]["steps_per_s"] / r[0] for r in rows)
    ratio_traci = med(r[2]["steps_per_s"] / r[3]["steps_per_s"] for r in rows)
    ratio_alone = med(r[4]["steps_per_s"] / r[0] for r in rows)
    bare_us = med(1e6 / r[0] for r in rows)
    lib, tra = rows[0][2], rows[0][3]

    def us(key: str, run: int = 2) -> float:
        return med(r[run][key] for r in rows)

    print(f"\nmedians over {args.rounds} rounds")
    print(f"{'run':<22} {'steps/s':>9} {'running':>8} {'nearby':>7} {'episodes':>8}")
    print(f"{'bare SUMO (libsumo)':<22} {bare:>9.0f} {rows[0][1]:>8.0f} {'-':>7} {'-':>8}")
    print(f"{'env, libsumo':<22} {lib_rate:>9.0f} {lib['running']:>8.0f} {lib['nearby']:>7.2f} "
          f"{lib['episodes']:>8}")  # fmt: skip
    print(f"{'env, traci':<22} {tra_rate:>9.0f} {tra['running']:>8.0f} {tra['nearby']:>7.2f} "
          f"{tra['episodes']:>8}")  # fmt: skip
    spread = [r[2]["steps_per_s"] / r[0] for r in rows]
    print(f"\nlibsumo env / bare SUMO : {ratio_bare:.3f}  (target >= 0.80: "
          f"{'met' if ratio_bare >= 0.8 else 'NOT met'}; rounds {min(spread):.2f}"
          f"..{max(spread):.2f})")  # fmt: skip
    print(f"libsumo env steps/s     : {lib_rate:.0f}  (target >= 300: "
          f"{'met' if lib_rate >= 300 else 'NOT met'})")  # fmt: skip
    print(f"libsumo / traci         : {ratio_traci:.2f}  (target > 1: "
          f"{'met' if ratio_traci > 1 else 'NOT met'})")  # fmt: skip
    exact = all(r[4]["exact"] for r in rows)
    print(f"\nwhere a step goes, us (medians over rounds){'' if exact else ' [REPLAY DIVERGED]'}")
    print(f"{'':<40} {'policy live':>11} {'actions replayed':>16}")
    print(f"{'bare SUMO simulationStep':<40} {bare_us:>11.0f} {bare_us:>16.0f}")
    print(f"{'libsumo env step':<40} {us('step_us'):>11.0f} {us('step_us', 4):>16.0f}")
    print(f"{'  SUMO simulationStep inside it':<40} {us('sumo_us'):>11.0f} "
          f"{us('sumo_us', 4):>16.0f}")  # fmt: skip

    def over_bare(run: int) -> float:  # within each round, against that round's bare runs
        return med(r[run]["sumo_us"] - 1e6 / r[0] for r in rows)

    print(f"{'    over bare (same round)':<40} {over_bare(2):>+11.0f} "
          f"{over_bare(4):>+16.0f}")  # fmt: skip
    print(f"{'  the env own work (target < 25% of bare)':<40} {us('own_us'):>11.0f} "
          f"{us('own_us', 4):>16.0f}  = {us('own_us') / bare_us:.0%} of a bare step")  # fmt: skip
    print(f"{'priority policy, between steps':<40} {lib['policy_us']:>11.0f} {0:>16}")
    print(f"{'libsumo env / bare SUMO':<40} {ratio_bare:>11.2f} {ratio_alone:>16.2f}")
    print(
        "\nThe env's own work is moveToXY (its map matching), reading the context subscription "
        "into rectangles, the rays + collision kernel and the info dict. 'over bare' is how "
        "much slower SUMO's own step runs inside the env: the ego and its context "
        "subscription in it, and CPU caches left cold by whatever ran between two steps (the "
        "env's Python; in the live column also the policy's numpy calls). The replayed column "
        "drives the env with the live run's actions (same observations, checked) and runs "
        "nothing else between steps."
    )


if __name__ == "__main__":
    main()
