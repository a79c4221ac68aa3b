"""`memphis-sumo traffic`: run a trained model (or the priority rule) amid SUMO traffic."""

from __future__ import annotations

import argparse
from pathlib import Path

DEFAULT_SEED = 30_000  # distinct from training's and evaluate's seeds


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "traffic",
        help="run a policy in a SUMO traffic scenario (libsumo or traci, optional sumo-gui)",
        description=(
            "Run greedy episodes of a trained model, or of the rule-based priority policy, "
            "in the SUMO traffic a scenario file describes: the car's pose is pushed into SUMO "
            "every step and nearby SUMO vehicles are obstacles its sensors see. Prints a table "
            "and optionally writes JSON (episodes, mean_reward, mean_progress, "
            "lap_completion_rate, collisions_road, collisions_vehicle, mean_vehicles_nearby, "
            "max_vehicles_running, per_episode) and a GIF/MP4 of the first episode."
        ),
    )
    p.add_argument(
        "--scenario",
        type=Path,
        required=True,
        help="scenario TOML file with a [traffic] table (e.g. scenarios/rush_hour.toml)",
    )
    who = p.add_mutually_exclusive_group(required=True)
    who.add_argument("--model", type=Path, help="checkpoint of a trained agent (.pt)")
    who.add_argument(
        "--policy",
        choices=("priority", "speed-aware"),
        help="a rule-based policy instead of a model: 'priority' (the paper's priority rule, "
        "steering only; not with action_set 'speed', where the env steers) or 'speed-aware' "
        "(the rule braking for a vehicle, a bend or a red light ahead; needs action_set "
        "'steer+speed' or 'speed', observe_speed and observe_signal)",
    )
    p.add_argument(
        "--backend",
        default=None,
        help="SUMO control API: 'libsumo' (in-process, fast) or 'traci' (socket; needed for "
        "--gui) (default: the scenario's, libsumo in the bundled ones)",
    )
    p.add_argument(
        "--gui", action="store_true", help="show the run in sumo-gui (implies --backend traci)"
    )
    p.add_argument("--episodes", type=int, default=3, help="episodes to run (default: 3)")
    p.add_argument(
        "--seed",
        type=int,
        default=DEFAULT_SEED,
        help=f"episode k is reset with seed SEED + k, which also seeds SUMO (default: {DEFAULT_SEED})",
    )
    p.add_argument(
        "--sumo-driver",
        action="store_true",
        help="also drive one lap per episode seed with SUMO's own driver model on the "
        "circuit's route in the same traffic (the anchor: its lap time, speed, collisions)",
    )
    p.add_argument("--json", type=Path, default=None, help="write the summary to this JSON file")
    p.add_argument(
        "--video",
        type=Path,
        default=None,
        help="write the first episode as a .gif or .mp4 (road mask, traffic, ego, rays)",
    )
    p.set_defaults(func=run)


def speed_aware_policy(env):
    """The speed-aware rule for `env` (`experiments.traffic_baselines.speed_aware_policy`)."""
    from memphis_sumo.experiments.traffic_baselines import speed_aware_policy as rule

    return rule(env)


def load_agent(model: Path | None, policy: str | None, obs_size: int, n_actions: int, env=None):
    """The acting policy: a checkpoint's greedy policy, checked against the env's sizes, or
    a rule by name (`experiments.traffic_baselines.rule_policy`)."""
    from memphis_sumo.errors import UserError

    if model is None:
        from memphis_sumo.experiments.traffic_baselines import rule_policy

        return rule_policy(policy, env)
    from memphis_sumo.agents.checkpoint import load_policy

    agent = load_policy(model, obs_size=obs_size)
    net = getattr(agent, "net", None)
    model_actions = getattr(net, "n_actions", 3)
    if model_actions != n_actions:
        raise UserError(
            f"{model}: model has {model_actions} actions, but the environment takes {n_actions}"
        )
    return agent


def run(args: argparse.Namespace) -> int:
    from memphis_sumo.atomic import atomic_write_json
    from memphis_sumo.checks import check_seed
    from memphis_sumo.errors import UserError
    from memphis_sumo.experiments.traffic_runs import evaluate_in_traffic
    from memphis_sumo.outputs import check_output_file
    from memphis_sumo.report.traffic_report import traffic_table
    from memphis_sumo.report.video import check_video_path
    from memphis_sumo.scenario import load_scenario, make_env
    from memphis_sumo.sumo.backend import check_backend_name

    if args.episodes < 1:
        raise UserError(f"--episodes: expected an integer >= 1, got {args.episodes}")
    if args.backend is not None:
        check_backend_name(args.backend, "--backend")
        if args.gui and args.backend != "traci":
            raise UserError("--gui: sumo-gui needs --backend traci")
    check_seed(args.seed, count=args.episodes)
    check_video_path(args.video)
    check_output_file(args.video, "--video")  # before the run, not after it
    check_output_file(args.json, "--json")
    if args.model is not None and not args.model.is_file():
        raise UserError(f"{args.model}: checkpoint not found")
    scenario = load_scenario(args.scenario)
    if not scenario.has_traffic:
        raise UserError(
            f"{args.scenario}: the scenario has no SUMO traffic ([traffic] enabled = false); "
            "use `memphis-sumo evaluate --scenario` for the empty track"
        )
    print(f"scenario {scenario.name}: {scenario.description}")
    print("preparing the network and the track (cached after the first run) ...")
    env = make_env(
        scenario,
        render_mode="rgb_array" if args.video is not None else None,
        backend=args.backend,
        gui=True if args.gui else None,
        render_view="follow",
    )
    try:
        agent = load_agent(
            args.model,
            args.policy,
            int(env.observation_space.shape[0]),
            int(env.action_space.n),
            env,
        )
        print(
            f"running {args.episodes} episode(s) with {getattr(agent, 'name', 'policy')} "
            f"on {env.traffic.backend} (each episode starts after {env.traffic.warmup_s:g} s "
            "of warm-up traffic, simulated once per seed and cached) ..."
        )
        summary = evaluate_in_traffic(
            agent,
            env,
            args.episodes,
            args.seed,
            sumo_driver=args.sumo_driver,
            video=args.video,
            scenario=str(args.scenario),
            policy=str(args.model) if args.model is not None else args.policy,
            backend=env.traffic.backend,
        )
    finally:
        env.close()
    print(traffic_table(summary))
    if args.video is not None:
        print(f"wrote {args.video}")
    if args.json is not None:
        atomic_write_json(args.json, summary)
        print(f"wrote {args.json}")
    return 0
