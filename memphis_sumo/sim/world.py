"""N cars on one track: the preallocated arrays `batch_step` works on, and spawning.

Both gymnasium envs hold a `CarWorld` (the single env with N = 1), so the kernels, units and
state layout live in one place. Everything here is in pixels; metres only at the edges
(`CarParams` from the env config, `pose_m` for info).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from memphis_sumo.errors import UserError
from memphis_sumo.sim import batch
from memphis_sumo.sim.collision import footprint_hits_mask
from memphis_sumo.sim.maps import cached_track_maps
from memphis_sumo.sim.progress import progress_kernel
from memphis_sumo.sim.rays import EMPTY_OBSTACLES


@dataclass(frozen=True)
class CarParams:
    """Car, sensor and reward settings in world units; `CarWorld` converts them to pixels.
    No defaults here: `TrackEnvConfig` holds them (and builds this with `car_params()`)."""

    num_sensors: int
    sensor_spacing_deg: float
    max_range_px: float
    speed_mps: float
    yaw_rate_deg_s: float
    dt_s: float
    car_length_m: float
    car_width_m: float
    reward_step: float
    reward_crash: float
    reward_progress_per_m: float
    progress_window: int | None  # None: auto_window()
    steering: str  # "paper" or "rate" (see TrackEnvConfig)
    steer_levels: int  # "rate" steering: yaw-rate levels each side of straight
    observe_steer: bool  # a steering-level column after the rays (needs "rate" steering)
    route_cue_m: tuple[float, ...]  # a route-cue column per distance ahead, after those
    speed_control: bool  # actions steer + 3 x speed change, and a speed column last
    min_speed_mps: float  # speed control: the bounds of the speed and its change rates
    max_speed_mps: float
    accel_mps2: float
    decel_mps2: float


# a world keeping a route's speed brakes only this far above the profile (about one ACCELERATE
# step), so the speed does not alternate between the two; the scripted driver does the same
SPEED_SLACK_MPS = 0.5


def ray_angles_rad(num_sensors: int, spacing_deg: float) -> np.ndarray:
    """Relative ray angles, leftmost first: +spacing*(n-1)/2 ... -spacing*(n-1)/2 (radians)."""
    half = 0.5 * (num_sensors - 1)
    return np.radians(spacing_deg * (half - np.arange(num_sensors, dtype=np.float64)))


def auto_window(cum_s_px: np.ndarray, step_px: float) -> int:
    """Fewest segments each side of the hint such that any run of that many consecutive
    segments covers twice a step's travel: the local progress search can never be outrun."""
    seg = np.diff(np.asarray(cum_s_px, dtype=np.float64))
    if len(seg) == 0:
        return 1
    ring = np.concatenate([seg, seg])
    csum = np.concatenate([[0.0], np.cumsum(ring)])
    need = 2.0 * step_px
    window = 1
    while window < len(seg):
        covered = csum[window : window + len(seg)] - csum[: len(seg)]
        if covered.min() >= need:
            break
        window += 1
    return window


