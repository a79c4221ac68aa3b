"""A scripted driver for the track env: pure pursuit on the circuit centreline, discrete actions.

It aims at the centreline point `lookahead_m` ahead of the car's projection and asks for the
yaw rate pure pursuit gives. With the paper's steering it turns LEFT or RIGHT when that needs
more than half the car's yaw rate. With "rate" steering (`steer_levels > 0`) it steps the
car's yaw-rate level toward the wanted one (it mirrors the level: the env starts every
episode at 0 and changes it only by its actions). It shows that a circuit is drivable with
the env's settings and gives a baseline for the agents; `envs.planner` adds a look-ahead to it
for the feasibility checks (where it would crash, on narrow streets, it steers around).
"""

from __future__ import annotations

import math

import numpy as np

from memphis_sumo.envs.actions import LEFT, RIGHT, STRAIGHT
from memphis_sumo.sim.progress import progress_kernel

RATE_LOOKAHEAD_M = 7.0  # "rate" steering: aim farther ahead, the yaw rate takes steps to change


SMOOTH_M = 6.0  # "rate" steering: follow the centreline averaged over this arc length


def smoothed(circuit, window_m: float):
    """The circuit with its centreline resampled every 0.5 m and averaged over `window_m` of
    arc length (a closed moving average): junction pivots and lane-count steps become curves
    a car can follow. `window_m` <= 0: the circuit itself."""
    if window_m <= 0:
        return circuit
    from memphis_sumo.track.circuit import Circuit

    n = max(int(circuit.length_m / 0.5), 8)
    pts = circuit.pose_at(np.arange(n) * circuit.length_m / n)[:, :2]
    k = max(int(window_m / (circuit.length_m / n)), 1)
    kernel = np.ones(k) / k
    ring = np.concatenate([pts[-k:], pts, pts[:k]])
    avg = np.stack([np.convolve(ring[:, i], kernel, mode="same")[k:-k] for i in (0, 1)], 1)
    return Circuit.from_centreline(circuit.name, circuit.edges, avg)


CURVE_SPAN_M = 3.0  # the speed profile reads the heading change over this much arc length
CURVE_MARGIN = 0.7  # ... and asks for at most this share of the yaw rate to follow it
PROFILE_STEP_M = 0.5  # ... every this many metres of the path


def speed_profile(
    path, yaw_rate_rad_s: float, top_mps: float, floor_mps: float, decel_mps2: float
) -> tuple[np.ndarray, np.ndarray]:
    """(s_m, speed_mps) along `path`: the speed at which a car of this yaw rate can follow it
    (at most CURVE_MARGIN x yaw rate x the radius of the next CURVE_SPAN_M), lowered before each
    bend so that braking at `decel_mps2` reaches it; the textbook velocity profile, so that a
    driver with speed control slows down for a bend in time, not in it."""
    n = max(int(path.length_m / PROFILE_STEP_M), 8)
    ds = path.length_m / n
    s = np.arange(n) * ds
    span = max(int(round(CURVE_SPAN_M / ds)), 1)
    heading = path.pose_at(s)[:, 2]
    ring = np.unwrap(np.concatenate([heading, heading[:span]]))
    curvature = np.abs(ring[span:] - ring[:n]) / (span * ds)
    v = np.clip(CURVE_MARGIN * yaw_rate_rad_s / np.maximum(curvature, 1e-9), floor_mps, top_mps)
    for _ in range(2):  # backwards round the ring twice: braking distance across the start
        for i in range(n - 1, -1, -1):
            ahead = v[(i + 1) % n]
            v[i] = min(v[i], math.sqrt(ahead * ahead + 2.0 * decel_mps2 * ds))
    return np.append(s, path.length_m), np.append(v, v[0])


ROUTE_SPEED_HOLD_M = 10.0  # route_speed_profile: a bend's speed holds this far past it


def route_speed_profile(
    circuit, yaw_rate_rad_s: float, top_mps: float, floor_mps: float, decel_mps2: float
) -> tuple[np.ndarray, np.ndarray]:
    """(s_m, speed_mps) along the circuit's centreline for a car that keeps its speed to the
    route (`TrackEnvConfig.speed_by = "route"`): the slower of the speed profiles of the raw
    centreline (whose hairpins smoothing would round off wider than the road) and of the
    smoothed one pure pursuit follows, held ROUTE_SPEED_HOLD_M past each bend (in a U-bend the
    car's projection can jump ahead onto the straight branch it turns into)."""
    limits = (yaw_rate_rad_s, top_mps, floor_mps, decel_mps2)
    s_m, v_mps = speed_profile(circuit, *limits)
    path_s_m, path_v_mps = speed_profile(smoothed(circuit, SMOOTH_M), *limits)
    # the smoothed path is a little shorter than the centreline: compare fractions of a lap
    v_mps = np.minimum(v_mps, np.interp(s_m / s_m[-1], path_s_m / path_s_m[-1], path_v_mps))
    ring = v_mps[:-1]  # the last sample repeats the first
    hold = int(round(ROUTE_SPEED_HOLD_M / (s_m[1] - s_m[0])))
    held = np.min([np.roll(ring, k) for k in range(hold + 1)], axis=0)
    return s_m, np.append(held, held[0])


