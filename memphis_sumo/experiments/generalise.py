"""`memphis-sumo generalise`: train on a track set for K seeds, evaluate on held-out circuits.

For each seed it runs the issue's recipe as subprocesses, side by side (one core each):
`memphis-sumo train --algo modified-dqn --profile tuned --scenario TRAIN --max-minutes M
--seed S --out RUN` and the SB3 PPO baseline (`experiments.ppo_baseline`, same scenario and wall
time), then `memphis-sumo evaluate --model RUN/best.pt --scenario FILE --episodes N --json` per
held-out file, and PPO through the same episode runner and seeds. The report (tables per
held-out circuit, maps with the driven trajectory, learning curves) is formatted by
`memphis_sumo.report.generalise_report` and written atomically.
"""

from __future__ import annotations

import csv
import json
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from memphis_sumo.errors import UserError

EVAL_SEED = 20_000  # the evaluate command's default: spawns never seen by model selection
ALGOS = ("modified-dqn", "ppo")


@dataclass(frozen=True)
class GeneraliseConfig:
    """What to run: the training track set, the held-out files, seeds, budget, output."""

    train_scenario: Path
    holdout: tuple[Path, ...]
    seeds: tuple[int, ...] = (0,)
    max_minutes: float = 15.0
    episodes: int = 20
    out: Path = Path("runs/generalise")
    ppo: bool = True
    runs: Path | None = None  # training runs and evaluation JSON (None: <out>-runs)
    # train nothing: evaluate the runs already in `runs` (e.g. on more held-out circuits)
    evaluate_only: bool = False


def ours_config(train_set: Any) -> Any:
    """The AgentConfig that `train` gives ours: the tuned profile and the training set's
    [agent] table."""
    from memphis_sumo.agents.algorithms import layered_config

    return layered_config(
        "modified-dqn", "tuned", [(f"{train_set.path}: [agent]", train_set.agent)]
    )


def check_inputs(config: GeneraliseConfig) -> list[Any]:
    """Load every scenario and build every track before anything runs: a missing file, an
    unreachable circuit or a net without a loop of the asked length is one UserError."""
    from memphis_sumo.scenario.files import TrackSet, load_scenario

    if not config.holdout:
        raise UserError("--holdout: expected at least one held-out scenario file")
    scenarios = []
    for path in (config.train_scenario, *config.holdout):
        if not Path(path).is_file():
            raise UserError(f"{path}: scenario file not found")
        scenarios.append(load_scenario(Path(path)))
    for scenario in scenarios[1:]:
        if isinstance(scenario, TrackSet):
            raise UserError(f"{scenario.path}: a held-out file is one circuit, not a track set")
    ours_config(scenarios[0])  # the training set's [agent] table is checked here, not later
    for scenario in scenarios:
        tracks = scenario.tracks if isinstance(scenario, TrackSet) else (scenario,)
        for track in tracks:
            _build_track(track)
    first = scenarios[0].tracks[0] if isinstance(scenarios[0], TrackSet) else scenarios[0]
    for scenario in scenarios[1:]:
        for key in CONTROL_KEYS:
            trained, held = getattr(first.env, key), getattr(scenario.env, key)
            if trained != held:
                raise UserError(
                    f"{scenario.path}: [env] {key} = {held!r}, but the training set "
                    f"{config.train_scenario} uses {trained!r} (a model drives only the car "
                    "it was trained with)"
                )
    return scenarios


# the car's sensors and controls: a held-out file must agree with the training set on them
CONTROL_KEYS = (
    "num_sensors", "sensor_spacing_deg", "speed_mps", "yaw_rate_deg_s", "dt_s", "steering",
    "steer_levels", "observe_steer", "route_cue_m", "car_length_m", "car_width_m",
)  # fmt: skip


def _build_track(scenario: Any) -> Any:
    """Rasterise one scenario's track (cached); its circuit errors name the scenario file."""
    from memphis_sumo.track import ensure_track

    config = scenario.env_config()
    try:
        return ensure_track(config.track)
    except UserError as exc:
        raise UserError(f"{scenario.path}: {exc}") from None


def _shown(cmd: list[str]) -> str:
    """A command line as the report shows it: `python` for this interpreter's full path."""
    return shlex.join(["python", *cmd[1:]] if cmd[0] == sys.executable else cmd)


