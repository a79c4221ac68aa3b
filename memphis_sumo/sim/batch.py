"""The fused step for N cars in one numba call: kinematics -> collision -> rays -> progress -> reward.

Both envs (single car: N = 1; batched: N cars) call `batch_step`, so there is one code path.
State lives in two preallocated arrays so the call has few arguments (numba dispatch cost grows
with the argument count):

    state[i]  float64: X, Y (px), H (rad), S (px along the centreline at the last projection),
                       PROGRESS (fraction of the circuit driven since spawn), DIST (px driven),
                       SPEED (the speed as a fraction of P_STEP_PX's: 1 at spawn, and always 1
                       without speed control)
    istate[i] int64:   SEG (centreline segment hint for the local progress search),
                       CTYPE (collision: 0 none, 1 road, 2 vehicle), HIT (obstacle index or -1),
                       STEER (steering level of "rate" steering, 0 for the paper's car)
    params    float64: see the P_* indices
"""

from __future__ import annotations

import math

import numba
import numpy as np

from memphis_sumo.sim.collision import footprint_hits_mask, rect_hits_obstacle
from memphis_sumo.sim.cone import sector_of_angle
from memphis_sumo.sim.kinematics import STEER_SIGN, advance, steer_of
from memphis_sumo.sim.progress import point_ahead, progress_kernel
from memphis_sumo.sim.rays import clip_by_obstacles, trace_rays

# state columns
X, Y, H, S, PROGRESS, DIST, SPEED = range(7)
N_STATE = 7
# istate columns
SEG, CTYPE, HIT, STEER = range(4)
N_ISTATE = 4
# collision codes in istate[:, CTYPE]
COLLISION_NONE, COLLISION_ROAD, COLLISION_VEHICLE = 0, 1, 2
COLLISION_NAMES = (None, "road", "vehicle")
# params entries
(
    P_STEP_PX,
    P_YAW_STEP_RAD,
    P_MAX_RANGE_PX,
    P_SENSOR_OFFSET_PX,
    P_HALF_LENGTH_PX,
    P_HALF_WIDTH_PX,
    P_REWARD_STEP,
    P_REWARD_CRASH,
    P_WINDOW,
    P_STEER_LEVELS,  # 0: the paper's steering; n > 0: "rate" steering with n levels a side
    P_REWARD_PROGRESS,  # reward per pixel of progress along the circuit (negative backwards)
    P_OBSERVE_STEER,  # 1: a steering-level column after the rays
    P_ROUTE_COUNT,  # route cues after those (0..ROUTE_MAX), looking P_ROUTE_0.. px ahead
    P_SPEED_CONTROL,  # 1: actions 0..8 = steer + 3 x speed change, and a speed column last
    P_ACCEL,  # speed control: SPEED change per step of ACCELERATE, of BRAKE, and its bounds
    P_DECEL,
    P_MIN_SPEED,
    P_MAX_SPEED,
    P_ROUTE_0,
) = range(19)
ROUTE_MAX = 4
N_PARAMS = P_ROUTE_0 + ROUTE_MAX
# with speed control an action is steer + N_STEER x speed change (envs.actions, which the
# envs layer exports, has the same numbering)
N_STEER = 3  # LEFT, RIGHT, STRAIGHT
KEEP, ACCELERATE, BRAKE = range(3)


