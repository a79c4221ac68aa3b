#!/usr/bin/env python
"""Learning to drive in SUMO traffic (issue 12): train K seeds in light traffic, then evaluate
each seed's best.pt next to the speed-aware rule and SUMO's own driver, in light traffic and in
rush hour, on the same episode seeds.

Each seed is trained by the documented command (`memphis-sumo train`, the same code path as a
user's run; a seed whose run directory already holds a finished run is reused). The report
(`README.md`, `results.json`, `learning_curves.png`) goes to `--out`, written atomically: per
scenario the table of every seed's model, the rule and the driver, and the issue's goals
checked per seed.

    python scripts/traffic_learning.py [--seeds 3] [--minutes 10] [--episodes 20]
        [--runs runs/traffic-learning] [--out docs/results/traffic]
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
TRAIN_SCENARIO = ROOT / "scenarios" / "light_traffic_lanes.toml"
EVAL_SCENARIOS = (TRAIN_SCENARIO, ROOT / "scenarios" / "rush_hour_lanes.toml")
SEED = 30_000  # the traffic baselines' episode seeds (training evaluates on 10000 + k)
ALGO = "double-dqn"
# the goals per scenario name: lap rate at least, vehicle collisions per km at most,
# red-light violations at most (None: no goal), speed against SUMO's driver at least
GOALS = {
    "light_traffic_lanes": (0.9, 0.05, 0, 0.6),
    "rush_hour_lanes": (0.7, 0.2, None, 0.6),
}


def train_command(seed: int, minutes: float, run_dir: Path, scenario: Path) -> list[str]:
    """The `memphis-sumo train` command line of one seed (what the README shows)."""
    return [
        "memphis-sumo", "train", "--algo", ALGO, "--profile", "tuned",
        "--scenario", _shown(scenario), "--num-envs", "2", "--max-minutes", f"{minutes:g}",
        "--seed", str(seed), "--eval-every", "20000", "--eval-episodes", "10",
        "--confirm-episodes", "20", "--out", _shown(run_dir),
    ]  # fmt: skip


def _shown(path: Path) -> str:
    """A path relative to the repository when it is inside it."""
    path = Path(path).resolve()
    return path.relative_to(ROOT).as_posix() if path.is_relative_to(ROOT) else str(path)


def _finished(run_dir: Path, minutes: float) -> bool:
    """Whether the run directory holds a run that used up `minutes` of training."""
    from memphis_sumo.agents.checkpoint import load_checkpoint

    last = run_dir / "last.pt"
    if not (last.is_file() and (run_dir / "best.pt").is_file()):
        return False
    elapsed = float(load_checkpoint(last).get("training", {}).get("elapsed_s", 0.0))
    return elapsed >= minutes * 60.0 - 1.0


def train_seeds(seeds: int, minutes: float, runs: Path, scenario: Path) -> list[Path]:
    """Train every seed that has no finished run yet; returns the run directories."""
    dirs = []
    for seed in range(seeds):
        run_dir = runs / f"seed-{seed}"
        dirs.append(run_dir)
        if _finished(run_dir, minutes):
            print(f"seed {seed}: finished earlier, reusing {_shown(run_dir)}")
            continue
        argv = train_command(seed, minutes, run_dir, scenario)
        if (run_dir / "last.pt").is_file():
            argv.append("--resume")
        print("$ " + shlex.join(argv), flush=True)
        cli = [sys.executable, "-m", "memphis_sumo.cli", *argv[1:], "--no-progress"]
        subprocess.run(cli, check=True, cwd=ROOT)
    return dirs


def evaluate_models(
    scenario: Path, models: dict[str, Path], episodes: int, seed: int, video: Path | None = None
) -> tuple[dict[str, Any], dict[str, Any]]:
    """(summaries of each model by label, of each rule by name) on `scenario`, all on
    episode seeds seed + k, with SUMO's driver's laps in the same traffic as the anchor;
    `video`: a GIF of the first model's first episode."""
    from memphis_sumo.agents.checkpoint import load_policy
    from memphis_sumo.experiments.traffic_baselines import run_rule_baselines
    from memphis_sumo.experiments.traffic_runs import run_traffic_episodes, summarise_traffic
    from memphis_sumo.scenario import load_scenario, make_env

    rules, driver = run_rule_baselines(scenario, episodes, seed, progress_bar=False)
    loaded = load_scenario(scenario)
    env = make_env(loaded, render_mode="rgb_array" if video else None, render_view="follow")
    learned = {}
    try:
        for k, (label, model) in enumerate(models.items()):
            runs, rate = run_traffic_episodes(
                load_policy(model), env, episodes, seed, progress_bar=False,
                video=video if k == 0 else None,
            )  # fmt: skip
            learned[label] = summarise_traffic(
                runs, driver, scenario=_shown(scenario), scenario_name=loaded.name,
                policy=_shown(model), backend=env.traffic.backend, seed=seed,
                env_steps_per_s=rate,
            )  # fmt: skip
    finally:
        env.close()
    for summary in rules.values():
        summary["scenario"] = _shown(scenario)
    return learned, rules


