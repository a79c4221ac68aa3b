"""What each observation column is, so agents can treat rays, the steering level and the rest
differently (the log transform is for distances only; the priority rule reads rays and steering).

Columns are always in this order: `rays` distance readings (distance / range, sensor 0
leftmost), then the steering level if `steer_levels > 0`, then `route` route cues, then the
speed if `speed` (the track env's speed control), then whatever else the env appends (the
traffic env's speed and signal). Envs publish theirs as
`metadata["obs_layout"]`; checkpoints store it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

STEER_LEVELS_MAX = 64


@dataclass(frozen=True)
class ObsLayout:
    """The observation's columns: `rays` readings, a steering column when steer_levels > 0,
    then `route` route cues, then a speed column when `speed` is 1."""

    rays: int
    steer_levels: int = 0  # "rate" steering's levels a side; 0: no steering column
    route: int = 0  # route-cue columns after the steering column
    speed: int = 0  # 1: the speed over the top speed after those (speed_feature)

    @property
    def steer_column(self) -> int | None:
        return self.rays if self.steer_levels > 0 else None

    @property
    def size(self) -> int:
        """Columns this layout names (an env may append more after them)."""
        return self.rays + (1 if self.steer_levels > 0 else 0) + self.route + self.speed

    def to_dict(self) -> dict[str, int]:
        return {
            "rays": self.rays,
            "steer_levels": self.steer_levels,
            "route": self.route,
            "speed": self.speed,
        }

    @classmethod
    def from_dict(cls, data: Any, obs_size: int, where: str) -> ObsLayout:
        """A stored layout, checked against the observation size; None (an older checkpoint):
        every column is a ray reading, as before layouts were recorded."""
        if data is None:
            return cls(rays=obs_size)
        data = {"route": 0, "speed": 0, **data} if isinstance(data, dict) else data
        ok = isinstance(data, dict) and all(
            isinstance(data.get(k), int) and not isinstance(data.get(k), bool)
            for k in ("rays", "steer_levels", "route", "speed")
        )
        if ok:
            layout = cls(data["rays"], data["steer_levels"], data["route"], data["speed"])
            ok = (
                1 <= layout.rays <= obs_size
                and 0 <= layout.steer_levels <= STEER_LEVELS_MAX
                and 0 <= layout.route
                and layout.speed in (0, 1)
                and layout.size <= obs_size
            )
        if not ok:
            raise ValueError(
                f"{where}: obs_layout {data!r}: expected {{'rays': 1..{obs_size}, "
                f"'steer_levels': 0..{STEER_LEVELS_MAX}, 'route': >= 0, 'speed': 0 or 1}} "
                f"fitting {obs_size} observation columns"
            )
        return layout


def steer_feature(level: int, levels: int) -> float:
    """The steering column's value for a level in [-levels, levels]: 0 full right, 0.5 straight,
    1 full left (inside the [0, 1] box of the other readings)."""
    return 0.5 + 0.5 * level / levels


def route_feature(bearing_rad: float) -> float:
    """A route cue's value: the bearing of the route point ahead relative to the heading, in
    (-pi, pi], as 0.5 + 0.5 * bearing / pi (0.5 dead ahead, above 0.5 to the left)."""
    return 0.5 + 0.5 * bearing_rad / math.pi


def speed_feature(speed_mps: float, max_speed_mps: float) -> float:
    """The speed column's value: the speed over the top speed, in (0, 1]."""
    return speed_mps / max_speed_mps


def layout_of(env: Any, obs_size: int) -> ObsLayout:
    """The layout an env (single or vector) publishes; without one every column is a ray."""
    layout = getattr(env, "metadata", {}).get("obs_layout")
    return layout if isinstance(layout, ObsLayout) else ObsLayout(rays=obs_size)
