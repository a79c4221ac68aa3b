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
STAGES = 7
TRAFFIC_ALGO = "double-dqn"  # the traffic stage's learner (the modified DQN's bias steers)


@dataclass(frozen=True)
class DemoConfig:
    """What the demo runs: training budget and seed, episodes, the traffic scenario the model
    drives and the one (same traffic, speed control and signals) the speed-aware rule drives."""

    out: Path
    traffic_scenario: Path
    rule_scenario: Path | None = None  # where the speed-aware rule drives (speed + signals)
    train_minutes: float = 8.0
    seed: int = 0
    eval_episodes: int = 20
    traffic_episodes: int = 3
    # minutes of training a second model in rule_scenario's traffic (--num-envs 2); 0: none
    traffic_train_minutes: float = 3.0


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

        traffic_model, traffic_training = None, None
        t = _stage(5, _traffic_training_text(config))
        if config.rule_scenario is not None and config.traffic_train_minutes > 0:
            traffic_model, traffic_training = _train_in_traffic(config, tmp)
        timings["train in traffic"] = time.perf_counter() - t

        rule_text = (
            f", the speed-aware rule in {config.rule_scenario.stem}" if config.rule_scenario else ""
        )
        if traffic_model is not None:
            rule_text += " next to the model trained there"
        t = _stage(
            6,
            f"driving the trained model in SUMO traffic: {scenario.name} "
            f"({config.traffic_episodes} episodes; then on the same seeds the priority rule"
            f"{rule_text} and SUMO's own driver)",
        )
        traffic = _drive_in_traffic(config, scenario, model, tmp, traffic_model)
        if traffic_training is not None:
            traffic["learned_in_traffic"]["training"] = traffic_training
        timings["traffic"] = time.perf_counter() - t

        t = _stage(7, "writing the report")
        for name, data in (
            ("evaluation.json", evaluation),
            ("traffic.json", traffic),
            ("training.json", training),
        ):
            atomic_write_bytes(tmp / name, (json.dumps(data, indent=2) + "\n").encode())
        timings["report"] = time.perf_counter() - t
        timings["total"] = time.perf_counter() - started
        _write_markdown(tmp, network, track_info, training, evaluation, evaluation_text,
                        traffic, timings)  # fmt: skip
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


def _traffic_training_text(config: DemoConfig) -> str:
    if config.rule_scenario is None or config.traffic_train_minutes <= 0:
        return "training in traffic: skipped (no lanes scenario, or --traffic-train-minutes 0)"
    return (
        f"training {TRAFFIC_ALGO} (tuned) for {config.traffic_train_minutes:g} min in SUMO "
        f"traffic on {config.rule_scenario.stem} (2 SUMO worker processes)"
    )


def _train_in_traffic(config: DemoConfig, tmp: Path) -> tuple[Path, dict[str, Any]]:
    """A model trained where the speed-aware rule drives (own lane, pedals, signals): the
    traffic recipe of docs/results/traffic with the demo's budget."""
    from memphis_sumo.agents.algorithms import make_config
    from memphis_sumo.agents.train import TrainConfig, train
    from memphis_sumo.scenario import env_factories

    scenario = str(config.rule_scenario)
    make_env, make_vec = env_factories(Path(scenario))
    train_config = TrainConfig(
        agent=make_config(TRAFFIC_ALGO, "tuned", traffic=True),
        seed=config.seed,
        episodes=1_000_000,
        max_minutes=config.traffic_train_minutes,
        num_envs=2,
        eval_every_steps=20_000,
        eval_episodes=10,
        confirm_episodes=20,
        scenario=scenario,
    )
    run_dir = tmp / "run_traffic"
    result = train(train_config, run_dir, make_env, make_vec, progress_bar=True)
    laps = sum(bool(row["lap_completed"]) for row in result.history)
    print(
        f"      {result.episodes} episodes, {result.global_step} steps in "
        f"{result.elapsed_s / 60:.1f} min, {laps} training laps"
    )
    model = run_dir / "best.pt" if (run_dir / "best.pt").is_file() else run_dir / "last.pt"
    return model, {
        "algo": TRAFFIC_ALGO,
        "profile": "tuned",
        "scenario": scenario,
        "seed": config.seed,
        "episodes": result.episodes,
        "steps": result.global_step,
        "minutes": result.elapsed_s / 60.0,
        "budget_minutes": config.traffic_train_minutes,
        "laps": laps,
    }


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


def _same_traffic(a: Any, b: Any) -> bool:
    """Whether two scenarios run the same SUMO traffic (net, routes, warm-up, step), so one
    set of SUMO-driver laps anchors both."""
    return (a.network, a.traffic.warmup_s, a.env.dt_s) == (
        b.network,
        b.traffic.warmup_s,
        b.env.dt_s,
    )


