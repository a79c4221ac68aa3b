"""Stable learning: once a run's greedy evaluation first reaches a lap rate of 0.9, how many of
its later evaluations stay there? (issue 11's goal: >= 80% of them, campus loop, tuned profile,
3 seeds), and how soon the first one comes (env steps and seconds).

    python scripts/learning_stability.py --seeds 3 --max-minutes 5 --out docs/results/stability

trains `memphis-sumo train --algo ALGO --profile tuned --max-minutes M --seed S` per seed
(`--jobs` at a time, one thread each), reads each run's evaluations.csv (one row per periodic
evaluation: every --eval-every env steps, 20 greedy episodes on spawns 10000+) and writes
report.md, results.json and eval_lap_rate.png to --out. `--analyse` skips the training and
reads runs already in --runs; `--until-step N` counts only the evaluations up to N env steps, so
that runs whose minutes held different step counts (this machine's speed varies) compare;
`--first-seed S` runs seeds S.. (a second batch of 3 seeds: `--first-seed 3`).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
from pathlib import Path

GOAL = 0.9


def train_command(args: argparse.Namespace, seed: int, run: Path) -> list[str]:
    cmd = [
        sys.executable, "-m", "memphis_sumo.cli", "train", "--algo", args.algo,
        "--profile", "tuned", "--max-minutes", f"{args.max_minutes:g}", "--seed", str(seed),
        "--out", str(run), "--no-progress",
    ]  # fmt: skip
    cmd += [f"--agent={item}" for item in args.agent]
    return cmd + (["--scenario", str(args.scenario)] if args.scenario else [])


def run_all(commands: list[list[str]], jobs: int) -> None:
    """Run the commands, `jobs` at a time, each on one thread; stop at the first failure."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
    pending = list(commands)
    running: list[subprocess.Popen] = []
    while pending or running:
        while pending and len(running) < jobs:
            running.append(subprocess.Popen(pending.pop(0), env=env))
        proc = running.pop(0)
        if proc.wait() != 0:
            sys.exit(f"learning_stability: {' '.join(proc.args)} failed (exit {proc.returncode})")


def stability(evals: list[dict[str, float]]) -> dict[str, float | int | None]:
    """The goal's figures for one run's evaluations (in order)."""
    rates = [e["lap_completion_rate"] for e in evals]
    first = next((k for k, r in enumerate(rates) if r >= GOAL), None)
    later = rates[first + 1 :] if first is not None else []
    return {
        "evaluations": len(rates),
        "first_at_goal_step": None if first is None else int(evals[first]["global_step"]),
        "first_at_goal_s": None if first is None else float(evals[first]["elapsed_s"]),
        "later_evaluations": len(later),
        "later_at_goal": sum(r >= GOAL for r in later),
        "later_at_goal_fraction": (sum(r >= GOAL for r in later) / len(later)) if later else None,
        "later_mean": (sum(later) / len(later)) if later else None,
        "best": max(rates) if rates else None,
        "last": rates[-1] if rates else None,
    }


def read_evaluations(run: Path, until_step: int | None = None) -> list[dict[str, float]]:
    """The run's evaluations in order (those up to env step `until_step`, if given)."""
    path = run / "evaluations.csv"
    if not path.is_file():
        sys.exit(f"learning_stability: {path}: not found (train the run first, or drop --analyse)")
    with path.open(newline="") as fh:
        evals = [{k: float(v) for k, v in row.items()} for row in csv.DictReader(fh)]
    return [e for e in evals if until_step is None or e["global_step"] <= until_step]


def _fmt(value, pattern: str) -> str:
    return "-" if value is None else pattern.format(value)


