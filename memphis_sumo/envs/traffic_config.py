"""The [traffic] stage config: how the ego meets SUMO traffic (backend, warm-up, sensing, actions).

Kept apart from the env module so scenario files validate without importing SUMO or numba.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

ACTION_SETS = ("steer", "steer+speed", "speed")


@dataclass(frozen=True)
class TrafficConfig:
    """SUMO traffic around the ego car; `enabled = false` means the plain track env."""

    enabled: bool = True
    backend: Literal["libsumo", "traci"] = "libsumo"
    gui: bool = False  # sumo-gui through traci
    warmup_s: float = 120.0  # traffic simulated before the ego enters  [s]
    context_radius_m: float = 80.0  # SUMO vehicles within this radius become obstacles  [m]
    speed_actions: bool = False  # 5 actions: left, right, straight, faster, slower
    min_speed_mps: float = 2.0  # speed range of the speed-action set  [m/s]
    max_speed_mps: float = 15.0
    speed_delta_mps: float = 1.0  # change per faster/slower action  [m/s]
    max_steps: int | None = None  # episode step limit (None: the track env's)
    duration_s: float | None = None  # restart SUMO past this sim time (None: the routes' end)
    sumo_seed: int = 0  # sumo --seed (driver randomness); reset(seed=s) uses s instead
    spawn_clearance_m: float = 5.0  # a spawn needs this gap to every SUMO vehicle  [m]
    restart_each_episode: bool = False  # fresh SUMO + warm-up on every reset (slow, exact)
    # -- sharing the road (issue 12); the defaults keep the paper's game in traffic --------
    # the ego is a SUMO vehicle on the circuit's route (moveToXY keepRoute=3), so SUMO's
    # junction logic accounts for it and reports its next signal; False: a one-edge route
    ego_route: bool = False
    # 'steer': LEFT, RIGHT, STRAIGHT at constant speed; 'steer+speed': 9 actions, action
    # a = steer + 3 * change with steer a % 3 as in 'steer' and change a // 3 in
    # (0 keep, 1 accelerate, 2 brake) by the ego vType's accel/decel; speed in [0, min(vType
    # max speed, lane limit)] (needs ego_route); the yaw rate stays yaw_rate_deg_s, so the
    # turning radius grows with speed (tighter when slower), shrinking to 0 below 2 m/s.
    # 'speed': the 3 speed changes alone (0 keep, 1 accelerate, 2 brake); the env steers along
    # the route's lane centreline itself (pure pursuit, the same yaw-rate limit), as Flow's RL
    # vehicles and HighwayEnv's meta-actions leave lane keeping to a controller (needs ego_route)
    action_set: Literal["steer", "steer+speed", "speed"] = "steer"
    observe_speed: bool = False  # append speed / speed_norm_mps to the observation
    speed_norm_mps: float = 20.0  # [m/s]
    # append the next signal on the route: its state (0 green/none, 0.5 yellow, 1 red) and
    # the distance to its stop line / signal_range_m (1 beyond it or none); needs ego_route
    observe_signal: bool = False
    signal_range_m: float = 100.0  # [m]
    # append the vehicle ahead on the route (a car's radar: SUMO's leader within
    # leader_range_m): its bumper-to-bumper gap / leader_range_m (1 for none) and its speed /
    # speed_norm_mps (0 for none); needs ego_route
    observe_leader: bool = False
    leader_range_m: float = 60.0  # [m], at most context_radius_m (the leader's speed is read there)
    end_on_red: bool = False  # a red-light violation terminates the episode
    # reward: None keeps the track env's (+reward_step per step, reward_crash on collision);
    # a number pays this per metre of progress along the route (standing still earns 0)
    reward_progress_per_m: float | None = None
    reward_collision: float | None = None  # None: the track env's reward_crash
    reward_red_light: float = -10.0  # per red-light violation (counted with ego_route)
    # per step closing in on the vehicle ahead: reward_ttc * (1 - ttc / ttc_margin_s) while
    # the time to collision (info['ttc_s']) is below ttc_margin_s; 0 = off; needs ego_route
    reward_ttc: float = 0.0
    ttc_margin_s: float = 2.0  # [s]
    timeout_s: float | None = None  # episode time-out in simulated seconds (None: max_steps)
    # SUMO's own collision check on (--collision.action warn, mingap-factor 0: touching
    # bumpers, not the minGap SUMO counts by default): info['sumo_colliding'] lists
    # the vehicles it flags (a cross-check of ours; costs a call per step)
    sumo_collisions: bool = False

    def validate(self) -> None:
        if self.gui and self.backend != "traci":
            raise ValueError("gui = true needs backend = 'traci' (libsumo has no GUI)")
        if self.warmup_s < 0:
            raise ValueError(f"warmup_s must be >= 0, got {self.warmup_s}")
        if self.context_radius_m <= 0:
            raise ValueError(f"context_radius_m must be > 0, got {self.context_radius_m}")
        if not 0 < self.min_speed_mps <= self.max_speed_mps:
            raise ValueError("need 0 < min_speed_mps <= max_speed_mps")
        if self.speed_delta_mps <= 0:
            raise ValueError(f"speed_delta_mps must be > 0, got {self.speed_delta_mps}")
        if self.spawn_clearance_m < 0:
            raise ValueError(f"spawn_clearance_m must be >= 0, got {self.spawn_clearance_m}")
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {self.max_steps}")
        if self.duration_s is not None and self.duration_s <= self.warmup_s:
            raise ValueError("duration_s must exceed warmup_s")
        if self.action_set not in ACTION_SETS:
            raise ValueError(
                f"action_set: expected one of {', '.join(map(repr, ACTION_SETS))}, "
                f"got {self.action_set!r}"
            )
        if self.action_set != "steer" and self.speed_actions:
            raise ValueError("give either speed_actions = true or action_set, not both")
        needs_route = {
            f"action_set = {self.action_set!r}": self.action_set != "steer",
            "observe_signal": self.observe_signal,
            "observe_leader": self.observe_leader,
            "reward_ttc": self.reward_ttc != 0.0,
            "end_on_red": self.end_on_red,
        }
        for what, on in needs_route.items():
            if on and not self.ego_route:
                raise ValueError(f"{what} needs ego_route = true (the ego on its SUMO route)")
        if self.leader_range_m > self.context_radius_m:
            raise ValueError(
                f"leader_range_m ({self.leader_range_m}) must be <= context_radius_m "
                f"({self.context_radius_m})"
            )
        if self.reward_ttc > 0:
            raise ValueError(f"reward_ttc is a penalty: expected <= 0, got {self.reward_ttc}")
        for name in ("speed_norm_mps", "signal_range_m", "leader_range_m", "ttc_margin_s"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.timeout_s is not None and self.timeout_s <= 0:
            raise ValueError(f"timeout_s must be > 0, got {self.timeout_s}")

    @property
    def speed_control(self) -> bool:
        """Whether the agent sets the ego's speed (the 'steer+speed' and 'speed' sets)."""
        return self.action_set in ("steer+speed", "speed")

    @property
    def signals_required(self) -> bool:
        """Whether the scenario needs traffic lights on its net."""
        return self.observe_signal or self.end_on_red