def _speed_ratio(summary: dict[str, Any]) -> float | None:
    driver = summary.get("sumo_driver") or {}
    anchor = driver.get("mean_speed_mps")
    return summary["mean_speed_mps"] / anchor if anchor else None


def worse_than_rule(model: dict[str, Any], rule: dict[str, Any]) -> list[str]:
    """The metrics on which `model` does worse than the rule: laps, vehicle and road
    collisions per km, red-light violations, mean speed, lap time, minimum time to collision."""
    higher = ("lap_completion_rate", "mean_speed_mps", "min_ttc_s")
    lower = ("collisions_vehicle_per_km", "collisions_road_per_km", "red_light_violations",
             "mean_lap_time_s")  # fmt: skip
    worse = []
    for key in higher + lower:
        m, r = model.get(key), rule.get(key)
        if m is None or r is None:
            if key == "mean_lap_time_s" and m is None and r is not None:
                worse.append(key)  # no lap at all against the rule's laps
            continue
        if (m < r) if key in higher else (m > r):
            worse.append(key)
    return worse


def goal_checks(name: str, model: dict[str, Any], rule: dict[str, Any]) -> dict[str, Any]:
    """The issue's goals for one model on one scenario, and the metrics on which it does
    worse than the speed-aware rule (the goal: none)."""
    laps, per_km, red, speed = GOALS.get(name, (0.9, 0.05, 0, 0.6))
    ratio = _speed_ratio(model)
    checks: dict[str, Any] = {
        f"laps >= {laps:.0%}": model["lap_completion_rate"] >= laps,
        f"vehicle collisions / km <= {per_km}": (model["collisions_vehicle_per_km"] or 0.0)
        <= per_km,
        f"speed >= {speed:.0%} of SUMO's driver": ratio is not None and ratio >= speed,
    }
    if red is not None:
        checks[f"red-light violations <= {red}"] = model["red_light_violations"] <= red
    worse = worse_than_rule(model, rule)
    checks["beats the speed-aware rule on every metric"] = not worse
    checks["worse than the rule on"] = ", ".join(worse) or "-"
    return checks


def _cell(value: Any) -> str:
    return value if isinstance(value, str) else "yes" if value else "no"


