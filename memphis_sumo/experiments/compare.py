"""Reproduce the paper's comparison: train every algorithm over seeds, evaluate, write a report.

Each run trains for at most `minutes_per_run` of wall time (or `episodes`), on episodes cut at
`max_episode_steps` (the short-episode setting that makes `--seeds 3` fit in an hour on two
cores), then its `best.pt` is evaluated greedily on full-length episodes (the env's own limit,
ending at a completed lap) from random spawns. The rule-based `priority` policy is evaluated
the same way without training. Runs live in `<out>/runs/<algo>-<seed>/` and are reused
(finished) or resumed (interrupted) when compare is run again; the report directory
`<out>/report/` is written atomically at the end.
"""

from __future__ import annotations

import json
import logging
import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from memphis_sumo.agents.algorithms import LEARNING_ALGOS, layered_config, make_config
from memphis_sumo.agents.checkpoint import load_checkpoint, load_policy
from memphis_sumo.agents.evaluate import evaluate_policy, summarise
from memphis_sumo.agents.priority import PriorityPolicy
from memphis_sumo.agents.train import TrainConfig, load_history, train
from memphis_sumo.atomic import atomic_directory, atomic_write_bytes
from memphis_sumo.config import to_dict
from memphis_sumo.scenario import env_factories, load_scenario

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CompareConfig:
    """The comparison's settings (defaults: the documented under-an-hour setting)."""

    seeds: int = 3
    algos: tuple[str, ...] = LEARNING_ALGOS
    profile: str = "paper"
    episodes: int = 1000  # per run, at most (the paper's 1000)
    minutes_per_run: float = 4.0  # wall-time budget per run: 4 algos x 3 seeds x 4 min = 48 min
    max_episode_steps: int = 600  # short training episodes (a lap is ~1800 steps)
    eval_episodes: int = 10  # greedy, full-length episodes per trained model
    eval_seed: int = 20_000
    scenario: str | None = None
    env_options: dict[str, Any] = field(default_factory=dict)

    def validate(self) -> None:
        if self.seeds < 1 or self.episodes < 1 or self.eval_episodes < 1:
            raise ValueError("seeds, episodes and eval_episodes must be >= 1")
        if self.minutes_per_run <= 0 or self.max_episode_steps < 1:
            raise ValueError("minutes_per_run must be > 0 and max_episode_steps >= 1")


def estimated_minutes(config: CompareConfig) -> float:
    """Upper bound on wall time: every run uses its whole budget, plus ~0.3 min of evaluation."""
    runs = len(config.algos) * config.seeds
    return runs * (config.minutes_per_run + 0.3) + 0.5


@dataclass(frozen=True)
class RunSpec:
    """One compare run: train `train` into `out_dir`, then evaluate its best.pt."""

    algo: str
    seed: int
    train: TrainConfig
    out_dir: str  # absolute: trials run in their own working directories
    scenario: str | None = None
    train_env: dict[str, Any] = field(default_factory=dict)  # env_factories overrides
    eval_env: dict[str, Any] = field(default_factory=dict)
    eval_episodes: int = 10
    eval_seed: int = 20_000

    @property
    def name(self) -> str:
        return f"{self.algo}-{self.seed}"


def compare_specs(config: Any, out_dir: Path) -> list[RunSpec]:
    """The runs of `run_compare` for a CompareConfig, in its order."""
    out_dir = Path(out_dir).resolve()
    scenario = load_scenario(Path(config.scenario)) if config.scenario is not None else None
    # the scenario's [agent], as train applies it
    layers = [(f"{config.scenario}: [agent]", scenario.agent if scenario else {})]
    traffic = bool(scenario and scenario.has_traffic)
    specs = []
    for algo in config.algos:
        for seed in range(config.seeds):
            train = TrainConfig(
                agent=layered_config(algo, config.profile, layers, traffic=traffic),
                seed=seed,
                episodes=config.episodes,
                max_minutes=config.minutes_per_run,
                scenario=config.scenario,
                env_options={"random_spawn": True, "max_steps": config.max_episode_steps},
            )
            specs.append(
                RunSpec(
                    algo=algo,
                    seed=seed,
                    train=train,
                    out_dir=str(out_dir / "runs" / f"{algo}-{seed}"),
                    scenario=config.scenario,
                    train_env={
                        "random_spawn": True,
                        "max_steps": config.max_episode_steps,
                        **config.env_options,
                    },
                    eval_env={"random_spawn": True, **config.env_options},
                    eval_episodes=config.eval_episodes,
                    eval_seed=config.eval_seed,
                )
            )
    return specs


