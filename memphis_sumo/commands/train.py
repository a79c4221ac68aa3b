"""`memphis-sumo train`: train one algorithm of the DQN family on the track (or a scenario)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from memphis_sumo.agents.algorithms import AgentConfig

ALGOS = ("dqn", "double-dqn", "modified-dqn", "vanilla-nn", "priority")
# Cars simulated side by side: the track env batches them in one process (replay, observations
# and the progress kernel grow with it; 10 million took ~10 GB and then failed); a traffic
# scenario runs one SUMO process per car, so there the bound follows the CPU cores.
MAX_NUM_ENVS = 1024
MAX_THREADS = 256


def max_traffic_envs() -> int:
    """Upper bound on --num-envs for a scenario with SUMO traffic: 4 per CPU core."""
    import os

    return 4 * (os.cpu_count() or 1)


def agent_config(algo: str, profile: str, items: list[str], scenario: Any = None) -> AgentConfig:
    """The profile's AgentConfig, then the scenario file's [agent] table, then `--agent
    FIELD=VALUE` overrides, checked like a config file (a UserError names the field, or the
    file, and what it expected)."""
    from memphis_sumo.agents.algorithms import layered_config
    from memphis_sumo.config import toml_value
    from memphis_sumo.errors import UserError

    flags = {}
    for item in items:
        field, sep, text = item.partition("=")
        field = field.strip()
        if not sep or not field:
            raise UserError(f"--agent {item!r}: expected FIELD=VALUE, e.g. learning_rate=1e-4")
        if field in ("algo", "profile"):
            raise UserError(f"--agent {field}: set it with --{field}")
        flags[field] = toml_value(text)
    table = getattr(scenario, "agent", {})
    return layered_config(
        algo,
        profile,
        [(f"{getattr(scenario, 'path', None)}: [agent]", table), ("--agent", flags)],
        traffic=bool(getattr(scenario, "has_traffic", False)),
    )


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "train",
        help="train a DQN-family agent on the campus track",
        description=(
            "Train one algorithm on MemphisTrack-v0 (random spawns on the circuit) or on the env "
            "a scenario file names. Writes config.json, episodes.csv, evaluations.csv (every "
            "periodic evaluation), TensorBoard logs (tb/), last.pt after every episode (atomic; what --resume continues from) and best.pt "
            "(best periodic greedy evaluation) into the run directory."
        ),
    )
    p.add_argument(
        "--algo",
        required=True,
        choices=ALGOS,
        help="dqn (the paper's DQN), double-dqn, modified-dqn (the paper's priority-based action "
        "selection on top of DQN), vanilla-nn (online, no replay, no target network), priority "
        "(the rule alone: no learning, episodes are only logged)",
    )
    p.add_argument(
        "--profile",
        choices=("paper", "tuned"),
        default="paper",
        help="hyperparameters: 'paper' (the paper's values, default) or 'tuned' (faster "
        "learning on a CPU; see memphis_sumo.agents.algorithms.TUNED)",
    )
    p.add_argument(
        "--agent",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override one AgentConfig field of the profile (and of the scenario file's "
        "[agent] table), e.g. --agent learning_rate=1e-4 --agent demo_steps=0 (repeatable; "
        "VALUE is read as TOML, else as a string; the fields and their meaning: "
        "memphis_sumo.agents.algorithms.AgentConfig)",
    )
    p.add_argument(
        "--scenario",
        type=Path,
        default=None,
        help="scenario TOML file naming the env (default: the empty campus loop track env); "
        "its [agent] table, if any, sets AgentConfig fields over --profile",
    )
    p.add_argument(
        "--episodes",
        type=int,
        default=None,
        help="training episodes (default: 1000, the paper's; unlimited when --max-minutes is "
        "given)",
    )
    p.add_argument(
        "--max-minutes",
        type=float,
        default=None,
        help="stop after this much wall time, evaluations included (default: no limit)",
    )
    p.add_argument("--seed", type=int, default=0, help="run seed: envs, torch, numpy (default: 0)")
    p.add_argument(
        "--out", type=Path, default=None, help="run directory (default: runs/<algo>-<seed>/)"
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out from its last.pt (only episodes in flight are lost)",
    )
    p.add_argument(
        "--num-envs",
        type=int,
        default=1,
        help="cars simulated in parallel by the batched env (default: 1)",
    )
    p.add_argument(
        "--max-episode-steps",
        type=int,
        default=None,
        help="track env time limit in steps (default: the env's, 3000; a lap is ~1800)",
    )
    p.add_argument(
        "--eval-every",
        type=int,
        default=5_000,
        help="greedy evaluation for best.pt every N env steps, and at the end; on the track "
        "the episodes run side by side in the batched env, so this is cheap (default: 5000)",
    )
    p.add_argument(
        "--eval-episodes",
        type=int,
        default=20,
        help="episodes per periodic evaluation, seeds 10000 + k (default: 20)",
    )
    p.add_argument(
        "--confirm-episodes",
        type=int,
        default=200,
        help="an evaluation that beats best.pt is re-run on this many more episodes (the "
        "seeds after --eval-episodes') and replaces best.pt only if it still beats it on all "
        "of them: the best of many short evaluations is an optimistic pick; 0 = off "
        "(default: 200)",
    )
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default: 1)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from memphis_sumo.agents.train import TrainConfig, train
    from memphis_sumo.checks import check_int, check_number, check_seed
    from memphis_sumo.errors import UserError
    from memphis_sumo.outputs import check_run_dir
    from memphis_sumo.scenario import env_factories, load_scenario

    if args.episodes is None:
        args.episodes = 1000 if args.max_minutes is None else 10**9
    for name in ("episodes", "num_envs", "eval_every", "threads"):
        if getattr(args, name) < 1:
            raise UserError(
                f"--{name.replace('_', '-')}: expected an integer >= 1, got {getattr(args, name)}"
            )
    check_number(args.max_minutes, "--max-minutes", above=0)
    check_seed(args.seed)
    check_int(args.threads, "--threads", minimum=1, maximum=MAX_THREADS)
    check_int(args.max_episode_steps, "--max-episode-steps", minimum=1)
    check_int(args.num_envs, "--num-envs", minimum=1, maximum=MAX_NUM_ENVS)
    scenario = load_scenario(args.scenario) if args.scenario is not None else None
    if scenario is not None and args.num_envs > max_traffic_envs():
        if scenario.has_traffic:
            raise UserError(
                f"--num-envs {args.num_envs}: expected at most {max_traffic_envs()} for a "
                "scenario with SUMO traffic (one SUMO process per car, 4 per CPU core)"
            )
    for name in ("eval_episodes", "confirm_episodes"):
        if getattr(args, name) < 0:
            raise UserError(
                f"--{name.replace('_', '-')}: expected an integer >= 0, got {getattr(args, name)}"
            )
    if args.eval_episodes + args.confirm_episodes > 10_000:
        raise UserError(
            "--eval-episodes + --confirm-episodes: expected at most 10000 (model selection uses "
            f"seeds 10000 + k, `evaluate` seeds from 20000), got "
            f"{args.eval_episodes + args.confirm_episodes}"
        )
    out = args.out if args.out is not None else Path("runs") / f"{args.algo}-{args.seed}"
    check_run_dir(out, "--out")
    overrides: dict = {"random_spawn": True}
    if args.max_episode_steps is not None:
        overrides["max_steps"] = args.max_episode_steps
    make_env, make_vec = env_factories(args.scenario, **overrides)
    make_eval_env, _ = env_factories(args.scenario, random_spawn=True)  # the env's own limit
    config = TrainConfig(
        agent=agent_config(args.algo, args.profile, args.agent, scenario),
        seed=args.seed,
        episodes=args.episodes,
        max_minutes=args.max_minutes,
        num_envs=args.num_envs,
        eval_every_steps=args.eval_every,
        eval_episodes=args.eval_episodes,
        confirm_episodes=args.confirm_episodes,
        scenario=None if args.scenario is None else str(args.scenario),
        env_options=overrides,
        torch_threads=args.threads,
    )
    result = train(
        config,
        out,
        make_env,
        make_vec,
        resume=args.resume,
        progress_bar=not args.no_progress,
        make_eval_env=make_eval_env,
    )
    laps = sum(row["lap_completed"] for row in result.history)
    print(
        f"trained {args.algo} ({args.profile}) for {result.episodes} episodes, "
        f"{result.global_step} steps in {result.elapsed_s / 60:.1f} min; {laps} training laps; "
        f"best eval score {result.best_score:.3f}"
    )
    print(f"run directory: {out}  (model: {out / 'best.pt'})")
    return 0