@numba.njit(cache=True)
def _step_range(
    block_index,
    cone_table,
    clearance,
    free_runs,
    centre_x_px,
    centre_y_px,
    cum_s_px,
    params,
    angles,
    obstacles,
    actions,
    state,
    istate,
    obs_out,
    reward_out,
    lo,
    hi,
) -> None:
    """batch_step for cars lo..hi-1: per-car physics, then all their rays in one lane pool."""
    step_px = params[P_STEP_PX]
    yaw_step = params[P_YAW_STEP_RAD]
    max_range = params[P_MAX_RANGE_PX]
    offset = params[P_SENSOR_OFFSET_PX]
    hl = params[P_HALF_LENGTH_PX]
    hw = params[P_HALF_WIDTH_PX]
    window = int(params[P_WINDOW])
    levels = int(params[P_STEER_LEVELS])
    speed_control = params[P_SPEED_CONTROL] > 0.0
    n_rays = angles.shape[0]
    length_px = cum_s_px[-1]
    m = (hi - lo) * n_rays
    cos_a = np.cos(angles)
    sin_a = np.sin(angles)
    ox = np.empty(m)
    oy = np.empty(m)
    dx = np.empty(m)
    dy = np.empty(m)
    sector = np.empty(m, np.int64)
    dist = np.empty(m)
    n_sectors = cone_table.shape[0]
    for i in range(lo, hi):
        a = actions[i]
        car_step_px = step_px
        if speed_control:  # the speed changes first, then the car turns at its yaw rate
            change = a // N_STEER
            a = a % N_STEER
            v = state[i, SPEED]
            if change == ACCELERATE:
                v = min(v + params[P_ACCEL], params[P_MAX_SPEED])
            elif change == BRAKE:
                v = max(v - params[P_DECEL], params[P_MIN_SPEED])
            state[i, SPEED] = v
            car_step_px = step_px * v
        steer, istate[i, STEER] = steer_of(STEER_SIGN[a], istate[i, STEER], levels)
        x, y, h = advance(state[i, X], state[i, Y], state[i, H], steer, car_step_px, yaw_step)
        state[i, X] = x
        state[i, Y] = y
        state[i, H] = h
        state[i, DIST] += car_step_px
        # collision: road first (the car left the mask), then other vehicles
        ch = math.cos(h)
        sh = math.sin(h)
        ctype = COLLISION_NONE
        hit = -1
        if footprint_hits_mask(block_index, clearance, free_runs, x, y, ch, -sh, hl, hw):
            ctype = COLLISION_ROAD
        else:
            hit = rect_hits_obstacle(x, y, h, hl, hw, obstacles)
            if hit >= 0:
                ctype = COLLISION_VEHICLE
        istate[i, CTYPE] = ctype
        istate[i, HIT] = hit
        # sensors from the middle of the car's front edge
        sx = x + offset * ch
        sy = y - offset * sh
        for j in range(n_rays):  # direction h + angle_j by rotation: one sin/cos per car
            k = (i - lo) * n_rays + j
            ox[k] = sx
            oy[k] = sy
            dx[k] = ch * cos_a[j] - sh * sin_a[j]
            dy[k] = -(sh * cos_a[j] + ch * sin_a[j])
            # the cone-map slice of the ray's pixel angle atan2(dy, dx) = -(h + angle_j)
            sector[k] = sector_of_angle(-(h + angles[j]), n_sectors)
        # progress along the circuit: signed arc-length change, wrapped at the start line
        s_new, seg = progress_kernel(
            centre_x_px, centre_y_px, cum_s_px, x, y, istate[i, SEG], window
        )
        ds = s_new - state[i, S]
        if ds > 0.5 * length_px:
            ds -= length_px
        elif ds < -0.5 * length_px:
            ds += length_px
        state[i, S] = s_new
        istate[i, SEG] = seg
        state[i, PROGRESS] += ds / length_px
        if ctype != COLLISION_NONE:  # the crash pays its penalty alone, not its progress:
            reward_out[i] = params[P_REWARD_CRASH]  # with it the street car generalised worse
        else:
            reward_out[i] = params[P_REWARD_STEP] + params[P_REWARD_PROGRESS] * ds
    trace_rays(block_index, cone_table, ox, oy, dx, dy, sector, max_range, dist)
    clip_by_obstacles(ox, oy, dx, dy, obstacles, dist)
    inv_range = 1.0 / max_range
    steer_column = params[P_OBSERVE_STEER] > 0.0  # (envs.observation.steer_feature)
    inv_levels = 1.0 / max(levels, 1)
    n_route = int(params[P_ROUTE_COUNT])
    route_col = n_rays + (1 if steer_column else 0)
    for i in range(lo, hi):
        for j in range(n_rays):
            obs_out[i, j] = dist[(i - lo) * n_rays + j] * inv_range
        if steer_column:
            obs_out[i, n_rays] = 0.5 + 0.5 * istate[i, STEER] * inv_levels
        # route cues: bearings of the route points ahead (envs.observation.route_feature)
        for r in range(n_route):
            tx, ty = point_ahead(
                centre_x_px, centre_y_px, cum_s_px, state[i, S], istate[i, SEG],
                params[P_ROUTE_0 + r],
            )  # fmt: skip
            bearing = math.atan2(state[i, Y] - ty, tx - state[i, X]) - state[i, H]
            bearing = (bearing + math.pi) % (2.0 * math.pi) - math.pi
            obs_out[i, route_col + r] = 0.5 + 0.5 * bearing / math.pi
        if speed_control:  # the speed over the top speed (envs.observation.speed_feature)
            obs_out[i, route_col + n_route] = state[i, SPEED] / params[P_MAX_SPEED]


