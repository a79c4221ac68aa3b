"""`compare --engine local` vs `--engine ray`, back to back: wall times, their ratio, same results?

Each engine runs the whole `memphis-sumo compare` command in a fresh process (imports, Ray's
start-up, every run's training and evaluation, the report), on a reduced budget: an episode
budget per run (a wall-time budget would make the runs depend on the machine's load, so the
per-run results could not match) with a large --minutes-per-run. "Identical" compares every
run's results.json entry (training episodes, evaluation summary) and episodes.csv (all columns
but elapsed_s). The last line splits Ray's time: the runs' own training times set a floor
(with 3 seeds, the 9 long DQN-family runs need 5 rounds on 2 CPUs, whatever the scheduler), and
the rest is Ray's start-up, the runs' evaluations, the report and shut-down. This machine's
speed can swing by a fifth within minutes: one back-to-back pair of runs is one sample. Usage:

    python scripts/bench_compare_engines.py [--seeds 3] [--episodes 40] [--max-episode-steps 300]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def run_engine(engine: str, out: Path, args: argparse.Namespace) -> float:
    """Wall seconds of one `memphis-sumo compare` with `--engine engine` into `out`."""
    cmd = [sys.executable, "-m", "memphis_sumo.cli", "compare", "--engine", engine]
    cmd += ["--seeds", str(args.seeds), "--episodes", str(args.episodes)]
    cmd += ["--max-episode-steps", str(args.max_episode_steps), "--minutes-per-run", "60"]
    cmd += ["--eval-episodes", str(args.eval_episodes), "--out", str(out), "--no-progress"]
    start = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def run_logs(out: Path) -> list[tuple[dict, list[str]]]:
    """Each run's results.json entry and its episodes.csv lines, in compare's order."""
    runs = json.loads((out / "report" / "results.json").read_text())["runs"]
    return [
        (
            run,
            (out / "runs" / f"{run['algo']}-{run['seed']}" / "episodes.csv")
            .read_text()
            .splitlines(),
        )
        for run in runs
    ]


def per_run(out: Path) -> list[dict]:
    """Every run's results (results.json entry without its directory, episodes.csv rows)."""
    return [
        {
            **{k: v for k, v in run.items() if k != "dir"},
            "episodes_csv": [line.rsplit(",", 1)[0] for line in lines],  # all but elapsed_s
        }
        for run, lines in run_logs(out)
    ]


def training_seconds(out: Path) -> list[float]:
    """Each run's training wall time (its episodes.csv's last elapsed_s), in compare's order."""
    return [float(lines[-1].rsplit(",", 1)[1]) for _, lines in run_logs(out)]


def fifo_makespan(durations: list[float], cpus: int) -> float:
    """When the last of `durations` ends if each, in order, starts on the first free CPU (what
    Tune's FIFO scheduler does with one CPU per trial): the floor the job mix sets."""
    free = [0.0] * cpus
    for d in durations:
        free[free.index(min(free))] += d
    return max(free)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--episodes", type=int, default=40, help="training episodes per run")
    parser.add_argument("--max-episode-steps", type=int, default=300)
    parser.add_argument("--eval-episodes", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        times = {}
        for engine in ("local", "ray"):  # each printed as it ends: a long bench shows progress
            times[engine] = run_engine(engine, Path(tmp) / engine, args)
            print(f"--engine {engine} finished in {times[engine]:.1f} s", flush=True)
        same = per_run(Path(tmp) / "local") == per_run(Path(tmp) / "ray")
        local_runs = training_seconds(Path(tmp) / "local")
        ray_runs = training_seconds(Path(tmp) / "ray")
    runs = 4 * args.seeds
    print(
        f"compare, {runs} runs ({args.episodes} episodes of <= {args.max_episode_steps} steps, "
        f"{args.eval_episodes} eval episodes each)"
    )
    print(f"--engine local: {times['local']:.1f} s")
    print(f"--engine ray:   {times['ray']:.1f} s (Ray's start-up included)")
    print(f"ratio ray/local: {times['ray'] / times['local']:.3f}")
    print(f"per-run results identical: {same}")
    floor = fifo_makespan(ray_runs, 2)
    print(
        f"training alone (local): {sum(local_runs):.1f} s in all; side by side (ray): "
        f"{sum(ray_runs):.1f} s in all, {floor:.1f} s on the busier of 2 CPUs (first free CPU "
        f"takes the next run); ray's wall time beyond that: {times['ray'] - floor:.1f} s"
    )


if __name__ == "__main__":
    main()
