"""`memphis-sumo compare`: train the whole DQN family over seeds and write the paper-style report."""

from __future__ import annotations

import argparse
from pathlib import Path

LEARNING = ("dqn", "double-dqn", "modified-dqn", "vanilla-nn")


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "compare",
        help="train every algorithm over seeds and write the comparison report",
        description=(
            "Train dqn, double-dqn, modified-dqn and vanilla-nn for --seeds seeds each (a fixed "
            "wall-time budget per run, short training episodes), evaluate each best.pt greedily "
            "and the rule-based priority policy, then write <out>/report/: report.md (the "
            "paper's table with its numbers side by side), reward_curves.png, trajectory.png, "
            "lap.gif, results.json. Runs are kept in <out>/runs/ and reused or resumed when "
            "compare is run again. Defaults take under an hour for 3 seeds on 2 CPU cores."
        ),
    )
    p.add_argument("--seeds", type=int, default=3, help="seeds per algorithm (default: 3)")
    p.add_argument(
        "--episodes",
        type=int,
        default=1000,
        help="training episodes per run at most (default: 1000, the paper's)",
    )
    p.add_argument(
        "--minutes-per-run",
        type=float,
        default=4.0,
        help="wall-time budget per training run (default: 4; 12 runs -> ~50 min)",
    )
    p.add_argument(
        "--max-episode-steps",
        type=int,
        default=600,
        help="training episode time limit in steps: the short-episode setting (default: 600; "
        "evaluation uses the env's full limit)",
    )
    p.add_argument(
        "--eval-episodes",
        type=int,
        default=10,
        help="greedy evaluation episodes per trained model (default: 10)",
    )
    p.add_argument(
        "--profile",
        choices=("paper", "tuned"),
        default="paper",
        help="hyperparameter profile for every algorithm (default: paper)",
    )
    p.add_argument(
        "--algos",
        default=",".join(LEARNING),
        help=f"comma-separated algorithms to train (default: {','.join(LEARNING)})",
    )
    p.add_argument(
        "--scenario",
        type=Path,
        default=None,
        help="scenario TOML file naming the env (default: the empty campus loop)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=Path("runs/compare"),
        help="output directory (default: runs/compare)",
    )
    p.add_argument(
        "--engine",
        choices=("local", "ray"),
        default="local",
        help="local: the runs one after another in this process (default); ray: the runs as "
        "Ray Tune trials side by side, one CPU each, on a local Ray or on the cluster in "
        "RAY_ADDRESS (then --out must be on storage every node shares)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from memphis_sumo.outputs import check_run_dir

    check_run_dir(args.out, "--out")  # writable before any run starts
    import torch

    from memphis_sumo.errors import UserError
    from memphis_sumo.experiments.compare import CompareConfig, estimated_minutes, run_compare

    algos = tuple(a.strip() for a in args.algos.split(",") if a.strip())
    bad = [a for a in algos if a not in LEARNING]
    if bad or not algos:
        raise UserError(
            f"--algos: unknown algorithm {bad[0] if bad else '(none)'!r} (expected some of {', '.join(LEARNING)})"
        )
    for name in ("seeds", "episodes", "max_episode_steps", "eval_episodes"):
        if getattr(args, name) < 1:
            raise UserError(
                f"--{name.replace('_', '-')}: expected an integer >= 1, got {getattr(args, name)}"
            )
    from memphis_sumo.checks import check_number

    check_number(args.minutes_per_run, "--minutes-per-run", above=0, maximum=7 * 24 * 60)
    torch.set_num_threads(1)
    config = CompareConfig(
        seeds=args.seeds,
        algos=algos,
        profile=args.profile,
        episodes=args.episodes,
        minutes_per_run=args.minutes_per_run,
        max_episode_steps=args.max_episode_steps,
        eval_episodes=args.eval_episodes,
        scenario=None if args.scenario is None else str(args.scenario),
    )
    print(
        f"compare: {len(algos)} algorithms x {args.seeds} seeds, at most "
        f"{estimated_minutes(config):.0f} min; runs in {args.out / 'runs'}"
    )
    report = run_compare(config, args.out, progress_bar=not args.no_progress, engine=args.engine)
    print(f"report: {report / 'report.md'}")
    return 0