@numba.njit(cache=True)
def batch_step(
    block_index: np.ndarray,
    cone_table: np.ndarray,
    clearance: np.ndarray,
    free_runs: np.ndarray,
    centre_x_px: np.ndarray,
    centre_y_px: np.ndarray,
    cum_s_px: np.ndarray,
    params: np.ndarray,
    angles: np.ndarray,
    obstacles: np.ndarray,
    actions: np.ndarray,
    state: np.ndarray,
    istate: np.ndarray,
    obs_out: np.ndarray,
    reward_out: np.ndarray,
) -> None:
    """Advance every car one step in place; write normalised sensor readings and rewards.

    `block_index`, `cone_table`, `clearance` and `free_runs` are a track's `maps.TrackMaps`: the rays read
    the cone map, the footprint test the clearance and free-run maps. `centre_x_px`,
    `centre_y_px` (M,) is the closed circuit centreline in pixels (col, row; last point ==
    first) with `cum_s_px` (M,) its cumulative arc length; `obstacles` (K, 5) the oriented
    rectangles (shared by all cars); `actions` (N,) int64 in {0 LEFT, 1 RIGHT, 2 STRAIGHT}, or
    with speed control steer + 3 x {0 KEEP, 1 ACCELERATE, 2 BRAKE}. `obs_out` (N, R + extra)
    gets the R rays' readings, then the steering level, the route cues and the speed where the
    params ask for them (`envs.observation.ObsLayout`).
    """
    _step_range(
        block_index,
        cone_table,
        clearance,
        free_runs,
        centre_x_px,
        centre_y_px,
        cum_s_px,
        params,
        angles,
        obstacles,
        actions,
        state,
        istate,
        obs_out,
        reward_out,
        0,
        state.shape[0],
    )


PARALLEL_CHUNK = 128  # cars per parallel task
PARALLEL_MIN_CARS = 256  # below this the thread start-up costs more than it saves


@numba.njit(cache=True, parallel=True)
def batch_step_parallel(
    block_index,
    cone_table,
    clearance,
    free_runs,
    centre_x_px,
    centre_y_px,
    cum_s_px,
    params,
    angles,
    obstacles,
    actions,
    state,
    istate,
    obs_out,
    reward_out,
) -> None:
    """`batch_step` split into chunks of PARALLEL_CHUNK cars run on numba's threads."""
    n = state.shape[0]
    n_chunks = (n + PARALLEL_CHUNK - 1) // PARALLEL_CHUNK
    for c in numba.prange(n_chunks):
        lo = c * PARALLEL_CHUNK
        hi = min(n, lo + PARALLEL_CHUNK)
        _step_range(
            block_index,
            cone_table,
            clearance,
            free_runs,
            centre_x_px,
            centre_y_px,
            cum_s_px,
            params,
            angles,
            obstacles,
            actions,
            state,
            istate,
            obs_out,
            reward_out,
            lo,
            hi,
        )
