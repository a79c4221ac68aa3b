"""The speed-aware rule for "rate" steering and the 'steer+speed' action set, or for the
'speed' set (the env steers; the rule's speed part alone) (issue 12).

Steering is pure pursuit on the rays: the lane's centre ahead is the midpoint of the two rays
`pairs` away from the middle one (the +-20 deg pair by default), a ray that looks into an
opening counting at most `open_m` beyond its partner (else a right turn's opening pulls the car
into the inner corner); the curvature that reaches that point, times a gain that grows as the
front ray shortens (a bend ahead: `bend_m` / front distance), gives the wanted yaw rate. LEFT /
RIGHT move the env's steering level one step toward it, a sigma-delta residual making the levels
average to it (the rule counts the level itself: it is not observed; `reset()` zeroes it).
Speed: the stopping distance to what the front rays see (a vehicle, or the wall of a bend,
which is how it slows before corners), `turn_mps` while the wanted turn needs a full level, a
creep speed unless something is within `creep_gap_m`, a stop before a red (or stoppable
yellow) light's stop line; the env caps the speed at the lane's limit. Tuned by hand on
light_traffic_lanes seeds 30000-30004.
"""

from __future__ import annotations

import math

import numpy as np

from memphis_sumo.envs.actions import LEFT, RIGHT, STRAIGHT

KEEP, ACCELERATE, BRAKE = 0, 1, 2  # speed changes of the 'steer+speed' set (a = steer + 3 * c)


