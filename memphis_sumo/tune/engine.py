"""`compare --engine ray`: the compare runs as Ray Tune trials, side by side, one CPU each.

A `RunSpec` is everything one compare run needs (its TrainConfig, run directory, env factory
arguments, evaluation); `run_one` does what the sequential loop does for it (train unless
finished, resume if interrupted, evaluate best.pt greedily, write eval.json), and
`run_specs_on_ray` runs a list of them as trials and returns the sequential path's per-run
objects (`algo`, `seed`, `dir`, `history`, `eval`) in the same order.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from memphis_sumo.errors import ToolError


@dataclass(frozen=True)
class RunSpec:
    """One compare run: train `train` into `out_dir`, then evaluate its best.pt."""

    algo: str
    seed: int
    train: Any  # agents.train.TrainConfig (Any: keeps this module import-light)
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
    """The runs of `agents.compare.run_compare` for a CompareConfig, in its order."""
    from memphis_sumo.agents.algorithms import make_config
    from memphis_sumo.agents.train import TrainConfig

    out_dir = Path(out_dir).resolve()
    specs = []
    for algo in config.algos:
        for seed in range(config.seeds):
            train = TrainConfig(
                agent=make_config(algo, config.profile),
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


def run_one(spec: RunSpec) -> dict[str, Any]:
    """Train `spec` (reuse a finished run, resume an interrupted one), evaluate best.pt."""
    from memphis_sumo.agents.checkpoint import load_checkpoint, load_policy
    from memphis_sumo.agents.envs import env_factories
    from memphis_sumo.agents.evaluate import evaluate_policy, summarise
    from memphis_sumo.agents.train import train
    from memphis_sumo.atomic import atomic_write_bytes

    run_dir = Path(spec.out_dir)
    scenario = None if spec.scenario is None else Path(spec.scenario)
    make_env, make_vec = env_factories(scenario, **spec.train_env)
    make_eval_env, _ = env_factories(scenario, **spec.eval_env)
    last = run_dir / "last.pt"
    finished = False
    if last.exists():  # the sequential path's reuse rule (agents.compare._run_finished)
        training = load_checkpoint(last).get("training", {})
        budget_s = (spec.train.max_minutes or float("inf")) * 60.0
        finished = (
            int(training.get("episode", 0)) >= spec.train.episodes
            or float(training.get("elapsed_s", 0.0)) >= budget_s - 1.0
        )
    if not finished:
        train(
            spec.train,
            run_dir,
            make_env,
            make_vec,
            resume=last.exists(),
            progress_bar=False,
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


def _trial(config: dict[str, Any]) -> None:
    """The Tune trial: one RunSpec, picked by name from the (fixed) table of all of them."""
    from ray import tune

    summary = run_one(config["specs"][config["run"]])
    tune.report({"lap_completion_rate": float(summary["lap_completion_rate"])})


def run_specs_on_ray(
    specs: list[RunSpec],
    storage: Path,
    address: str | None = None,
    num_cpus: int | None = None,
    say: Callable[[str], None] = print,
) -> list[dict[str, Any]]:
    """Run every spec as a trial (one CPU each); the per-run results in `specs` order.

    Raises ToolError naming each failed run (after the others finished): compare needs all.
    """
    import time

    from ray import tune

    from memphis_sumo.agents.train import load_history
    from memphis_sumo.tune.runner import ray_session, trial_error, trial_statuses

    by_name = {s.name: s for s in specs}
    storage = Path(storage).resolve()
    tuner_name = f"compare-{time.strftime('%Y%m%d-%H%M%S')}"
    with ray_session(address, num_cpus) as cpus:
        say(f"[compare] engine ray: {len(specs)} runs as trials on {cpus:g} CPUs")
        tuner = tune.Tuner(
            tune.with_resources(_trial, {"cpu": 1}),
            param_space={"run": tune.grid_search(list(by_name)), "specs": by_name},
            tune_config=tune.TuneConfig(reuse_actors=True),  # no new process per run
            run_config=tune.RunConfig(
                name=tuner_name,
                storage_path=str(storage),
                failure_config=tune.FailureConfig(max_failures=0),
                verbose=0,
            ),
        )
        results = tuner.fit()
    statuses = trial_statuses(results, f"{storage}/{tuner_name}")
    failed = [
        f"{result.config['run']}: {trial_error(result.error)}"
        for result in results
        if result.error is not None
    ]
    if not failed and any(statuses.get(r.path) != "TERMINATED" for r in results):
        raise KeyboardInterrupt  # Ctrl-C: Tune stopped the trials; compare again resumes them
    if failed:
        raise ToolError(f"compare --engine ray: {len(failed)} run(s) failed: {'; '.join(failed)}")
    runs = []
    for spec in specs:
        run_dir = Path(spec.out_dir)
        history = load_history(run_dir / "last.pt")
        summary = json.loads((run_dir / "eval.json").read_text())
        say(
            f"[compare] {spec.algo} seed {spec.seed}: {len(history)} episodes, eval lap rate "
            f"{summary['lap_completion_rate']:.0%}, mean reward {summary['mean_reward']:.0f}"
        )
        runs.append(
            {
                "algo": spec.algo,
                "seed": spec.seed,
                "dir": run_dir,
                "history": history,
                "eval": summary,
            }
        )
    return runs


def compare_on_ray(
    config: Any, out_dir: Path, say: Callable[[str], None] = print
) -> list[dict[str, Any]]:
    """`run_compare`'s runs for `config` as trials (Tune's files in `<out_dir>/tune/`).

    Joins the cluster in the RAY_ADDRESS environment variable if set, else starts a local Ray.
    """
    import os

    specs = compare_specs(config, out_dir)
    runs = run_specs_on_ray(
        specs, Path(out_dir) / "tune", address=os.environ.get("RAY_ADDRESS"), say=say
    )
    for run in runs:  # as the sequential path names them (relative to out_dir as given)
        run["dir"] = Path(out_dir) / "runs" / f"{run['algo']}-{run['seed']}"
    return runs
