"""The demo: the whole pipeline on the embedded map (build, rasterise, train, evaluate, drive
in traffic), one stage function each, ending in a report directory written atomically."""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from memphis_sumo.atomic import atomic_directory, atomic_write_bytes

EVAL_SEED = 20_000
TRAFFIC_SEED = 30_000
STAGES = 6


@dataclass(frozen=True)
class DemoConfig:
    """What the demo runs: training budget and seed, episodes, the traffic scenario."""

    out: Path
    traffic_scenario: Path
    train_minutes: float = 8.0
    seed: int = 0
    eval_episodes: int = 20
    traffic_episodes: int = 3


def _stage(n: int, text: str) -> float:
    print(f"[{n}/{STAGES}] {text} ...", flush=True)
    return time.perf_counter()


def run_demo(config: DemoConfig) -> Path:
    """Run every stage into a temporary directory renamed to `config.out`; returns the report."""
    import torch

    from memphis_sumo.scenario import load_scenario

    scenario = load_scenario(config.traffic_scenario)
    torch.set_num_threads(1)
    timings: dict[str, float] = {}
    started = time.perf_counter()
    with atomic_directory(Path(config.out)) as tmp:
        t = _stage(1, "building the SUMO network of the embedded map (cached after the first run)")
        network = _build_network()
        timings["build network"] = time.perf_counter() - t

        t = _stage(2, "rasterising the campus_loop circuit")
        track, track_info = _rasterise(tmp)
        timings["rasterise"] = time.perf_counter() - t

        t = _stage(
            3, f"training modified-dqn (tuned) for {config.train_minutes:g} min on the track"
        )
        model, training = _train(config, tmp)
        timings["train"] = time.perf_counter() - t

        t = _stage(4, f"evaluating the trained model greedily ({config.eval_episodes} episodes)")
        evaluation, evaluation_text = _evaluate(config, model, track, tmp)
        timings["evaluate"] = time.perf_counter() - t

        t = _stage(
            5,
            f"driving the trained model in SUMO traffic: {scenario.name} "
            f"({config.traffic_episodes} episodes, then the priority rule on the same seeds)",
        )
        traffic, baseline = _drive_in_traffic(config, scenario, model, tmp)
        timings["traffic"] = time.perf_counter() - t

        t = _stage(6, "writing the report")
        for name, data in (
            ("evaluation.json", evaluation),
            ("traffic.json", {"model": traffic, "priority": baseline}),
            ("training.json", training),
        ):
            atomic_write_bytes(tmp / name, (json.dumps(data, indent=2) + "\n").encode())
        timings["report"] = time.perf_counter() - t
        timings["total"] = time.perf_counter() - started
        _write_markdown(tmp, network, track_info, training, evaluation, evaluation_text,
                        traffic, baseline, timings)  # fmt: skip
    return Path(config.out) / "report.md"


def _build_network() -> dict[str, str]:
    from memphis_sumo.sumo.build import BuildConfig, build_network

    build = build_network(BuildConfig(), progress=True)
    summary = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in dict(build.counts).items())
    print(f"      {build.net_file}: {summary}")
    return {"net_file": str(build.net_file), "summary": summary or "built"}


def _rasterise(tmp: Path) -> tuple[Any, dict[str, Any]]:
    from memphis_sumo.track import RasteriseConfig, ensure_track

    track = ensure_track(RasteriseConfig())
    preview = Path(track.directory) / "preview.png" if track.directory else None
    if preview is not None and preview.is_file():
        shutil.copyfile(preview, tmp / "map.png")
    h, w = track.mask.shape
    print(
        f"      {track.directory}: {w} x {h} px at {track.transform.m_per_px:g} m/px, "
        f"circuit {track.circuit.length_m:.0f} m"
    )
    info = {
        "name": track.circuit.name,
        "mode": track.mode,
        "length_m": track.circuit.length_m,
        "m_per_px": track.transform.m_per_px,
        "size": f"{w} x {h} px",
    }
    return track, info