class LaneKeepingPolicy:
    """Keep the lane, slow for bends and vehicles, stop for red lights (`--policy speed-aware`
    on a scenario with `steering = "rate"`, or with action_set 'speed' and `steering=False`).
    The observation: the rays (sensor 0 leftmost), speed / speed_norm_mps, signal state (0 go,
    0.5 yellow, 1 red), distance / signal_range_m; with `leader_range_m` also the vehicle ahead
    (gap / range, speed), and the rule brakes for the nearer of it and what the front rays see."""

    name = "speed-aware"

    def __init__(
        self,
        num_sensors: int,
        sensor_spacing_deg: float,
        ray_range_m: float,
        speed_norm_mps: float,
        signal_range_m: float,
        yaw_rate_deg_s: float,
        steer_levels: int,
        dt_s: float,
        *,
        cruise_mps: float = 8.0,
        turn_mps: float = 3.0,
        min_mps: float = 1.5,
        comfort_decel_mps2: float = 1.5,
        gap_m: float = 3.0,
        creep_gap_m: float = 1.5,
        stop_line_m: float = 1.5,
        cap_m: float = 12.0,
        gain: float = 0.3,
        bend_m: float = 30.0,
        open_m: float = 6.0,
        pairs: tuple[int, ...] = (2,),
        max_decel_mps2: float = 4.5,
        accel_mps2: float = 2.6,
        steering: bool = True,
        leader_range_m: float | None = None,
    ) -> None:
        self.n = int(num_sensors)
        self.leader_range_m = leader_range_m  # None: no leader columns in the observation
        self.obs_size = self.n + 3 + (2 if leader_range_m is not None else 0)
        spacing = math.radians(sensor_spacing_deg)
        self.angles = np.array([spacing * ((self.n - 1) / 2 - i) for i in range(self.n)])
        self.ray_range_m = float(ray_range_m)
        self.speed_norm_mps = float(speed_norm_mps)
        self.signal_range_m = float(signal_range_m)
        self.yaw_rate = math.radians(yaw_rate_deg_s)
        self.levels = int(steer_levels)
        self.dt = float(dt_s)
        self.cruise_mps, self.turn_mps, self.min_mps = cruise_mps, turn_mps, min_mps
        self.decel, self.max_decel, self.accel = comfort_decel_mps2, max_decel_mps2, accel_mps2
        self.gap_m, self.creep_gap_m, self.stop_line_m = gap_m, creep_gap_m, stop_line_m
        self.cap_m = float(cap_m)
        self.gain = float(gain)
        self.bend_m = float(bend_m)
        self.open_m = float(open_m)
        self.pairs = tuple(int(i) for i in pairs)
        self.steering = bool(steering)
        self.level = 0
        self.residual = 0.0

    def reset(self) -> None:
        """A new episode: the env's steering level starts at 0."""
        self.level = 0
        self.residual = 0.0

    def target(self, d: np.ndarray) -> tuple[float, float]:
        """(x forward, y left) [m] of the lane's estimated centre ahead, in the car's frame."""
        a, n = self.angles, self.n
        xs, ys = [], []
        for i in self.pairs:  # a side that opens counts at most open_m beyond the other
            j = n - 1 - i
            di = min(d[i], self.cap_m, d[j] + self.open_m)
            dj = min(d[j], self.cap_m, d[i] + self.open_m)
            xs.append(0.5 * (di * math.cos(a[i]) + dj * math.cos(a[j])))
            ys.append(0.5 * (di * math.sin(a[i]) + dj * math.sin(a[j])))
        return max(float(np.mean(xs)), 0.5), float(np.mean(ys))

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions, one per row of `obs` (one car: the level it counts is that car's): 0..8
        (steer + 3 * change), or with `steering=False` (the 'speed' set, the env steers)
        the change 0..2 alone."""
        rows = np.asarray(obs, dtype=np.float64).reshape(-1, self.obs_size)
        return np.array([self._act_one(r) for r in rows], dtype=np.int64)

    def _act_one(self, row: np.ndarray) -> int:
        n = self.n
        d = row[:n] * self.ray_range_m
        v = float(row[n]) * self.speed_norm_mps
        mid = float(d[(n - 1) // 2 : n // 2 + 1].min())
        if self.leader_range_m is not None:  # the vehicle ahead on the route, round bends too
            mid = min(mid, float(row[n + 3]) * self.leader_range_m)
        if not self.steering:
            return self._speed_change(mid, v, row, turn=0.0)
        x, y = self.target(d)
        gain = self.gain * max(1.0, self.bend_m / max(mid, 0.5))  # a wall ahead: a bend
        wanted = gain * max(v, self.min_mps) * 2.0 * y / (x * x + y * y)  # [rad/s]
        exact = max(-1.0, min(1.0, wanted / self.yaw_rate)) * self.levels
        goal = int(round(exact + self.residual))  # sigma-delta: levels average to `exact`
        steer = STRAIGHT
        if goal > self.level:
            steer, self.level = LEFT, self.level + 1
        elif goal < self.level:
            steer, self.level = RIGHT, self.level - 1
        self.residual = max(-1.0, min(1.0, self.residual + exact - self.level))
        return steer + 3 * self._speed_change(mid, v, row, turn=abs(exact))

    def _speed_change(self, mid: float, v: float, row: np.ndarray, turn: float) -> int:
        """KEEP, ACCELERATE or BRAKE toward the speed allowed by what is ahead at `mid` metres,
        the wanted turn (in steering levels) and the next signal."""
        n = self.n
        stop_state, sig_d = float(row[n + 1]), float(row[n + 2]) * self.signal_range_m
        allowed = min(self.cruise_mps, math.sqrt(2.0 * self.decel * max(mid - self.gap_m, 0.0)))
        if turn >= 1.0:
            allowed = min(allowed, self.turn_mps)
        if mid > self.creep_gap_m:  # creep on: a bend's wall ahead is no reason to stop
            allowed = max(allowed, self.min_mps)
        stop = stop_state >= 1.0 or (stop_state == 0.5 and sig_d > v * v / (2.0 * self.max_decel))
        if stop and sig_d < self.signal_range_m:
            room = max(sig_d - self.stop_line_m, 0.0)
            allowed = min(allowed, math.sqrt(2.0 * self.decel * room))
        if v > allowed:
            return BRAKE
        if v + self.accel * self.dt <= allowed:
            return ACCELERATE
        return KEEP
