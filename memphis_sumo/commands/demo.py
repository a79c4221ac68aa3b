"""`memphis-sumo demo`: the whole pipeline on the embedded map, ending in a report directory."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

DEFAULT_OUT = Path("reports") / "demo"
DEFAULT_TRAIN_MINUTES = 8.0
EVAL_SEED = 20_000
TRAFFIC_SEED = 30_000


def register(subparsers: argparse._SubParsersAction) -> None:
    from memphis_sumo import paths

    p = subparsers.add_parser(
        "demo",
        help="build, rasterise, train, evaluate and drive in traffic; write a report",
        description=(
            "The main job on the embedded (approximate) University of Memphis map: build the "
            "SUMO network, rasterise the campus_loop circuit, train the modified DQN (tuned "
            "profile) for a few minutes, evaluate it greedily, run it in a SUMO traffic "
            "scenario, and write a report directory (report.md, map.png, learning_curve.png, "
            "trajectory.png, traffic.gif, JSON summaries, the training run) whose path it prints."
        ),
    )
    p.add_argument(
        "--train-minutes",
        type=float,
        default=DEFAULT_TRAIN_MINUTES,
        help=f"training wall-time budget in minutes (default: {DEFAULT_TRAIN_MINUTES:g})",
    )
    p.add_argument(
        "--out", type=Path, default=DEFAULT_OUT, help=f"report directory (default: {DEFAULT_OUT})"
    )
    p.add_argument("--seed", type=int, default=0, help="training seed (default: 0)")
    p.add_argument(
        "--eval-episodes",
        type=int,
        default=20,
        help="greedy evaluation episodes on the empty circuit (default: 20)",
    )
    p.add_argument(
        "--traffic-scenario",
        type=Path,
        default=paths.SCENARIOS_DIR / "rush_hour.toml",
        help="traffic scenario to drive the trained car in (default: scenarios/rush_hour.toml)",
    )
    p.add_argument(
        "--traffic-episodes",
        type=int,
        default=3,
        help="episodes in traffic, for the model and the priority rule each (default: 3)",
    )
    p.set_defaults(func=run)


def _stage(n: int, text: str) -> float:
    print(f"[{n}/6] {text} ...", flush=True)
    return time.perf_counter()


def run(args: argparse.Namespace) -> int:
    from memphis_sumo.outputs import check_output_dir

    check_output_dir(args.out, "report")  # never replace a directory demo did not write
    import json
    import shutil

    import numpy as np
    import torch

    from memphis_sumo.atomic import atomic_directory, atomic_write_bytes
    from memphis_sumo.errors import UserError
    from memphis_sumo.scenario import load_scenario

    if not args.train_minutes > 0:
        raise UserError(f"--train-minutes: expected a positive number, got {args.train_minutes}")
    for name in ("eval_episodes", "traffic_episodes"):
        if getattr(args, name) < 1:
            raise UserError(f"--{name.replace('_', '-')}: expected an integer >= 1")
    scenario = load_scenario(args.traffic_scenario)
    if not scenario.has_traffic:
        raise UserError(f"{args.traffic_scenario}: --traffic-scenario needs SUMO traffic")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a directory")
    torch.set_num_threads(1)
    timings: dict[str, float] = {}
    started = time.perf_counter()

    from memphis_sumo.agents.algorithms import make_config
    from memphis_sumo.agents.checkpoint import load_policy
    from memphis_sumo.agents.envs import env_factories
    from memphis_sumo.agents.evaluate import evaluate_policy, run_episode, summarise
    from memphis_sumo.agents.priority import PriorityPolicy
    from memphis_sumo.agents.train import TrainConfig, train
    from memphis_sumo.report.demo_report import demo_markdown
    from memphis_sumo.report.plots import reward_curves, trajectory_plot
    from memphis_sumo.report.table import evaluation_table
    from memphis_sumo.report.traffic_report import run_traffic_episodes, summarise_traffic
    from memphis_sumo.sumo.build import BuildConfig, build_network
    from memphis_sumo.track.build import RasteriseConfig, ensure_track

    with atomic_directory(out) as tmp:
        t = _stage(1, "building the SUMO network of the embedded map (cached after the first run)")
        build = build_network(BuildConfig(), progress=True)
        counts = dict(build.counts)
        net_summary = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in counts.items())
        print(f"      {build.net_file}: {net_summary}")
        timings["build network"] = time.perf_counter() - t

        t = _stage(2, "rasterising the campus_loop circuit")
        track = ensure_track(RasteriseConfig())
        preview = Path(track.directory) / "preview.png" if track.directory else None
        if preview is not None and preview.is_file():
            shutil.copyfile(preview, tmp / "map.png")
        h, w = track.mask.shape
        print(
            f"      {track.directory}: {w} x {h} px at {track.transform.m_per_px:g} m/px, "
            f"circuit {track.circuit.length_m:.0f} m"
        )
        timings["rasterise"] = time.perf_counter() - t

        t = _stage(
            3, f"training modified-dqn (tuned profile) for {args.train_minutes:g} min on the track"
        )
        make_env, make_vec = env_factories(None, random_spawn=True)
        config = TrainConfig(
            agent=make_config("modified-dqn", "tuned"),
            seed=args.seed,
            episodes=1_000_000,
            max_minutes=args.train_minutes,
            env_options={"random_spawn": True},
        )
        run_dir = tmp / "run"
        result = train(config, run_dir, make_env, make_vec, progress_bar=True)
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
        timings["train"] = time.perf_counter() - t

        t = _stage(4, f"evaluating the trained model greedily ({args.eval_episodes} episodes)")
        model = run_dir / "best.pt" if (run_dir / "best.pt").is_file() else run_dir / "last.pt"
        policy = load_policy(model)
        env = make_env()
        try:
            results = evaluate_policy(policy, env, args.eval_episodes, EVAL_SEED, progress_bar=True)
            evaluation = summarise(results)
            best = max(range(len(results)), key=lambda k: (results[k].progress, -k))
            shown = run_episode(policy, env, EVAL_SEED + best, record_trajectory=True)
        finally:
            env.close()
        evaluation_text = evaluation_table(evaluation)
        print(evaluation_text)
        tf = track.transform
        extent = (tf.x_min_m, tf.x_max_m, tf.y_min_m, tf.y_max_m)
        trajectory_plot(
            track.mask,
            extent,
            np.asarray(shown.trajectory_m),
            tmp / "trajectory.png",
            title=f"Evaluation episode (seed {EVAL_SEED + best}): progress {shown.progress:.2f}",
            centreline_m=track.circuit.centreline_m,
            caption="approximate map of the University of Memphis campus streets",
        )
        timings["evaluate"] = time.perf_counter() - t

        t = _stage(
            5,
            f"driving the trained model in SUMO traffic: {scenario.name} "
            f"({args.traffic_episodes} episodes, then the priority rule on the same seeds)",
        )
        env = scenario.make_env(render_mode="rgb_array", render_view="follow")
        try:
            runs, rate = run_traffic_episodes(
                policy, env, args.traffic_episodes, TRAFFIC_SEED, video=tmp / "traffic.gif"
            )
            backend = env.backend.name
        finally:
            env.close()
        traffic = summarise_traffic(
            runs, scenario=str(args.traffic_scenario), scenario_name=scenario.name,
            policy=str(model.name), backend=backend, env_steps_per_s=rate,
        )  # fmt: skip
        env = scenario.make_env()
        try:
            base_runs, _ = run_traffic_episodes(
                PriorityPolicy(int(env.observation_space.shape[0])),
                env,
                args.traffic_episodes,
                TRAFFIC_SEED,
            )
        finally:
            env.close()
        baseline = summarise_traffic(base_runs, policy="priority", backend=backend)
        print(
            f"      model: mean progress {traffic['mean_progress']:.3f}, collisions "
            f"{traffic['collisions_road']} road / {traffic['collisions_vehicle']} vehicle, max "
            f"{traffic['max_vehicles_running']} SUMO vehicles running; priority rule: mean "
            f"progress {baseline['mean_progress']:.3f}"
        )
        timings["traffic"] = time.perf_counter() - t

        t = _stage(6, "writing the report")
        training = {
            "algo": "modified-dqn",
            "profile": "tuned",
            "seed": args.seed,
            "episodes": result.episodes,
            "steps": result.global_step,
            "minutes": result.elapsed_s / 60.0,
            "budget_minutes": args.train_minutes,
            "laps": laps,
        }
        for name, data in (
            ("evaluation.json", evaluation),
            ("traffic.json", {"model": traffic, "priority": baseline}),
            ("training.json", training),
        ):
            atomic_write_bytes(tmp / name, (json.dumps(data, indent=2) + "\n").encode())
        timings["report"] = time.perf_counter() - t
        timings["total"] = time.perf_counter() - started
        files = {
            "map": "map.png",
            "curve": "learning_curve.png",
            "trajectory": "trajectory.png",
            "gif": "traffic.gif",
        }
        text = demo_markdown(
            network={"net_file": str(build.net_file), "summary": net_summary or "built"},
            track={
                "name": track.circuit.name,
                "mode": track.mode,
                "length_m": track.circuit.length_m,
                "m_per_px": track.transform.m_per_px,
                "size": f"{w} x {h} px",
            },
            training=training,
            evaluation=evaluation,
            evaluation_text=evaluation_text,
            traffic=traffic,
            traffic_baseline=baseline,
            files=files,
            timings_s=timings,
        )
        (tmp / "report.md").write_text(text)
    print(f"report: {out / 'report.md'}  (took {(time.perf_counter() - started) / 60:.1f} min)")
    return 0
