"""The [traffic] stage config: how the ego meets SUMO traffic (backend, warm-up, sensing, actions).

Kept apart from the env module so scenario files validate without importing SUMO or numba.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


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
