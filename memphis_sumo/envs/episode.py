"""The episode rules the track env and its batched twin share: when an episode ends, and the
info every step reports (the same keys in both; the batched env's are arrays of N).

Info keys: lap_completed, collision (bool), collision_code (0 none, 1 road, 2 vehicle),
collision_type ('road' | 'vehicle' | None), progress (fraction of the circuit), distance_m,
x_m, y_m, heading_rad, steps, reward_step, reward_crash (this step's reward terms).
"""

from __future__ import annotations

import numba
import numpy as np

from memphis_sumo.sim import batch

INFO_FLOATS = ("progress", "distance_m", "x_m", "y_m", "heading_rad", "reward_step", "reward_crash")
INFO_FLAGS = ("lap_completed", "collision")
INFO_INTS = ("collision_code", "steps")
INFO_KEYS = (*INFO_FLOATS, *INFO_FLAGS, *INFO_INTS, "collision_type")
COLLISION_TYPES = np.array(batch.COLLISION_NAMES, dtype=object)  # by collision code


@numba.njit(cache=True, inline="always")
def episode_end(collision_code, lap_completed, end_on_lap, steps, max_steps):
    """(terminated, truncated): a collision, or a lap when laps end episodes, terminates;
    otherwise the step limit truncates."""
    terminated = collision_code != batch.COLLISION_NONE or (end_on_lap and lap_completed)
    return terminated, (not terminated) and steps >= max_steps


@numba.njit(cache=True, inline="always")
def info_floats(x_px, y_px, heading, progress, dist_px, code, info_args):
    """The INFO_FLOATS of one car, from its state and info_args (m_per_px, x_min_m, y_max_m,
    reward_step, reward_crash). The single env calls it as plain Python (`.py_func`)."""
    m_per_px, x_min_m, y_max_m, reward_step, reward_crash = info_args
    crashed = code != batch.COLLISION_NONE
    return (
        progress,
        dist_px * m_per_px,
        x_min_m + x_px * m_per_px,
        y_max_m - y_px * m_per_px,
        heading,
        0.0 if crashed else reward_step,
        reward_crash if crashed else 0.0,
    )


@numba.njit(cache=True, inline="always")
def fill_info(i, state, istate, steps, lap_completed, info_args, floats, flags, ints) -> None:
    """Car i's column of the info arrays (rows in the order of INFO_FLOATS, INFO_FLAGS and
    INFO_INTS)."""
    code = istate[i, batch.CTYPE]
    values = info_floats(
        state[i, batch.X], state[i, batch.Y], state[i, batch.H], state[i, batch.PROGRESS],
        state[i, batch.DIST], code, info_args,
    )  # fmt: skip
    for k in range(len(values)):
        floats[k, i] = values[k]
    flags[0, i] = lap_completed[i]
    flags[1, i] = code != batch.COLLISION_NONE
    ints[0, i] = code
    ints[1, i] = steps[i]


@numba.njit(cache=True)
def fill_infos(state, istate, steps, lap_completed, info_args, floats, flags, ints) -> None:
    """Every car's column of the info arrays."""
    for i in range(state.shape[0]):
        fill_info(i, state, istate, steps, lap_completed, info_args, floats, flags, ints)


def info_arrays(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Empty (floats, flags, ints) info arrays for n cars."""
    return (
        np.empty((len(INFO_FLOATS), n), dtype=np.float64),
        np.empty((len(INFO_FLAGS), n), dtype=bool),
        np.empty((len(INFO_INTS), n), dtype=np.int64),
    )
