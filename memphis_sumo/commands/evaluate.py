"""`memphis-sumo evaluate`: greedy episodes of a trained model from random spawns."""

from __future__ import annotations

import argparse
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
            "episodes, per_episode). An episode ends on a crash, the time limit, or a lap."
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
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from memphis_sumo.agents.checkpoint import load_policy
    from memphis_sumo.agents.evaluate import evaluate_policy, summarise
    from memphis_sumo.atomic import atomic_write_json
    from memphis_sumo.checks import check_int, check_seed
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
    obs_size = int(env.observation_space.shape[0])
    if policy.obs_size != obs_size:
        env.close()
        raise UserError(
            f"{args.model}: model was trained for {policy.obs_size} sensors, but the "
            f"environment observes {obs_size}"
        )
    summary = summarise(evaluate_policy(policy, env, args.episodes, args.seed, progress_bar=True))
    env.close()
    summary = {"model": str(args.model), "algo": policy.name, "seed": args.seed, **summary}
    print(evaluation_table(summary))
    if args.json is not None:
        atomic_write_json(args.json, summary)
        print(f"wrote {args.json}")
    return 0