def run_one(
    spec: RunSpec, progress_bar: bool = False, print_status: Callable[[str], None] | None = None
) -> dict[str, Any]:
    """Train `spec` (reuse a finished run, resume an interrupted one), evaluate its best.pt
    greedily and write eval.json; returns the evaluation summary. Both engines run this."""
    run_dir = Path(spec.out_dir)
    scenario = None if spec.scenario is None else Path(spec.scenario)
    make_env, make_vec = env_factories(scenario, **spec.train_env)
    make_eval_env, _ = env_factories(scenario, **spec.eval_env)
    last = run_dir / "last.pt"
    finished = False
    if last.exists():  # a finished run is reused, an interrupted one resumed
        training = load_checkpoint(last).get("training", {})
        budget_s = (spec.train.max_minutes or float("inf")) * 60.0
        finished = (
            int(training.get("episode", 0)) >= spec.train.episodes
            or float(training.get("elapsed_s", 0.0)) >= budget_s - 1.0
        )
    if print_status is not None:
        doing = (
            "finished earlier, reusing" if finished else "resuming" if last.exists() else "training"
        )
        print_status(f"[compare] {spec.algo} seed {spec.seed}: {doing} {run_dir}")
    if not finished:
        train(
            spec.train,
            run_dir,
            make_env,
            make_vec,
            resume=last.exists(),
            progress_bar=progress_bar,
            make_eval_env=make_eval_env,
        )
    eval_env = make_eval_env()
    try:
        policy = load_policy(run_dir / "best.pt")
        summary = summarise(evaluate_policy(policy, eval_env, spec.eval_episodes, spec.eval_seed))
    finally:
        eval_env.close()
    atomic_write_bytes(run_dir / "eval.json", json.dumps(summary, indent=2).encode())
    return summary


def _finished_run(
    spec: RunSpec, out_dir: Path, print_status: Callable[[str], None]
) -> dict[str, Any]:
    """A run's history and evaluation, as the report uses them."""
    run_dir = Path(out_dir) / "runs" / spec.name
    history = load_history(run_dir / "last.pt")
    summary = json.loads((run_dir / "eval.json").read_text())
    print_status(
        f"[compare] {spec.algo} seed {spec.seed}: {len(history)} episodes, eval lap rate "
        f"{summary['lap_completion_rate']:.0%}, mean reward {summary['mean_reward']:.0f}"
    )
    return {"algo": spec.algo, "seed": spec.seed, "dir": run_dir, "history": history,
            "eval": summary}  # fmt: skip


def run_compare(
    config: CompareConfig,
    out_dir: Path,
    progress_bar: bool = True,
    print_status: Callable[[str], None] = print,
    engine: str = "local",
) -> Path:
    """Train, evaluate and report; returns the report directory.

    `engine="ray"`: the runs as Ray Tune trials side by side (`memphis_sumo.tune.engine`)."""
    config.validate()
    out_dir = Path(out_dir)
    specs = compare_specs(config, out_dir)
    if engine == "ray":
        from memphis_sumo.tune.engine import run_specs_on_ray

        address = os.environ.get("RAY_ADDRESS")  # a cluster to join, else a local Ray
        run_specs_on_ray(specs, run_one, out_dir / "tune", address, print_status=print_status)
    else:
        for spec in specs:
            run_one(spec, progress_bar, print_status)
    runs = [_finished_run(spec, out_dir, print_status) for spec in specs]

    print_status("[compare] evaluating the rule-based priority policy")
    scenario = None if config.scenario is None else Path(config.scenario)
    eval_env_factory, _ = env_factories(scenario, random_spawn=True, **config.env_options)
    eval_env = eval_env_factory()
    rule = PriorityPolicy(
        int(eval_env.observation_space.shape[0]), make_config("priority").priority_margin
    )
    rule_summary = summarise(
        evaluate_policy(rule, eval_env, config.eval_episodes * config.seeds, config.eval_seed)
    )
    rows = [_aggregate(algo, [r for r in runs if r["algo"] == algo]) for algo in config.algos]
    rows.append(_rule_row(rule_summary))
    report_dir = out_dir / "report"
    print_status(f"[compare] writing the report to {report_dir}")
    with atomic_directory(report_dir) as tmp:
        _write_report(tmp, config, rows, runs, rule_summary, eval_env_factory, print_status)
    eval_env.close()
    return report_dir


def _first_lap_minutes(history: list[dict[str, Any]]) -> float | None:
    for row in history:
        if row["lap_completed"]:
            return float(row["elapsed_s"]) / 60.0
    return None