def write_report(out: Path, args: argparse.Namespace, per_seed: dict[int, dict], curves) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    lines = [
        "# Stable learning: does the greedy lap rate stay at >= 0.9 once it gets there?",
        "",
        f"{args.algo}, {', '.join(['tuned profile', *args.agent])}, "
        f"{args.scenario or 'the campus loop (MemphisTrack-v0)'}, "
        f"{args.max_minutes:g} min per seed, seeds {', '.join(map(str, per_seed))}; an "
        "evaluation is 20 greedy random-spawn episodes (seeds 10000+) every 5000 env steps"
        + ("." if args.until_step is None else f"; only those up to {args.until_step:,} steps."),
        "",
        "| seed | evaluations | first >= 0.9 at (env steps) | (s) | later evaluations >= 0.9 |"
        " their mean lap rate | best | last |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for seed, s in per_seed.items():
        frac = s["later_at_goal_fraction"]
        later = f"{s['later_at_goal']} / {s['later_evaluations']}" + _fmt(frac, " ({:.0%})")
        lines.append(
            f"| {seed} | {s['evaluations']} | {_fmt(s['first_at_goal_step'], '{:,}')} | "
            f"{_fmt(s['first_at_goal_s'], '{:.0f}')} | {later} | {_fmt(s['later_mean'], '{:.2f}')} | "
            f"{_fmt(s['best'], '{:.2f}')} | "
            f"{_fmt(s['last'], '{:.2f}')} |"
        )
    met = sum((s["later_at_goal_fraction"] or 0.0) >= 0.8 for s in per_seed.values())
    lines += ["", f"Seeds meeting the goal (>= 80% of later evaluations at >= 0.9): {met} of "
              f"{len(per_seed)}.", "", "Command:", "", "    " + " ".join(sys.argv), ""]  # fmt: skip
    (out / "report.md").write_text("\n".join(lines))
    (out / "results.json").write_text(json.dumps({"goal": GOAL, "seeds": per_seed}, indent=2))
    fig, ax = plt.subplots(figsize=(8, 4))
    for seed, evals in curves.items():
        ax.plot([e["global_step"] for e in evals], [e["lap_completion_rate"] for e in evals],
                marker=".", label=f"seed {seed}")  # fmt: skip
    ax.axhline(GOAL, color="grey", linestyle="--", linewidth=0.8)
    ax.set(xlabel="env steps", ylabel="greedy lap completion (20 episodes)", ylim=(-0.02, 1.02))
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "eval_lap_rate.png", dpi=110)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=3, help="how many seeds (default: 3)")
    p.add_argument("--first-seed", type=int, default=0, metavar="S",
                   help="seeds S..S+K-1 (default: 0), e.g. a second batch of 3 from 3")  # fmt: skip
    p.add_argument("--max-minutes", type=float, default=5.0, help="per run (default: 5)")
    p.add_argument("--algo", default="modified-dqn", help="default: modified-dqn")
    p.add_argument("--scenario", type=Path, default=None, help="default: the campus loop")
    p.add_argument("--agent", action="append", default=[], metavar="FIELD=VALUE",
                   help="passed on to train --agent (repeatable)")  # fmt: skip
    p.add_argument("--jobs", type=int, default=2, help="runs at a time (default: 2)")
    p.add_argument("--runs", type=Path, default=Path("runs/stability"))
    p.add_argument("--out", type=Path, default=Path("docs/results/stability"))
    p.add_argument("--analyse", action="store_true", help="only read the runs in --runs")
    p.add_argument("--until-step", type=int, default=None, metavar="N",
                   help="count only evaluations up to env step N: the machine's speed varies, "
                   "so runs of the same minutes can differ in steps (default: all)")  # fmt: skip
    args = p.parse_args()
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    runs = {s: args.runs / f"seed-{s}" for s in seeds}
    if not args.analyse:
        run_all([train_command(args, s, runs[s]) for s in seeds], max(1, args.jobs))
    curves = {s: read_evaluations(runs[s], args.until_step) for s in seeds}
    per_seed = {s: stability(curves[s]) for s in seeds}
    write_report(args.out, args, per_seed, curves)
    print((args.out / "report.md").read_text())


if __name__ == "__main__":
    main()