class PurePursuit:
    """act(x_m, y_m, heading_rad) -> LEFT | RIGHT | STRAIGHT for a car of the given speed/yaw rate."""

    def __init__(
        self,
        circuit,
        speed_mps: float,
        yaw_rate_deg_s: float,
        lookahead_m: float | None = None,
        steer_levels: int = 0,
        smooth_m: float | None = None,
    ) -> None:
        """`steer_levels` 0: the paper's steering; n > 0: "rate" steering with n levels a side.
        `lookahead_m` None: 6 m for the paper's steering, RATE_LOOKAHEAD_M for "rate".
        `smooth_m` None: SMOOTH_M for "rate" steering, the raw centreline for the paper's."""
        self.circuit = circuit
        self.speed_mps = float(speed_mps)
        self.yaw_rate = math.radians(yaw_rate_deg_s)
        self.steer_levels = int(steer_levels)
        if lookahead_m is None:
            lookahead_m = RATE_LOOKAHEAD_M if self.steer_levels > 0 else 6.0
        self.lookahead_m = float(lookahead_m)
        if smooth_m is None:
            smooth_m = SMOOTH_M if self.steer_levels > 0 else 0.0
        self.path = smoothed(circuit, smooth_m)
        self._cx = np.ascontiguousarray(self.path.centreline_m[:, 0], dtype=np.float64)
        self._cy = np.ascontiguousarray(self.path.centreline_m[:, 1], dtype=np.float64)
        self._s = np.ascontiguousarray(self.path.s_m, dtype=np.float64)
        self._hint = -1
        self._level = 0
        self.s_m = 0.0  # where the car projected onto the path at the last call
        self._profile: tuple[np.ndarray, np.ndarray] | None = None

    def use_speed_profile(self, top_mps: float, floor_mps: float, decel_mps2: float) -> None:
        """Give `target_speed_mps` a `speed_profile` of the path for a car with these limits."""
        self._profile = speed_profile(self.path, self.yaw_rate, top_mps, floor_mps, decel_mps2)

    def target_speed_mps(self) -> float:
        """The speed profile's speed where the car projected at the last call (needs
        `use_speed_profile`)."""
        return float(np.interp(self.s_m, *self._profile))

    @classmethod
    def for_env(cls, env, lookahead_m: float | None = None) -> PurePursuit:
        """The driver matching a MemphisTrackEnv's circuit, speed, yaw rate and steering."""
        cfg = env.config
        levels = cfg.steer_levels if cfg.steering == "rate" else 0
        return cls(env.track.circuit, cfg.speed_mps, cfg.yaw_rate_deg_s, lookahead_m, levels)

    def reset(self) -> None:
        self._hint = -1
        self._level = 0

    @property
    def hint(self) -> int:
        """The centreline segment its progress search starts from (-1: search all)."""
        return self._hint

    def sync(self, level: int, hint: int | None = None) -> None:
        """Mirror the car's steering `level` from now on (another driver may have moved it),
        and start the progress search at segment `hint` if given."""
        self._level = int(level)
        if hint is not None:
            self._hint = int(hint)

    def wanted_yaw_rate(self, x_m: float, y_m: float, heading_rad: float) -> float:
        """Pure pursuit's yaw rate [rad/s] toward the aim point (positive = left)."""
        s, self._hint = progress_kernel(self._cx, self._cy, self._s, x_m, y_m, self._hint, 16)
        self.s_m = s
        tx, ty = self.path.point_at(s + self.lookahead_m)
        alpha = math.atan2(ty - y_m, tx - x_m) - heading_rad
        alpha = math.atan2(math.sin(alpha), math.cos(alpha))
        dist = max(math.hypot(tx - x_m, ty - y_m), 1e-6)
        return self.speed_mps * 2.0 * math.sin(alpha) / dist

    def act(self, x_m: float, y_m: float, heading_rad: float) -> int:
        wanted = self.wanted_yaw_rate(x_m, y_m, heading_rad)
        if self.steer_levels <= 0:
            if wanted > 0.5 * self.yaw_rate:
                return LEFT
            if wanted < -0.5 * self.yaw_rate:
                return RIGHT
            return STRAIGHT
        n = self.steer_levels
        target = min(max(round(wanted / self.yaw_rate * n), -n), n)
        if target > self._level:
            self._level += 1
            return LEFT
        if target < self._level:
            self._level -= 1
            return RIGHT
        return STRAIGHT

    def act_info(self, info: dict) -> int:
        """act() on an env info dict (x_m, y_m, heading_rad)."""
        return self.act(info["x_m"], info["y_m"], info["heading_rad"])


def drive_episodes(env, driver: PurePursuit, episodes: int, seed: int) -> list[dict]:
    """Run `episodes` episodes of `driver` on `env` (seeds seed, seed + 1, ...); the last info
    of each (lap_completed, collision, progress, x_m, y_m, steps ...)."""
    out = []
    for episode in range(episodes):
        _, info = env.reset(seed=seed + episode)
        driver.reset()
        while True:
            _, _, term, trunc, info = env.step(driver.act_info(info))
            if term or trunc:
                break
        out.append(info)
    return out