class CarWorld:
    """State of N cars on `track` (mask, transform, circuit) and one fused step for all of them."""

    def __init__(
        self,
        track,
        params: CarParams,
        num_cars: int,
        parallel: bool | None = None,
        route_speed: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        """`parallel`: run `batch_step_parallel` on numba's threads. None (default) means no:
        on a shared machine the threads wait on each other at every step and run slower than
        one (measured 3x slower at load 2.6 on 2 cores); opt in on a quiet multi-core one.
        `route_speed` (with speed control): (s_m along the centreline, speed_mps) that the world
        keeps every car's speed to, whatever speed change its action asks for (the track env's
        `speed_by = "route"`)."""
        if getattr(track, "circuit", None) is None:
            name = getattr(track, "name", "?")
            raise UserError(
                f"track {name!r}: has no circuit; the env spawns on and measures progress along "
                "one (rasterise with a circuit)"
            )
        self.track = track
        self.params = params
        self.num_cars = num_cars
        self.mask = np.ascontiguousarray(track.mask, dtype=np.bool_)
        self.maps = cached_track_maps(self.mask)
        # what batch_step reads of them, looked up once (a step is a few microseconds)
        self._map_arrays = (
            self.maps.block_index,
            self.maps.cone.table,
            self.maps.clear,
            self.maps.run,
        )
        tf = track.transform
        self.m_per_px = float(tf.m_per_px)
        self.x_min_m = float(tf.x_min_m)
        self.y_max_m = float(tf.y_max_m)
        cx, cy = tf.xy_to_px(track.circuit.centreline_m[:, 0], track.circuit.centreline_m[:, 1])
        self.centre_x_px = np.ascontiguousarray(cx, dtype=np.float64)
        self.centre_y_px = np.ascontiguousarray(cy, dtype=np.float64)
        self.centre_px = np.stack([self.centre_x_px, self.centre_y_px], axis=1)
        self.cum_s_px = np.array(track.circuit.s_m, dtype=np.float64) / self.m_per_px
        self.length_px = float(self.cum_s_px[-1])
        self.angles = ray_angles_rad(params.num_sensors, params.sensor_spacing_deg)
        p = np.zeros(batch.N_PARAMS, dtype=np.float64)
        p[batch.P_STEP_PX] = params.speed_mps * params.dt_s / self.m_per_px
        p[batch.P_YAW_STEP_RAD] = math.radians(params.yaw_rate_deg_s) * params.dt_s
        p[batch.P_MAX_RANGE_PX] = params.max_range_px
        p[batch.P_SENSOR_OFFSET_PX] = 0.5 * params.car_length_m / self.m_per_px
        p[batch.P_HALF_LENGTH_PX] = 0.5 * params.car_length_m / self.m_per_px
        p[batch.P_HALF_WIDTH_PX] = 0.5 * params.car_width_m / self.m_per_px
        p[batch.P_REWARD_STEP] = params.reward_step
        p[batch.P_REWARD_CRASH] = params.reward_crash
        p[batch.P_REWARD_PROGRESS] = params.reward_progress_per_m * self.m_per_px
        if params.speed_control:  # the speed as a fraction of speed_mps (batch.SPEED)
            p[batch.P_SPEED_CONTROL] = 1.0
            p[batch.P_ACCEL] = params.accel_mps2 * params.dt_s / params.speed_mps
            p[batch.P_DECEL] = params.decel_mps2 * params.dt_s / params.speed_mps
            p[batch.P_MIN_SPEED] = params.min_speed_mps / params.speed_mps
            p[batch.P_MAX_SPEED] = params.max_speed_mps / params.speed_mps
        window = params.progress_window
        if window is None:  # covers the longest step
            window = auto_window(self.cum_s_px, p[batch.P_STEP_PX] * max(p[batch.P_MAX_SPEED], 1))
        p[batch.P_WINDOW] = window
        p[batch.P_STEER_LEVELS] = params.steer_levels if params.steering == "rate" else 0
        self.kernel_params = p
        self.state = np.zeros((num_cars, batch.N_STATE), dtype=np.float64)
        self.istate = np.zeros((num_cars, batch.N_ISTATE), dtype=np.int64)
        self.istate[:, batch.HIT] = -1
        p[batch.P_OBSERVE_STEER] = float(params.observe_steer)
        p[batch.P_ROUTE_COUNT] = len(params.route_cue_m)
        for r, ahead_m in enumerate(params.route_cue_m):
            p[batch.P_ROUTE_0 + r] = ahead_m / self.m_per_px
        n_obs = (
            params.num_sensors
            + int(params.observe_steer)
            + len(params.route_cue_m)
            + int(params.speed_control)
        )
        self.obs = np.zeros((num_cars, n_obs), dtype=np.float32)
        self.reward = np.zeros(num_cars, dtype=np.float64)
        self.actions = np.zeros(num_cars, dtype=np.int64)
        self.parallel = bool(parallel) and num_cars >= batch.PARALLEL_MIN_CARS
        self.route_speed = route_speed
        self._route_px: tuple[np.ndarray, np.ndarray] | None = None  # (s px, batch.SPEED units)
        if route_speed is not None:
            if not params.speed_control:
                raise UserError("route_speed: needs speed_control (a car whose speed can change)")
            s_m, v_mps = route_speed
            self._route_px = (np.asarray(s_m) / self.m_per_px, np.asarray(v_mps) / params.speed_mps)

    # -- spawning -----------------------------------------------------------------------------
    def spawn_poses_m(self, n: int, rng: np.random.Generator, random: bool) -> np.ndarray:
        """(n, 3) spawn poses x_m, y_m, heading_rad from the circuit."""
        return np.asarray(self.track.circuit.spawn_poses(n, rng, random), dtype=np.float64)

    def place(self, index, poses_m: np.ndarray) -> None:
        """Put cars `index` (int, slice or int array) at `poses_m` (n, 3) and zero their counters;
        their first progress fix searches the whole circuit."""
        idx = np.atleast_1d(np.arange(self.num_cars)[index]).astype(np.int64, copy=False)
        poses_m = np.asarray(poses_m, dtype=np.float64).reshape(-1, 3)
        col, row = self.track.transform.xy_to_px(poses_m[:, 0], poses_m[:, 1])
        _place_at_poses(
            idx,
            col,
            row,
            np.ascontiguousarray(poses_m[:, 2]),
            self.centre_x_px,
            self.centre_y_px,
            self.cum_s_px,
            self.state,
            self.istate,
        )

    def place_at_s(self, idx: np.ndarray, s_m: np.ndarray) -> None:
        """Put cars idx (int64 array) on the centreline at arc lengths s_m, heading along it."""
        _place_at_s(
            idx,
            s_m / self.m_per_px,
            self.centre_x_px,
            self.centre_y_px,
            self.cum_s_px,
            self.state,
            self.istate,
        )

    def fits(self, poses_m: np.ndarray) -> np.ndarray:
        """(n,) bool: does the car's footprint at each pose (n, 3: x_m, y_m, heading_rad) clear
        the road's edges?"""
        poses = np.asarray(poses_m, dtype=np.float64).reshape(-1, 3)
        col, row = self.track.transform.xy_to_px(poses[:, 0], poses[:, 1])
        p = self.kernel_params
        out = np.empty(len(poses), dtype=np.bool_)
        _fit_all(
            self.maps.block_index,
            self.maps.clear,
            self.maps.run,
            np.asarray(col, dtype=np.float64),
            np.asarray(row, dtype=np.float64),
            np.ascontiguousarray(poses[:, 2]),
            p[batch.P_HALF_LENGTH_PX],
            p[batch.P_HALF_WIDTH_PX],
            out,
        )
        return out

    def fits_driving_on(self, poses_m: np.ndarray) -> np.ndarray:
        """(n,) bool: `fits` at each pose and one straight step on from it (the reset's
        do-nothing step), so an episode spawned there does not start in a crash."""
        poses = np.asarray(poses_m, dtype=np.float64).reshape(-1, 3)
        step_m = self.kernel_params[batch.P_STEP_PX] * self.m_per_px
        on = poses.copy()
        on[:, 0] += step_m * np.cos(poses[:, 2])
        on[:, 1] += step_m * np.sin(poses[:, 2])
        return self.fits(poses) & self.fits(on)

    # -- stepping -----------------------------------------------------------------------------
    def step(self, actions: np.ndarray, obstacles: np.ndarray = EMPTY_OBSTACLES) -> None:
        """One fused kernel call for all cars; results in self.obs, self.reward, self.state/istate."""
        if obstacles is not EMPTY_OBSTACLES and (
            obstacles.dtype != np.float64 or not obstacles.flags.c_contiguous
        ):
            obstacles = np.ascontiguousarray(obstacles, dtype=np.float64).reshape(-1, 5)
        if self._route_px is not None:
            actions = self._speed_by_route(actions)
        kernel = batch.batch_step_parallel if self.parallel else batch.batch_step
        kernel(
            *self._map_arrays,
            self.centre_x_px,
            self.centre_y_px,
            self.cum_s_px,
            self.kernel_params,
            self.angles,
            obstacles,
            actions,
            self.state,
            self.istate,
            self.obs,
            self.reward,
        )

    def _speed_by_route(self, actions: np.ndarray) -> np.ndarray:
        """The steering of `actions` with the speed change toward the route's profile where
        each car projected last (accelerate below it, brake above it by SPEED_SLACK_MPS)."""
        target = np.interp(self.state[:, batch.S], *self._route_px)
        speed = self.state[:, batch.SPEED]
        slack = SPEED_SLACK_MPS / self.params.speed_mps
        change = np.where(
            speed < target - 1e-9,
            batch.ACCELERATE,
            np.where(speed > target + slack, batch.BRAKE, batch.KEEP),
        )
        return actions % batch.N_STEER + batch.N_STEER * change

    # -- reading ------------------------------------------------------------------------------
    def pose_m(self, i: int) -> tuple[float, float, float]:
        """Car i's pose in SUMO metres: x_m, y_m, heading_rad."""
        s = self.state[i]
        return (
            self.x_min_m + s[batch.X] * self.m_per_px,
            self.y_max_m - s[batch.Y] * self.m_per_px,
            s[batch.H],
        )

    def distances_px(self) -> np.ndarray:
        """(N, R) last sensor distances in pixels."""
        rays = self.obs[:, : self.params.num_sensors]
        return rays.astype(np.float64) * self.params.max_range_px


MAX_POOL_DRAWS = 100  # pools of random spawns drawn before a circuit is found to have no room


class SpawnPool:
    """Spawn poses on a world's circuit, drawn `size` at a time from the caller's RNG (a draw
    costs tens of microseconds whatever its size). `clear()` after reseeding the RNG, so the same
    seed gives the same spawns. Without random spawns every pose is the circuit's start."""

    def __init__(self, world: CarWorld, size: int) -> None:
        self.world = world
        self.size = size
        self._s_m: np.ndarray | None = None  # arc lengths of the drawn spawns
        self._poses: np.ndarray | None = None  # their poses (x_m, y_m, heading_rad)
        self._next = 0

    def clear(self) -> None:
        self._s_m = None

    def take(self, n: int, rng: np.random.Generator, random: bool) -> np.ndarray:
        """The next n poses (n, 3): x_m, y_m, heading_rad."""
        if not random:
            return self.world.spawn_poses_m(n, rng, False)
        picked = self._draw(n, rng)  # first: it may draw a new pool
        return self._poses[picked]

    def respawn(self, idx: np.ndarray, rng: np.random.Generator, random: bool) -> None:
        """Place cars idx (int64 array) at the next spawns, straight from their arc lengths."""
        self.world.place_at_s(idx, self.next_s(len(idx), rng, random))

    def next_s(self, n: int, rng: np.random.Generator, random: bool) -> np.ndarray:
        """The arc lengths (m) of the next n spawns (autoreset respawns ~10% of the cars every
        step of a random policy)."""
        if not random:
            return np.zeros(n)
        picked = self._draw(n, rng)  # first: it may draw a new pool
        return self._s_m[picked]

    def _draw(self, n: int, rng: np.random.Generator) -> slice:
        """Where the next n spawns lie in the pool, drawing a new pool when it runs out. A pool
        keeps only the draws where the car fits, there and a step on: where the centreline
        pivots at a junction a pose on it can overlap the road's edge or face it, and an
        episode would start in a crash. (On a circuit without such places the pool is every
        draw, in order.)"""
        if self._s_m is None or self._next + n > len(self._s_m):
            circuit, draws = self.world.track.circuit, max(self.size, n)
            kept_s, kept_poses = [], []
            for _ in range(MAX_POOL_DRAWS):
                s_m = circuit.spawn_s(draws, rng, True)
                poses = circuit.pose_at(s_m)  # one call costs about as much as the pool
                fits = self.world.fits_driving_on(poses)
                kept_s.append(s_m[fits])
                kept_poses.append(poses[fits])
                if sum(len(k) for k in kept_s) >= n:
                    break
            else:
                raise UserError(
                    f"track {self.world.track.name!r}: the car fits nowhere on its circuit "
                    f"({MAX_POOL_DRAWS * draws} random spawns tried)"
                )
            self._s_m = np.concatenate(kept_s)
            self._poses = np.concatenate(kept_poses)
            self._next = 0
        self._next += n
        return slice(self._next - n, self._next)


@numba.njit(cache=True)
def _fit_all(block_index, clearance, free_runs, col, row, heading, hl, hw, out) -> None:
    """out[k]: does the footprint at (col[k], row[k], heading[k]) clear the mask? (One call
    for a pool of spawns: a numba call per pose costs more than its test.)"""
    for k in range(col.shape[0]):
        h = heading[k]
        out[k] = not footprint_hits_mask(
            block_index, clearance, free_runs, col[k], row[k], math.cos(h), -math.sin(h), hl, hw
        )


@numba.njit(cache=True, inline="always")
def place_car(i, col, row, heading, s_px, segment, state, istate):
    """Put car i at (col, row, heading) with progress fix (s_px, segment) and fresh counters."""
    state[i, batch.X] = col
    state[i, batch.Y] = row
    state[i, batch.H] = heading
    state[i, batch.S] = s_px
    state[i, batch.PROGRESS] = 0.0
    state[i, batch.DIST] = 0.0
    state[i, batch.SPEED] = 1.0  # the config's speed_mps
    istate[i, batch.SEG] = segment
    istate[i, batch.CTYPE] = batch.COLLISION_NONE
    istate[i, batch.HIT] = -1
    istate[i, batch.STEER] = 0


@numba.njit(cache=True, inline="always")
def place_car_at_s(i, s_px, centre_x_px, centre_y_px, cum_s_px, state, istate):
    """Put car i on the centreline at arc length s_px, heading along it: its progress fix is
    its own arc length and segment, no search needed."""
    n_seg = cum_s_px.shape[0] - 1
    s = s_px % cum_s_px[n_seg]
    k = min(max(np.searchsorted(cum_s_px, s, side="right") - 1, 0), n_seg - 1)
    dx = centre_x_px[k + 1] - centre_x_px[k]
    dy = centre_y_px[k + 1] - centre_y_px[k]
    t = (s - cum_s_px[k]) / max(cum_s_px[k + 1] - cum_s_px[k], 1e-300)
    # rows grow southwards; 0.0 - dy is +0.0 on a westbound segment: heading pi, as in
    # Circuit.pose_at (-dy would give -0.0 and -pi)
    heading = math.atan2(0.0 - dy, dx)
    place_car(i, centre_x_px[k] + t * dx, centre_y_px[k] + t * dy, heading, s, k, state, istate)


@numba.njit(cache=True)
def _place_at_s(idx, s_px, centre_x_px, centre_y_px, cum_s_px, state, istate):
    for k in range(idx.shape[0]):
        place_car_at_s(idx[k], s_px[k], centre_x_px, centre_y_px, cum_s_px, state, istate)


@numba.njit(cache=True)
def _place_at_poses(idx, col, row, heading, centre_x_px, centre_y_px, cum_s_px, state, istate):
    """`place_car` for cars idx[k] at (col[k], row[k], heading[k]), with a first progress fix
    searched over the whole circuit."""
    for k in range(idx.shape[0]):
        s, seg = progress_kernel(centre_x_px, centre_y_px, cum_s_px, col[k], row[k], -1, 1)
        place_car(idx[k], col[k], row[k], heading[k], s, seg, state, istate)
