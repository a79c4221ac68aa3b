"""`memphis-sumo demo`: the whole pipeline on the embedded map, ending in a report directory."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

DEFAULT_OUT = Path("reports") / "demo"
DEFAULT_TRAIN_MINUTES = 8.0
DEFAULT_TRAFFIC_TRAIN_MINUTES = 3.0


def register(subparsers: argparse._SubParsersAction) -> None:
    from memphis_sumo import paths

    p = subparsers.add_parser(
        "demo",
        help="build, rasterise, train, evaluate and drive in traffic; write a report",
        description=(
            "The main job on the embedded (approximate) University of Memphis map: build the "
            "SUMO network, rasterise the campus_loop circuit, train the modified DQN (tuned "
            "profile) for a few minutes, evaluate it greedily, train a second model in the "
            "traffic scenario's lanes counterpart (own lane, pedals, signals), run both in SUMO "
            "traffic next to the priority rule, the speed-aware rule and SUMO's own driver, and "
            "write a report directory (report.md, map.png, learning_curve.png, trajectory.png, "
            "traffic.gif, traffic_rule.gif, traffic_learned.gif, JSON summaries, the training "
            "runs) whose path it prints."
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
        "--rule-scenario",
        type=Path,
        default=None,
        help="scenario with speed control and signals where the speed-aware rule drives, in "
        "the same traffic (default: the traffic scenario's '<name>_lanes.toml' beside it, "
        "e.g. scenarios/rush_hour_lanes.toml; none if there is no such file)",
    )
    p.add_argument(
        "--traffic-train-minutes",
        type=float,
        default=DEFAULT_TRAFFIC_TRAIN_MINUTES,
        help="minutes of training a second model (double DQN) in the --rule-scenario's "
        "traffic, driving the pedals while the env keeps the lane, with 2 SUMO worker "
        f"processes; 0 skips it (default: {DEFAULT_TRAFFIC_TRAIN_MINUTES:g})",
    )
    p.add_argument(
        "--traffic-episodes",
        type=int,
        default=3,
        help="episodes in traffic, for the model, each rule and SUMO's driver (default: 3)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from memphis_sumo.outputs import check_output_dir

    check_output_dir(args.out, "report")  # never replace a directory demo did not write
    from memphis_sumo.checks import check_number, check_seed
    from memphis_sumo.errors import UserError
    from memphis_sumo.experiments.demo import DemoConfig, run_demo
    from memphis_sumo.scenario import load_scenario

    check_number(args.train_minutes, "--train-minutes", above=0, maximum=7 * 24 * 60)
    check_seed(args.seed)
    check_number(
        args.traffic_train_minutes, "--traffic-train-minutes", minimum=0, maximum=7 * 24 * 60
    )
    for name in ("eval_episodes", "traffic_episodes"):
        if getattr(args, name) < 1:
            raise UserError(f"--{name.replace('_', '-')}: expected an integer >= 1")
    check_model_fits(load_scenario(args.traffic_scenario), args.traffic_scenario)
    rule_scenario = args.rule_scenario or lanes_counterpart(args.traffic_scenario)
    if rule_scenario is not None:
        check_rule_fits(load_scenario(rule_scenario), rule_scenario)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a directory")
    started = time.perf_counter()
    config = DemoConfig(
        out=out,
        traffic_scenario=args.traffic_scenario,
        rule_scenario=rule_scenario,
        train_minutes=args.train_minutes,
        seed=args.seed,
        eval_episodes=args.eval_episodes,
        traffic_episodes=args.traffic_episodes,
        traffic_train_minutes=args.traffic_train_minutes,
    )
    report = run_demo(config)
    print(f"report: {report}  (took {(time.perf_counter() - started) / 60:.1f} min)")
    return 0


def lanes_counterpart(traffic_scenario: Path) -> Path | None:
    """`<name>_lanes.toml` beside the traffic scenario (rush_hour.toml -> rush_hour_lanes.toml),
    if there is one: the same traffic with the lanes corridor, speed control and signals."""
    path = Path(traffic_scenario)
    candidate = path.with_name(f"{path.stem}_lanes{path.suffix}")
    return candidate if candidate.is_file() and candidate != path else None


def check_model_fits(scenario, path: Path) -> None:
    """The demo's model (trained on the empty track: 3 steering actions, rays only) must be
    able to drive the traffic scenario."""
    from memphis_sumo.errors import UserError

    if not scenario.has_traffic:
        raise UserError(f"{path}: --traffic-scenario needs SUMO traffic")
    t = scenario.traffic
    if t.action_set != "steer" or t.speed_actions or t.observe_speed or t.observe_signal:
        raise UserError(
            f"{path}: --traffic-scenario: expected the track's actions and observation (the "
            "demo's model cannot brake or see signals); give a speed-control scenario as "
            "--rule-scenario"
        )


def check_rule_fits(scenario, path: Path) -> None:
    """The speed-aware rule needs traffic, speed control and the signal observation."""
    from memphis_sumo.errors import UserError

    t = scenario.traffic if scenario.has_traffic else None
    if t is None or not (t.speed_control and t.observe_speed and t.observe_signal):
        raise UserError(
            f"{path}: --rule-scenario: expected SUMO traffic with action_set = 'steer+speed' "
            "or 'speed', observe_speed = true and observe_signal = true"
        )