def learning_curves(run_dirs: list[Path], out: Path) -> None:
    """Greedy lap rate of every periodic evaluation against training minutes, per seed."""
    import csv

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for k, run_dir in enumerate(run_dirs):
        with open(run_dir / "evaluations.csv", newline="") as f:
            rows = list(csv.DictReader(f))
        minutes = [float(r["elapsed_s"]) / 60.0 for r in rows]
        ax.plot(minutes, [float(r["lap_completion_rate"]) for r in rows], label=f"seed {k}")
    ax.set_xlabel("training wall time (min, 2 SUMO envs)")
    ax.set_ylabel("greedy lap rate (10 episodes)")
    ax.set_ylim(-0.05, 1.05)
    ax.set_title("light_traffic_lanes: periodic greedy evaluations")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def report_markdown(results: dict[str, Any], meta: dict[str, Any]) -> str:
    from memphis_sumo.report.traffic_report import comparison_markdown
    from memphis_sumo.scenario import load_scenario

    t = load_scenario(TRAIN_SCENARIO).traffic
    out = [
        "# A learned driver in SUMO traffic",
        "",
        f"{ALGO} (tuned profile) trained in light traffic on `light_traffic_lanes` for "
        f"{meta['minutes']:g} minutes per seed with 2 SUMO worker processes on "
        f"{meta['cpus']} CPUs. The car keeps its lane by itself (action_set 'speed': the env's "
        "lane follower steers, the agent chooses keep, accelerate or brake), sees 7 rays, its "
        "speed, the next signal and the vehicle ahead, and is paid "
        f"{t.reward_progress_per_m:g} per metre of progress, {t.reward_collision:g} for a "
        f"collision, {t.reward_red_light:g} for a red-light violation and "
        f"{t.reward_ttc:g} x (1 - TTC / {t.ttc_margin_s:g} s) per step of closing in on the "
        "vehicle ahead at a time to collision (TTC) under that"
        + ("; a red-light violation ends the episode. " if t.end_on_red else ". ")
        + "best.pt is the best periodic "
        "evaluation on seeds 10000 + k (training's own); the tables use episode seeds "
        f"{meta['seed']} + k, the same as the rule and SUMO's driver, {meta['episodes']} "
        "episodes each. Rush hour is never seen in training. Min TTC is the lowest over all "
        "episodes of the car-following time to collision (the gap to SUMO's leader on the "
        "route / the closing speed).",
        "",
        "Collisions per km count episodes ended by a collision (ours: exact rectangles) per km "
        "driven; SUMO's driver's are the steps SUMO's own collision check flagged it. Lap time "
        "and speed ratios are against SUMO's driver's mean; a lap time is shown only for "
        "completed laps. `results.json` holds every summary and episode. Episodes start from "
        "warmed-up SUMO states cached per seed (`sumo/warm_states.py`).",
        "",
    ]
    for name, entry in results.items():
        rows = [(f"learned, seed {k}", s) for k, s in enumerate(entry["models"].values())]
        rows.append(("speed-aware rule", entry["rules"]["speed-aware"]))
        driver = entry["rules"]["speed-aware"].get("sumo_driver")
        out += [f"## `{name}`", "", comparison_markdown(rows, driver), ""]
        out += [f"![seed 0, first episode]({name}-seed0.gif)", ""]
        out += ["Goals (issue 12), per seed:", ""]
        checks = entry["goals"]
        labels = list(next(iter(checks.values())))
        out += ["| seed | " + " | ".join(labels) + " |", "|---" * (len(labels) + 1) + "|"]
        for k, c in enumerate(checks.values()):
            cells = ["**no**" if c[x] is False else _cell(c[x]) for x in labels]
            out.append(f"| {k} | " + " | ".join(cells) + " |")
        out.append("")
    out += [
        "![learning curves](learning_curves.png)",
        "",
        "Produced by (from the repository root), which runs for each seed:",
        "",
        "```",
        meta["command"],
        *meta["train_commands"],
        "```",
        "",
        f"Wall time {meta['wall_minutes']:.1f} min (training and evaluation), load average "
        f"before/after: {meta['load_before']} / {meta['load_after']}.",
        "",
    ]
    return "\n".join(out)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--minutes", type=float, default=10.0, help="training minutes per seed")
    parser.add_argument("--episodes", type=int, default=20, help="evaluation episodes")
    parser.add_argument("--seed", type=int, default=SEED, help="first evaluation episode seed")
    parser.add_argument("--runs", type=Path, default=ROOT / "runs" / "traffic-learning")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "results" / "traffic")
    args = parser.parse_args()
    if args.seeds < 1 or args.minutes <= 0 or args.episodes < 1:
        parser.error("--seeds and --episodes must be >= 1 and --minutes > 0")

    from memphis_sumo.atomic import atomic_directory

    load_before = " ".join(f"{x:.2f}" for x in os.getloadavg())
    started = time.perf_counter()
    run_dirs = train_seeds(args.seeds, args.minutes, args.runs, TRAIN_SCENARIO)
    models = {_shown(d): d / "best.pt" for d in run_dirs}
    results: dict[str, Any] = {}
    videos = Path(tempfile.mkdtemp(prefix="traffic-learning-"))
    for scenario in EVAL_SCENARIOS:
        print(f"evaluating on {scenario.name} ...", flush=True)
        video = videos / f"{scenario.stem}-seed0.gif"
        learned, rules = evaluate_models(scenario, models, args.episodes, args.seed, video)
        name = next(iter(rules.values()))["scenario_name"]
        goals = {m: goal_checks(name, s, rules["speed-aware"]) for m, s in learned.items()}
        results[name] = {"models": learned, "rules": rules, "goals": goals}
        for m, c in goals.items():
            print(f"  {m}: " + "; ".join(f"{k}: {_cell(v)}" for k, v in c.items()))
    argv = [_shown(Path(sys.argv[0])), *sys.argv[1:]]
    meta = {
        "minutes": args.minutes,
        "seeds": args.seeds,
        "episodes": args.episodes,
        "seed": args.seed,
        "cpus": os.cpu_count(),
        "command": "python " + shlex.join(argv),
        "train_commands": [
            shlex.join(train_command(s, args.minutes, d, TRAIN_SCENARIO))
            for s, d in enumerate(run_dirs)
        ],
        "wall_minutes": (time.perf_counter() - started) / 60.0,
        "load_before": load_before,
        "load_after": " ".join(f"{x:.2f}" for x in os.getloadavg()),
    }
    with atomic_directory(args.out) as tmp:
        (tmp / "results.json").write_text(
            json.dumps({"meta": meta, "scenarios": results}, indent=2)
        )
        (tmp / "README.md").write_text(report_markdown(results, meta))
        learning_curves(run_dirs, tmp / "learning_curves.png")
        for gif in videos.glob("*.gif"):
            shutil.move(gif, tmp / gif.name)
    shutil.rmtree(videos, ignore_errors=True)
    print((args.out / "README.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
