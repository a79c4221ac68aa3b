"""`memphis-sumo evaluate`: greedy episodes of a trained model from random spawns."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

DEFAULT_SEED = 20_000  # distinct from the seeds training uses to pick best.pt (10_000 + k,
# k < eval + confirm episodes <= 10_000): the test spawns are never seen by model selection


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "evaluate",
        help="evaluate a trained model greedily (lap completion, progress, crashes)",
        description=(
            "Run greedy episodes of a checkpoint (best.pt or last.pt of a run) from random "
            "spawns on the circuit, print a table, and optionally write the summary as JSON "
            "(mean_reward, std_reward, lap_completion_rate, mean_progress, crashes_per_km, "
            "episodes, per_episode). An episode ends on a crash, the time limit, or a lap. "
            "With a scenario that has SUMO traffic, the summary holds the traffic metrics too "
            "(as `memphis-sumo traffic` reports them): lap completion, vehicle and road "
            "collisions per km, red-light violations, mean speed, lap time against SUMO's "
            "own driver on the same route and traffic, minimum time-to-collision."
        ),
    )
    p.add_argument("--model", type=Path, required=True, help="checkpoint file (.pt)")
    p.add_argument("--episodes", type=int, default=20, help="episodes to run (default: 20)")
    p.add_argument("--json", type=Path, default=None, help="write the summary to this JSON file")
    p.add_argument(
        "--scenario",
        type=Path,
        default=None,
        help="scenario TOML file naming the env (default: the empty campus loop track env)",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=DEFAULT_SEED,
        help=f"episode k is reset with seed SEED + k (default: {DEFAULT_SEED})",
    )
    p.add_argument(
        "--max-episode-steps",
        type=int,
        default=None,
        help="track env time limit in steps (default: the env's, 3000; a lap is ~1800)",
    )
    p.add_argument(
        "--no-sumo-driver",
        action="store_true",
        help="scenarios with traffic: skip the SUMO-driver laps (one per episode seed) that "
        "the lap-time ratio compares against",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from memphis_sumo.agents.checkpoint import load_policy
    from memphis_sumo.agents.evaluate import evaluate_policy, summarise
    from memphis_sumo.atomic import atomic_write_json
    from memphis_sumo.checks import check_int, check_seed
    from memphis_sumo.envs.multi_track import laps_out_of_reach
    from memphis_sumo.errors import UserError
    from memphis_sumo.outputs import check_output_file
    from memphis_sumo.report.table import evaluation_table
    from memphis_sumo.scenario import env_factories

    if args.episodes < 1:
        raise UserError(f"--episodes: expected an integer >= 1, got {args.episodes}")
    check_seed(args.seed, count=args.episodes)
    check_int(args.max_episode_steps, "--max-episode-steps", minimum=1)
    check_output_file(args.json, "--json")  # before the run, not after it
    overrides: dict = {"random_spawn": True}
    if args.max_episode_steps is not None:
        overrides["max_steps"] = args.max_episode_steps
    policy = load_policy(args.model)  # a missing or broken file fails before any env is built
    make_env, _ = env_factories(args.scenario, **overrides)
    env = make_env()
    for line in laps_out_of_reach(env):
        print(f"memphis-sumo evaluate: warning: {line}", file=sys.stderr)
    obs_size = int(env.observation_space.shape[0])
    if policy.obs_size != obs_size:
        env.close()
        raise UserError(
            f"{args.model}: model was trained for {policy.obs_size} sensors, but the "
            f"environment observes {obs_size}"
        )
    if getattr(env.unwrapped, "traffic", None) is not None:
        summary = _evaluate_in_traffic(args, policy, env)
    else:
        try:
            results = evaluate_policy(policy, env, args.episodes, args.seed, progress_bar=True)
        finally:
            env.close()
        summary = {"model": str(args.model), "algo": policy.name, "seed": args.seed}
        summary.update(summarise(results))
        print(evaluation_table(summary))
    if args.json is not None:
        atomic_write_json(args.json, summary)
        print(f"wrote {args.json}")
    return 0


def _evaluate_in_traffic(args: argparse.Namespace, policy, env) -> dict:
    """The evaluation in SUMO traffic: the same episodes through `experiments.traffic_runs`,
    the evaluation keys (crashes, crashes_per_km, mean_steps) plus the traffic metrics."""
    from memphis_sumo.errors import UserError
    from memphis_sumo.experiments.traffic_runs import evaluate_in_traffic
    from memphis_sumo.report.traffic_report import traffic_table

    try:
        n_actions = int(env.action_space.n)
        model_actions = getattr(getattr(policy, "net", None), "n_actions", 3)
        if model_actions != n_actions:
            raise UserError(
                f"{args.model}: model has {model_actions} actions, but the environment "
                f"takes {n_actions}"
            )
        summary = evaluate_in_traffic(
            policy,
            env,
            args.episodes,
            args.seed,
            sumo_driver=not args.no_sumo_driver,
            model=str(args.model),
            algo=policy.name,
            scenario=str(args.scenario),
            backend=env.unwrapped.traffic.backend,
        )
    finally:
        env.close()
    episodes = summary["per_episode"]
    crashes = sum(ep["collision"] is not None for ep in episodes)
    km = summary["distance_km"]
    summary.update(
        crashes=crashes,
        crashes_per_km=crashes / km if km > 0 else float("nan"),
        mean_steps=sum(ep["steps"] for ep in episodes) / len(episodes),
    )
    print(traffic_table(summary))
    return summary