def _aggregate(algo: str, runs: list[dict[str, Any]]) -> dict[str, Any]:
    episodes = [e for r in runs for e in r["eval"]["per_episode"]]
    rewards = np.array([e["reward"] for e in episodes])
    first_laps = [_first_lap_minutes(r["history"]) for r in runs]
    return {
        "algo": algo,
        "seeds": len(runs),
        "mean_train_reward": float(
            np.mean([np.mean([h["reward"] for h in r["history"]]) for r in runs])
        ),
        "train_episodes": float(np.mean([len(r["history"]) for r in runs])),
        "eval_mean_reward": float(rewards.mean()),
        "eval_std_reward": float(rewards.std()),
        "lap_completion_rate": float(np.mean([e["lap_completed"] for e in episodes])),
        "mean_progress": float(np.mean([e["progress"] for e in episodes])),
        "train_minutes": float(np.mean([r["history"][-1]["elapsed_s"] for r in runs])) / 60.0,
        "first_lap_minutes": [None if m is None else round(m, 2) for m in first_laps],
        "per_seed_lap_rate": [r["eval"]["lap_completion_rate"] for r in runs],
    }


def _rule_row(summary: dict[str, Any]) -> dict[str, Any]:
    return {
        "algo": "priority",
        "seeds": 0,
        "mean_train_reward": math.nan,
        "train_episodes": 0.0,
        "eval_mean_reward": summary["mean_reward"],
        "eval_std_reward": summary["std_reward"],
        "lap_completion_rate": summary["lap_completion_rate"],
        "mean_progress": summary["mean_progress"],
        "train_minutes": None,
        "first_lap_minutes": [],
        "per_seed_lap_rate": [],
    }


def _write_report(
    tmp: Path,
    config: CompareConfig,
    rows: list[dict[str, Any]],
    runs: list[dict[str, Any]],
    rule_summary: dict[str, Any],
    eval_env_factory: Callable,
    print_status: Callable[[str], None],
) -> None:
    from memphis_sumo.experiments.recording import record_episode_video
    from memphis_sumo.report.compare_report import compare_markdown
    from memphis_sumo.report.plots import reward_curves, trajectory_plot

    curves = {
        algo: [[h["reward"] for h in r["history"]] for r in runs if r["algo"] == algo]
        for algo in config.algos
    }
    reward_curves(curves, tmp / "reward_curves.png")

    # the best agent: highest greedy lap rate, then reward; the rule competes too
    candidates = [
        (
            r["eval"]["lap_completion_rate"],
            r["eval"]["mean_reward"],
            f"{r['algo']} seed {r['seed']}",
            r["dir"] / "best.pt",
        )
        for r in runs
    ]
    candidates.append(
        (rule_summary["lap_completion_rate"], rule_summary["mean_reward"], "priority rule", None)
    )
    lap_rate, _, best_name, best_path = max(candidates, key=lambda c: (c[0], c[1]))
    best_policy = load_policy(best_path) if best_path is not None else PriorityPolicy()
    print_status(
        f"[compare] best agent: {best_name} (eval lap rate {lap_rate:.0%}); recording its lap"
    )
    # one episode from the circuit's start pose, drawn as a trajectory and as a GIF
    gif_factory, _ = env_factories(
        None if config.scenario is None else Path(config.scenario),
        render_mode="rgb_array",
        random_spawn=False,
        render_size_px=400,
        **config.env_options,
    )
    gif_env = gif_factory()
    episode = record_episode_video(
        best_policy, gif_env, tmp / "lap.gif", seed=config.eval_seed, frame_every=15
    )
    track = gif_env.unwrapped.track
    t = track.transform
    outcome = (
        "completed the lap"
        if episode.lap_completed
        else (
            f"did not complete the lap (progress {episode.progress:.0%}, {'crash' if episode.crashed else 'time limit'})"
        )
    )
    trajectory_plot(
        track.mask,
        (t.x_min_m, t.x_max_m, t.y_min_m, t.y_max_m),
        np.asarray(episode.trajectory_m),
        tmp / "trajectory.png",
        title=f"{best_name}: one greedy episode from the circuit start ({outcome})",
        centreline_m=None if track.circuit is None else track.circuit.centreline_m,
        caption="approximate, hand-digitised University of Memphis map"
        if track.approximate
        else None,
    )
    gif_env.close()

    results = {
        "config": to_dict(config),
        "rows": rows,
        "rule": {k: v for k, v in rule_summary.items() if k != "per_episode"},
        "runs": [
            {
                "algo": r["algo"],
                "seed": r["seed"],
                "dir": str(r["dir"]),
                "train_episodes": len(r["history"]),
                "eval": {k: v for k, v in r["eval"].items() if k != "per_episode"},
            }
            for r in runs
        ],
        "best_agent": {
            "name": best_name,
            "lap_completed": episode.lap_completed,
            "progress": episode.progress,
        },
    }
    atomic_write_bytes(tmp / "results.json", json.dumps(results, indent=2).encode())
    tuned_factor = make_config("modified-dqn", "tuned").priority_factor
    markdown = compare_markdown(
        to_dict(config), rows, best_name, outcome, make_config("modified-dqn").priority_factor,
        tuned_factor,
    )  # fmt: skip
    (tmp / "report.md").write_text(markdown)
