"""A scripted driver for the track env: pure pursuit on the circuit centreline, discrete actions.

It aims at the centreline point `lookahead_m` ahead of the car's projection and turns LEFT or
RIGHT when the curvature pure pursuit asks for needs more than half the car's yaw rate. It shows
that the env's defaults make the circuit drivable, and gives a baseline for the agents.
"""

from __future__ import annotations

import math

import numpy as np

from memphis_sumo.envs.actions import LEFT, RIGHT, STRAIGHT
from memphis_sumo.sim.progress import progress_kernel


class PurePursuit:
    """act(x_m, y_m, heading_rad) -> LEFT | RIGHT | STRAIGHT for a car of the given speed/yaw rate."""

    def __init__(
        self, circuit, speed_mps: float, yaw_rate_deg_s: float, lookahead_m: float = 6.0
    ) -> None:
        self.circuit = circuit
        self.speed_mps = float(speed_mps)
        self.yaw_rate = math.radians(yaw_rate_deg_s)
        self.lookahead_m = float(lookahead_m)
        self._cx = np.ascontiguousarray(circuit.centreline_m[:, 0], dtype=np.float64)
        self._cy = np.ascontiguousarray(circuit.centreline_m[:, 1], dtype=np.float64)
        self._s = np.ascontiguousarray(circuit.s_m, dtype=np.float64)
        self._hint = -1

    def reset(self) -> None:
        self._hint = -1

    def act(self, x_m: float, y_m: float, heading_rad: float) -> int:
        s, self._hint = progress_kernel(self._cx, self._cy, self._s, x_m, y_m, self._hint, 16)
        tx, ty, _ = self.circuit.pose_at(s + self.lookahead_m)
        alpha = math.atan2(ty - y_m, tx - x_m) - heading_rad
        alpha = math.atan2(math.sin(alpha), math.cos(alpha))
        dist = max(math.hypot(tx - x_m, ty - y_m), 1e-6)
        wanted = self.speed_mps * 2.0 * math.sin(alpha) / dist  # yaw rate [rad/s]
        if wanted > 0.5 * self.yaw_rate:
            return LEFT
        if wanted < -0.5 * self.yaw_rate:
            return RIGHT
        return STRAIGHT

    def act_info(self, info: dict) -> int:
        """act() on an env info dict (x_m, y_m, heading_rad)."""
        return self.act(info["x_m"], info["y_m"], info["heading_rad"])
