"""One Tune trial = one of our training runs, through `agents.train.train` like `memphis-sumo train`.

`sweep_trial` trains one point of a sweep's space (its own run directory: config.json,
episodes.csv, tb/, last.pt, best.pt) and reports every periodic greedy evaluation to Tune, which
is what a scheduler such as ASHA acts on. A trial restarted by a resumed sweep continues its
run directory from last.pt. Run directories live under `<storage>/<sweep>/runs/<trial id>/` when
the storage is a path (shared by all nodes on a cluster); with a URI they are the trial's
working directory, uploaded by Tune as the trial's `run/` artifact. (`engine` holds the trial
of a compare run.)
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

# metrics a trial reports after each periodic evaluation (the evaluation summary's numbers)
REPORTED = (
    "score",
    "lap_completion_rate",
    "mean_progress",
    "mean_reward",
    "std_reward",
    "crashes_per_km",
    "episode",
    "global_step",
)


def build_run(config: dict[str, Any]):
    """`(TrainConfig, make_env, make_vec, make_eval_env)` for one trial's resolved config."""
    from memphis_sumo.agents.algorithms import layered_config
    from memphis_sumo.agents.train import TrainConfig
    from memphis_sumo.config import from_dict
    from memphis_sumo.scenario import env_factories, load_scenario
    from memphis_sumo.tune.space import trial_values

    values = trial_values(config)
    agent_values = values["agent"]
    algo = agent_values.pop("algo", config["algo"])
    scenario = None if config["scenario"] is None else Path(config["scenario"])
    loaded = load_scenario(scenario) if scenario is not None else None
    agent = layered_config(
        algo,
        config["profile"],
        [
            (f"{scenario}: [agent]", loaded.agent if loaded else {}),
            ("trial agent config", agent_values),
        ],
        traffic=bool(loaded and loaded.has_traffic),
    )  # the profile, the scenario file's [agent] table, then the trial's values (as train)
    env = values["env"]
    overrides = {"random_spawn": True, **env}
    if config["max_episode_steps"] is not None:
        overrides["max_steps"] = config["max_episode_steps"]
    make_env, make_vec = env_factories(scenario, **overrides)
    make_eval_env, _ = env_factories(scenario, random_spawn=True, **env)  # the env's own limit
    budget = from_dict(TrainConfig, config["train"], "trial train config")
    train_config = dataclasses.replace(
        budget,
        agent=agent,
        seed=int(config["seed"]),
        scenario=config["scenario"],
        env_options=overrides,
    )
    return train_config, make_env, make_vec, make_eval_env


def sweep_trial(config: dict[str, Any]) -> None:
    """Train one sweep point; report each periodic evaluation (and the final one) to Tune."""
    from ray import tune

    from memphis_sumo.agents.train import train

    train_config, make_env, make_vec, make_eval_env = build_run(config)
    if config.get("runs_root"):
        run_dir = Path(config["runs_root"]) / tune.get_context().get_trial_id()
    else:  # URI storage: the trial's working dir, uploaded to storage as an artifact
        run_dir = Path.cwd() / "run"

    def report(evaluation: dict[str, Any]) -> None:
        metrics = {k: float(evaluation[k]) for k in REPORTED}
        tune.report({**metrics, "run_dir": str(run_dir)})

    train(
        train_config,
        run_dir,
        make_env,
        make_vec,
        resume=(run_dir / "last.pt").exists(),  # restarted by a resumed sweep
        progress_bar=False,
        make_eval_env=make_eval_env,
        on_evaluation=report,
    )