def _train(config: DemoConfig, tmp: Path) -> tuple[Path, dict[str, Any]]:
    from memphis_sumo.agents.algorithms import make_config
    from memphis_sumo.agents.train import TrainConfig, train
    from memphis_sumo.report.plots import reward_curves
    from memphis_sumo.scenario import env_factories

    make_env, make_vec = env_factories(None, random_spawn=True)
    train_config = TrainConfig(
        agent=make_config("modified-dqn", "tuned"),
        seed=config.seed,
        episodes=1_000_000,
        max_minutes=config.train_minutes,
        env_options={"random_spawn": True},
    )
    run_dir = tmp / "run"
    result = train(train_config, run_dir, make_env, make_vec, progress_bar=True)
    rewards = [float(row["reward"]) for row in result.history]
    laps = sum(bool(row["lap_completed"]) for row in result.history)
    print(
        f"      {result.episodes} episodes, {result.global_step} steps in "
        f"{result.elapsed_s / 60:.1f} min, {laps} training laps"
    )
    reward_curves(
        {"modified-dqn (tuned)": [rewards]},
        tmp / "learning_curve.png",
        title="Reward per episode while training (moving average)",
    )
    model = run_dir / "best.pt" if (run_dir / "best.pt").is_file() else run_dir / "last.pt"
    training = {
        "algo": "modified-dqn",
        "profile": "tuned",
        "seed": config.seed,
        "episodes": result.episodes,
        "steps": result.global_step,
        "minutes": result.elapsed_s / 60.0,
        "budget_minutes": config.train_minutes,
        "laps": laps,
    }
    return model, training


def _evaluate(config: DemoConfig, model: Path, track: Any, tmp: Path) -> tuple[dict, str]:
    from memphis_sumo.agents.checkpoint import load_policy
    from memphis_sumo.agents.evaluate import evaluate_policy, run_episode, summarise
    from memphis_sumo.report.plots import trajectory_plot
    from memphis_sumo.report.table import evaluation_table
    from memphis_sumo.scenario import env_factories

    policy = load_policy(model)
    env = env_factories(None, random_spawn=True)[0]()
    try:
        results = evaluate_policy(policy, env, config.eval_episodes, EVAL_SEED, progress_bar=True)
        evaluation = summarise(results)
        best = max(range(len(results)), key=lambda k: (results[k].progress, -k))
        shown = run_episode(policy, env, EVAL_SEED + best, record_trajectory=True)
    finally:
        env.close()
    text = evaluation_table(evaluation)
    print(text)
    tf = track.transform
    trajectory_plot(
        track.mask,
        (tf.x_min_m, tf.x_max_m, tf.y_min_m, tf.y_max_m),
        np.asarray(shown.trajectory_m),
        tmp / "trajectory.png",
        title=f"Evaluation episode (seed {EVAL_SEED + best}): progress {shown.progress:.2f}",
        centreline_m=track.circuit.centreline_m,
        caption="approximate map of the University of Memphis campus streets",
    )
    return evaluation, text


def _drive_in_traffic(config: DemoConfig, scenario: Any, model: Path, tmp: Path):
    """The model in traffic (with a GIF of its first episode), then the priority rule."""
    from memphis_sumo.agents.checkpoint import load_policy
    from memphis_sumo.agents.priority import PriorityPolicy
    from memphis_sumo.experiments.traffic_runs import run_traffic_episodes, summarise_traffic
    from memphis_sumo.scenario import make_env

    env = make_env(scenario, render_mode="rgb_array", render_view="follow")
    try:
        runs, rate = run_traffic_episodes(
            load_policy(model), env, config.traffic_episodes, TRAFFIC_SEED,
            video=tmp / "traffic.gif",
        )  # fmt: skip
        backend = env.backend.name
    finally:
        env.close()
    traffic = summarise_traffic(
        runs, scenario=str(config.traffic_scenario), scenario_name=scenario.name,
        policy=str(model.name), backend=backend, env_steps_per_s=rate,
    )  # fmt: skip
    env = make_env(scenario)
    try:
        rule = PriorityPolicy(int(env.observation_space.shape[0]))
        base_runs, _ = run_traffic_episodes(rule, env, config.traffic_episodes, TRAFFIC_SEED)
    finally:
        env.close()
    baseline = summarise_traffic(base_runs, policy="priority", backend=backend)
    print(
        f"      model: mean progress {traffic['mean_progress']:.3f}, collisions "
        f"{traffic['collisions_road']} road / {traffic['collisions_vehicle']} vehicle, max "
        f"{traffic['max_vehicles_running']} SUMO vehicles running; priority rule: mean "
        f"progress {baseline['mean_progress']:.3f}"
    )
    return traffic, baseline


def _write_markdown(tmp: Path, network, track_info, training, evaluation, evaluation_text,
                    traffic, baseline, timings) -> None:  # fmt: skip
    from memphis_sumo.report.demo_report import demo_markdown

    files = {
        "map": "map.png",
        "curve": "learning_curve.png",
        "trajectory": "trajectory.png",
        "gif": "traffic.gif",
    }
    text = demo_markdown(
        network=network,
        track=track_info,
        training=training,
        evaluation=evaluation,
        evaluation_text=evaluation_text,
        traffic=traffic,
        traffic_baseline=baseline,
        files=files,
        timings_s=timings,
    )
    (tmp / "report.md").write_text(text)
