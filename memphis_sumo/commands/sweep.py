"""`memphis-sumo sweep`: a hyperparameter sweep as Ray Tune trials, locally or on a cluster."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "sweep",
        help="search agent/env config fields over seeds as Ray Tune trials",
        description=(
            "Run a sweep file's search space (grid, random choice/uniform/loguniform over "
            "AgentConfig and TrackEnvConfig fields, times its seeds; optionally the ASHA "
            "scheduler) as Ray Tune trials. Each trial is one training run (the train "
            "command's code path: its own run directory with last.pt and best.pt) and reports "
            "every periodic greedy evaluation. Writes <out>/report/: report.md (a table of "
            "trials and the best config), results.json, scores.png. Without --address a local "
            "Ray starts in this process using this machine's cores, one CPU per trial. A "
            "multi-node run needs shared storage: --storage must be a path every node mounts "
            "(e.g. NFS) or a URI (s3://, gs://), and every node needs memphis-sumo installed. "
            "See sweeps/example.toml."
        ),
    )
    p.add_argument("--config", type=Path, required=True, help="sweep TOML file")
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output directory for the report (default: runs/sweeps/<sweep name>)",
    )
    p.add_argument(
        "--storage",
        default=None,
        help="where Tune keeps the experiment and the trials' run directories: a path (shared "
        "by every node for a multi-node run) or a URI such as s3://bucket/sweeps (default: "
        "<out>/tune)",
    )
    p.add_argument(
        "--address",
        default=None,
        help="join an existing Ray cluster: 'auto' (the one started on this node with `ray "
        "start`) or HOST:PORT of its head (default: start a local Ray)",
    )
    p.add_argument(
        "--num-cpus",
        type=int,
        default=None,
        help="CPUs of the local Ray, i.e. trials at once (default: all of this machine's)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue a stopped sweep (same --out/--storage): finished trials are kept, "
        "unfinished ones continue from their last.pt",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import sys

    from memphis_sumo.errors import UserError
    from memphis_sumo.tune.runner import run_sweep
    from memphis_sumo.tune.space import load_sweep

    spec = load_sweep(args.config)
    if args.num_cpus is not None and args.num_cpus < 1:
        raise UserError(f"--num-cpus: expected an integer >= 1, got {args.num_cpus}")
    out = args.out if args.out is not None else Path("runs") / "sweeps" / spec.name
    result = run_sweep(
        spec,
        out,
        storage=args.storage,
        address=args.address,
        num_cpus=args.num_cpus,
        resume=args.resume,
    )
    for row in result.failed:
        print(f"[sweep] trial {row['trial']} failed: {row['error']}")
    if result.best is not None:
        values = ", ".join(f"{k}={v}" for k, v in result.best["params"].items()) or "(no search)"
        print(
            f"[sweep] best config: {values} (mean best score {result.best['mean_best_score']:.3f})"
        )
    print(f"report: {result.report_dir / 'report.md'}")
    if result.interrupted:
        print(
            "memphis-sumo sweep: interrupted; continue with the same command plus --resume",
            file=sys.stderr,
        )
        return 130
    if result.failed:
        print(f"memphis-sumo sweep: {len(result.failed)} of {len(result.rows)} trials failed")
        return 1
    return 0