def _cli() -> list[str]:
    return [sys.executable, "-m", "memphis_sumo.cli"]


def train_commands(config: GeneraliseConfig, seed: int, runs: Path) -> dict[str, list[str]]:
    """The two training command lines for one seed (ours, and PPO unless switched off)."""
    m = f"{config.max_minutes:g}"
    cmds = {
        "modified-dqn": [
            *_cli(), "train", "--algo", "modified-dqn", "--profile", "tuned",
            "--scenario", str(config.train_scenario), "--max-minutes", m, "--seed", str(seed),
            "--out", str(runs / f"modified-dqn-seed{seed}"), "--no-progress",
        ],
    }  # fmt: skip
    if config.ppo:
        cmds["ppo"] = [
            sys.executable, "-m", "memphis_sumo.experiments.ppo_baseline",
            "--scenario", str(config.train_scenario), "--max-minutes", m, "--seed", str(seed),
            "--out", str(runs / f"ppo-seed{seed}"),
        ]  # fmt: skip
    return cmds


def _run_side_by_side(cmds: dict[str, list[str]], logs: Path) -> None:
    """Start every command at once (each pinned to one thread) and wait for all of them."""
    import os

    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
    logs.mkdir(parents=True, exist_ok=True)
    procs = {}
    for name, cmd in cmds.items():
        fh = (logs / f"{name}.log").open("w")
        procs[name] = (subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env), fh)
    failed = []
    for name, (proc, fh) in procs.items():
        proc.wait()
        fh.close()
        if proc.returncode != 0:
            failed.append(f"{name} (exit {proc.returncode}, see {logs / (name + '.log')})")
    if failed:
        raise UserError(f"generalise: training failed: {', '.join(failed)}")


def _check_trained(config: GeneraliseConfig, runs: Path) -> None:
    """--evaluate-only: every seed's trained models must be in `runs` (one error naming the
    first missing file)."""
    for seed in config.seeds:
        needed = [runs / f"modified-dqn-seed{seed}" / "best.pt"]
        if config.ppo:
            needed.append(runs / f"ppo-seed{seed}" / "ppo.zip")
        for path in needed:
            if not path.is_file():
                raise UserError(
                    f"--evaluate-only: {path} not found (train first: the same command "
                    "without --evaluate-only)"
                )


def _evaluate_ours(model: Path, scenario: Path, episodes: int, out_json: Path) -> dict:
    cmd = [
        *_cli(), "evaluate", "--model", str(model), "--scenario", str(scenario),
        "--episodes", str(episodes), "--json", str(out_json),
    ]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
        raise UserError(f"generalise: evaluate {model} on {scenario} failed: {tail[0]}")
    return {"command": _shown(cmd), **json.loads(out_json.read_text())}


def evaluate_on(policy: Any, scenario: Path, episodes: int) -> dict:
    """`evaluate`'s summary of `policy` on one scenario, in-process: `episodes` greedy episodes
    from the evaluation spawns (EVAL_SEED + k)."""
    from memphis_sumo.agents.evaluate import evaluate_policy, summarise
    from memphis_sumo.scenario import env_factories

    make_env, _ = env_factories(scenario, random_spawn=True)
    env = make_env()
    try:
        return summarise(evaluate_policy(policy, env, episodes, EVAL_SEED))
    finally:
        env.close()


def _trajectory(policy: Any, scenario: Path) -> dict:
    """One greedy episode from the first evaluation spawn, with its path (for the map)."""
    from memphis_sumo.agents.evaluate import run_episode
    from memphis_sumo.scenario import env_factories

    make_env, _ = env_factories(scenario, random_spawn=True)
    env = make_env()
    try:
        ep = run_episode(policy, env, EVAL_SEED, record_trajectory=True)
        track = env.unwrapped.track
    finally:
        env.close()
    return {"episode": ep, "track": track}


def _training(csv_file: Path) -> dict[str, Any]:
    """Env steps, episodes and laps of a training run, from its episodes.csv."""
    with csv_file.open() as fh:
        rows = list(csv.DictReader(fh))
    return {
        "env_steps": int(float(rows[-1]["global_step"])) if rows else 0,
        "episodes": len(rows),
        "training_laps": sum(int(float(r.get("lap_completed") or 0)) for r in rows),
    }


