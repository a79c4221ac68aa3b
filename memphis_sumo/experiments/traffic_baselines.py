"""The rule baselines in traffic next to the anchor: the speed-aware rule, the paper's priority
rule and SUMO's own driver on the same scenario and seeds, one summary each. The demo's traffic
stage and `scripts/traffic_learning.py` (docs/results/traffic/) use it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from memphis_sumo.errors import UserError

RULES = ("speed-aware", "priority")


def speed_aware_policy(env: Any) -> Any:
    """The speed-aware rule for a traffic env whose observation carries speed and signal: the
    lane-keeping rule with "rate" steering (the lanes scenarios), else the priority rule with
    braking."""
    from memphis_sumo.agents.priority import SpeedAwarePriorityPolicy

    t, c = env.traffic, env.config
    if not (t.speed_control and t.observe_speed and t.observe_signal):
        raise UserError(
            "--policy speed-aware: the scenario's [traffic] needs action_set = 'steer+speed' "
            "or 'speed', observe_speed = true and observe_signal = true"
        )
    ray_range_m = c.max_range_px * env.world.m_per_px
    if c.steering == "rate" or t.action_set == "speed":  # the lane rule (agents/lane_rule.py)
        from memphis_sumo.agents.lane_rule import LaneKeepingPolicy

        rule = LaneKeepingPolicy(
            c.num_sensors, c.sensor_spacing_deg, ray_range_m, t.speed_norm_mps,
            t.signal_range_m, c.yaw_rate_deg_s, c.steer_levels, c.dt_s,
            steering=t.action_set != "speed",
            leader_range_m=t.leader_range_m if t.observe_leader else None,
        )  # fmt: skip
    else:
        if t.observe_leader:
            raise UserError(
                "--policy speed-aware: with observe_leader the rule needs [env] steering = "
                "'rate' or action_set = 'speed'"
            )
        rule = SpeedAwarePriorityPolicy(
            c.num_sensors, ray_range_m, t.speed_norm_mps, t.signal_range_m
        )
    layout = c.obs_layout
    return RaysAndTraffic(rule, layout) if layout.size > layout.rays else rule


class RaysAndTraffic:
    """A rule that reads the rays and the traffic env's speed and signal, on an env that also
    observes the steering level or route cues between them (the lane-keeping rule counts its
    own steering level): those columns are dropped before it acts."""

    def __init__(self, policy: Any, layout: Any) -> None:
        self.policy, self.layout = policy, layout
        self.name = policy.name
        self.obs_size = policy.obs_size + layout.size - layout.rays

    def reset(self) -> None:
        if hasattr(self.policy, "reset"):
            self.policy.reset()

    def act(self, obs: Any) -> Any:
        rows = np.asarray(obs).reshape(-1, self.obs_size)
        kept = np.concatenate([rows[:, : self.layout.rays], rows[:, self.layout.size :]], axis=1)
        return self.policy.act(kept)


def rules_for(env: Any) -> tuple[str, ...]:
    """The rules that can drive `env`: the priority rule steers, so not the 'speed' set."""
    return ("speed-aware",) if env.traffic.action_set == "speed" else RULES


def rule_policy(name: str, env: Any) -> Any:
    """A rule by name for `env`: 'speed-aware' or 'priority' (steering only, at the kept
    speed: actions 0..2 steer in the 'steer' and 'steer+speed' sets)."""
    from memphis_sumo.agents.priority import PriorityPolicy

    if name == "speed-aware":
        return speed_aware_policy(env)
    if name == "priority":
        if env.traffic.action_set == "speed":
            raise UserError(
                "--policy priority: the priority rule steers, and the scenario's action_set "
                "'speed' leaves steering to the env (use 'speed-aware')"
            )
        return PriorityPolicy(env.config.obs_layout)
    raise UserError(f"policy: expected one of {', '.join(RULES)}, got {name!r}")


def sumo_driver_laps(env: Any, episodes: int, seed: int) -> list[Any]:
    """One lap of SUMO's driver per episode seed (`seed + k`) in `env`'s traffic."""
    from memphis_sumo.experiments.sumo_driver import run_sumo_driver

    return [run_sumo_driver(env.unwrapped, seed + k) for k in range(episodes)]


def run_rule_baselines(
    scenario_path: Path,
    episodes: int,
    seed: int,
    *,
    rules: tuple[str, ...] | None = None,
    driver: list[Any] | None = None,
    videos: dict[str, Path] | None = None,
    progress_bar: bool = True,
) -> tuple[dict[str, dict[str, Any]], list[Any]]:
    """Each rule's summary (with the SUMO driver's laps as the anchor) on `scenario_path`,
    episodes reset with `seed + k`; `driver` reuses laps already driven in the same traffic
    (same net, routes, warm-up and seeds), else they are driven here. `rules` None: those
    that can drive the scenario (`rules_for`). `videos` maps a rule to
    a GIF of its first episode. Returns the summaries by rule and the driver's laps."""
    from memphis_sumo.experiments.traffic_runs import run_traffic_episodes, summarise_traffic
    from memphis_sumo.scenario import load_scenario, make_env

    scenario = load_scenario(scenario_path)
    if not scenario.has_traffic:
        raise UserError(f"{scenario_path}: the scenario has no SUMO traffic")
    videos = videos or {}
    summaries: dict[str, dict[str, Any]] = {}
    env = make_env(scenario, render_mode="rgb_array" if videos else None, render_view="follow")
    try:
        backend = env.traffic.backend
        if driver is None:
            driver = sumo_driver_laps(env, episodes, seed)
        for name in rules if rules is not None else rules_for(env):
            runs, rate = run_traffic_episodes(
                rule_policy(name, env), env, episodes, seed, video=videos.get(name),
                progress_bar=progress_bar,
            )  # fmt: skip
            summaries[name] = summarise_traffic(
                runs, driver, scenario=str(scenario_path), scenario_name=scenario.name,
                policy=name, backend=backend, seed=seed, env_steps_per_s=rate,
            )  # fmt: skip
    finally:
        env.close()
    return summaries, driver