def _drive_in_traffic(
    config: DemoConfig, scenario: Any, model: Path, tmp: Path, traffic_model: Path | None
):
    """The model in traffic (with a GIF of its first episode), the priority rule on the same
    seeds, SUMO's driver, and on `config.rule_scenario` the speed-aware rule and the model
    trained there (GIFs too)."""
    from memphis_sumo.agents.checkpoint import load_policy
    from memphis_sumo.experiments.traffic_baselines import (
        rule_policy,
        run_rule_baselines,
        sumo_driver_laps,
    )
    from memphis_sumo.experiments.traffic_runs import run_traffic_episodes, summarise_traffic
    from memphis_sumo.scenario import load_scenario, make_env

    n, seed = config.traffic_episodes, TRAFFIC_SEED
    env = make_env(scenario, render_mode="rgb_array", render_view="follow")
    try:
        runs, rate = run_traffic_episodes(
            load_policy(model), env, n, seed, video=tmp / "traffic.gif"
        )
        base_runs, _ = run_traffic_episodes(rule_policy("priority", env), env, n, seed)
        driver = sumo_driver_laps(env, n, seed)
        backend = env.backend.name
    finally:
        env.close()
    meta = {"scenario": str(config.traffic_scenario), "scenario_name": scenario.name,
            "backend": backend, "seed": seed}  # fmt: skip
    out = {
        "model": summarise_traffic(
            runs, driver, policy=str(model.name), env_steps_per_s=rate, **meta
        ),
        "priority": summarise_traffic(base_runs, driver, policy="priority", **meta),
    }
    if config.rule_scenario is not None:
        rules, lanes_driver = run_rule_baselines(
            config.rule_scenario, n, seed, rules=("speed-aware",),
            driver=driver if _same_traffic(scenario, load_scenario(config.rule_scenario)) else None,
            videos={"speed-aware": tmp / "traffic_rule.gif"},
        )  # fmt: skip
        out["speed_aware"] = rules["speed-aware"]
        if traffic_model is not None:
            out["learned_in_traffic"] = _drive_learned(config, traffic_model, tmp, lanes_driver)
    out["sumo_driver"] = out["model"]["sumo_driver"]
    m = out["model"]
    line = (
        f"      model: mean progress {m['mean_progress']:.3f}, collisions "
        f"{m['collisions_road']} road / {m['collisions_vehicle']} vehicle, max "
        f"{m['max_vehicles_running']} SUMO vehicles running; priority rule: mean "
        f"progress {out['priority']['mean_progress']:.3f}"
    )
    if "speed_aware" in out:
        line += f"; speed-aware rule: laps {out['speed_aware']['lap_completion_rate']:.0%}"
    if "learned_in_traffic" in out:
        line += f"; model trained in traffic: laps {out['learned_in_traffic']['lap_completion_rate']:.0%}"
    d = out["sumo_driver"]
    print(
        f"{line}; SUMO driver: laps {d['lap_completion_rate']:.0%}, {d['mean_speed_mps']:.1f} m/s"
    )
    return out


def _drive_learned(config: DemoConfig, model: Path, tmp: Path, driver: list[Any]):
    """The traffic-trained model on the rule's scenario and seeds (a GIF of its first
    episode), against the same SUMO-driver laps as the rule."""
    from memphis_sumo.agents.checkpoint import load_policy
    from memphis_sumo.experiments.traffic_runs import run_traffic_episodes, summarise_traffic
    from memphis_sumo.scenario import load_scenario, make_env

    lanes = load_scenario(config.rule_scenario)
    env = make_env(lanes, render_mode="rgb_array", render_view="follow")
    try:
        runs, rate = run_traffic_episodes(
            load_policy(model), env, config.traffic_episodes, TRAFFIC_SEED,
            video=tmp / "traffic_learned.gif",
        )  # fmt: skip
        backend = env.backend.name
    finally:
        env.close()
    return summarise_traffic(
        runs, driver, policy=str(model.name), env_steps_per_s=rate, backend=backend,
        scenario=str(config.rule_scenario), scenario_name=lanes.name, seed=TRAFFIC_SEED,
    )  # fmt: skip


def _write_markdown(tmp: Path, network, track_info, training, evaluation, evaluation_text,
                    traffic, timings) -> None:  # fmt: skip
    from memphis_sumo.report.demo_report import demo_markdown

    files = {
        "map": "map.png",
        "curve": "learning_curve.png",
        "trajectory": "trajectory.png",
        "gif": "traffic.gif",
        "rule_gif": "traffic_rule.gif" if (tmp / "traffic_rule.gif").is_file() else "",
        "learned_gif": "traffic_learned.gif" if (tmp / "traffic_learned.gif").is_file() else "",
    }
    text = demo_markdown(
        network=network,
        track=track_info,
        training=training,
        evaluation=evaluation,
        evaluation_text=evaluation_text,
        traffic=traffic,
        files=files,
        timings_s=timings,
    )
    (tmp / "report.md").write_text(text)