def _curve(csv_file: Path) -> list[tuple[float, float]]:
    """(elapsed seconds, reward) per finished training episode."""
    if not csv_file.is_file():
        return []
    with csv_file.open() as fh:
        return [(float(r["elapsed_s"]), float(r["reward"])) for r in csv.DictReader(fh)]


def run_generalise(config: GeneraliseConfig) -> Path:
    """Run everything (see the module docstring) and write the report into `config.out`."""
    from memphis_sumo.agents.checkpoint import load_policy
    from memphis_sumo.atomic import atomic_directory, check_replaceable
    from memphis_sumo.report.generalise_report import write_report

    if config.ppo:
        try:
            import stable_baselines3  # noqa: F401
        except ImportError:
            raise UserError(
                "generalise: the PPO baseline needs stable-baselines3 (pip install "
                "'memphis-sumo[dev]'), or pass --no-ppo"
            ) from None
    check_replaceable(Path(config.out), "report")
    scenarios = check_inputs(config)
    names = [s.name for s in scenarios[1:]]
    runs = config.runs or Path(config.out).with_name(Path(config.out).name + "-runs")
    ours = ours_config(scenarios[0])
    results: dict[str, Any] = {
        "commands": [], "rows": [], "curves": {}, "maps": {}, "training": [],
        "agent": dict(scenarios[0].agent),  # the training set's [agent] table (ours only)
        # what ours learns from beside its own experience (PPO: nothing)
        "demonstrations": {"demo_steps": ours.demo_steps, "self_imitation": ours.self_imitation},
    }  # fmt: skip
    if config.evaluate_only:
        _check_trained(config, runs)
    for seed in config.seeds:
        cmds = train_commands(config, seed, runs)
        results["commands"] += [_shown(c) for c in cmds.values()]
        if not config.evaluate_only:
            _run_side_by_side(cmds, runs / f"logs-seed{seed}")
        ours_dir = runs / f"modified-dqn-seed{seed}"
        policies = {"modified-dqn": load_policy(ours_dir / "best.pt")}
        results["curves"].setdefault("modified-dqn", []).append(_curve(ours_dir / "episodes.csv"))
        if config.ppo:
            from memphis_sumo.experiments.ppo_baseline import PPOPolicy

            ppo_dir = runs / f"ppo-seed{seed}"
            policies["ppo"] = PPOPolicy(ppo_dir / "ppo.zip")
            results["curves"].setdefault("ppo", []).append(_curve(ppo_dir / "episodes.csv"))
        for algo in policies:
            run_dir = ours_dir if algo == "modified-dqn" else runs / f"ppo-seed{seed}"
            stats = _training(run_dir / "episodes.csv")
            results["training"].append({"algo": algo, "seed": seed, **stats})
        for name, holdout in zip(names, config.holdout, strict=True):
            ours = _evaluate_ours(
                ours_dir / "best.pt",
                holdout,
                config.episodes,
                runs / f"eval-{name}-modified-dqn-seed{seed}.json",
            )
            results["commands"].append(ours["command"])
            summaries = {"modified-dqn": ours}
            if config.ppo:
                summaries["ppo"] = evaluate_on(policies["ppo"], holdout, config.episodes)
            for algo, summary in summaries.items():
                results["rows"].append(
                    {
                        "circuit": name,
                        "algo": algo,
                        "seed": seed,
                        **{k: summary[k] for k in _ROW_KEYS},
                    }
                )
                if seed == config.seeds[0]:
                    results["maps"][(name, algo)] = _trajectory(policies[algo], holdout)
    from memphis_sumo.experiments.feasibility import lap_counts

    for name, holdout in zip(names, config.holdout, strict=True):
        [scripted] = lap_counts(holdout, episodes=config.episodes, seed=EVAL_SEED)
        results["rows"].append(
            {
                "circuit": name,
                "algo": "scripted driver",
                "seed": "-",
                "lap_completion_rate": scripted.laps / scripted.episodes,
                "mean_progress": scripted.mean_progress,
                "crashes_per_km": scripted.crashes_per_km,
                "episodes": scripted.episodes,
            }
        )
    with atomic_directory(Path(config.out), "report") as tmp:
        write_report(tmp, config, results)
    return Path(config.out)


_ROW_KEYS = ("lap_completion_rate", "mean_progress", "crashes_per_km", "episodes")
