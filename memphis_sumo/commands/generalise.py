"""`memphis-sumo generalise`: train on a track set for K seeds, evaluate on held-out circuits."""

from __future__ import annotations

import argparse
from pathlib import Path

DEFAULT_TRAIN = Path("scenarios/many_streets.toml")
DEFAULT_HOLDOUT = Path("scenarios/holdout")


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "generalise",
        help="train on many tracks, evaluate on held-out circuits, against SB3 PPO",
        description=(
            "For each seed: `train --algo modified-dqn --profile tuned --scenario TRAIN "
            "--max-minutes M --seed S` and Stable-Baselines3's PPO (its defaults, same tracks, "
            "same wall time) side by side, then `evaluate --model best.pt --scenario FILE "
            "--episodes N` per held-out file (PPO through the same episodes). Writes OUT/: "
            "report.md (a table per held-out circuit: lap completion, mean progress, "
            "crashes/km per seed and mean ± sd), a map per circuit with the driven "
            "trajectory, learning_curves.png, results.json; runs go to --runs (default OUT-runs/). Every "
            "scenario and track is checked before anything trains."
        ),
    )
    p.add_argument(
        "--train", type=Path, default=DEFAULT_TRAIN, help=f"track set (default: {DEFAULT_TRAIN})"
    )
    p.add_argument(
        "--holdout",
        type=Path,
        nargs="+",
        default=None,
        help=f"held-out scenario files (default: every *.toml in {DEFAULT_HOLDOUT}/)",
    )
    p.add_argument("--seeds", type=int, default=3, help="seeds 0..K-1 (default: 3)")
    p.add_argument(
        "--max-minutes", type=float, default=15.0, help="training minutes per run (default: 15)"
    )
    p.add_argument(
        "--episodes", type=int, default=20, help="evaluation episodes per circuit (default: 20)"
    )
    p.add_argument("--no-ppo", action="store_true", help="leave out the SB3 PPO baseline")
    p.add_argument("--out", type=Path, default=Path("runs/generalise"), help="report directory")
    p.add_argument(
        "--runs", type=Path, default=None, help="training runs directory (default: OUT-runs)"
    )
    p.add_argument(
        "--evaluate-only",
        action="store_true",
        help="train nothing: evaluate the models already in --runs (from an earlier "
        "generalise with the same --seeds), e.g. on more held-out circuits",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import math

    from memphis_sumo.errors import UserError
    from memphis_sumo.experiments.generalise import GeneraliseConfig, run_generalise

    if not 1 <= args.seeds <= 100:
        raise UserError(f"--seeds: expected 1..100, got {args.seeds}")
    if not (math.isfinite(args.max_minutes) and args.max_minutes > 0):
        raise UserError(f"--max-minutes: expected > 0, got {args.max_minutes}")
    if not 1 <= args.episodes <= 10_000:
        raise UserError(f"--episodes: expected 1..10000, got {args.episodes}")
    holdout = args.holdout
    if holdout is None:
        holdout = sorted(DEFAULT_HOLDOUT.glob("*.toml"))
        if not holdout:
            raise UserError(f"--holdout: no *.toml files in {DEFAULT_HOLDOUT}/")
    config = GeneraliseConfig(
        train_scenario=args.train,
        holdout=tuple(holdout),
        seeds=tuple(range(args.seeds)),
        max_minutes=args.max_minutes,
        episodes=args.episodes,
        out=args.out,
        ppo=not args.no_ppo,
        runs=args.runs,
        evaluate_only=args.evaluate_only,
    )
    out = run_generalise(config)
    print(f"wrote {out / 'report.md'}")
    return 0
