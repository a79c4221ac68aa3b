"""The paper's car: constant speed, steering by a fixed yaw rate (left, right or straight).

Or, with `levels > 0` ("rate" steering), the yaw rate is a state in steps of
`yaw_step_rad / levels` between -yaw_step_rad and +yaw_step_rad: LEFT raises it one step, RIGHT
lowers it one step, STRAIGHT holds it (`steer_of`), so heading changes per step as finely as
1/levels of the paper's while full lock stays reachable (in `levels` steps).

Pose is (x_px, y_px, heading_rad) in raster pixels, heading counter-clockwise from east in the
world, so travel in pixel space is (cos h, -sin h). One step turns by `steer * yaw_step_rad`
and moves `step_px` along the mid-step heading (exact for the chord of the circular arc's mean
direction, second-order accurate).
"""

from __future__ import annotations

import math

import numba
import numpy as np

# Steering per action index (see memphis_sumo.envs.actions): LEFT=+1 (CCW), RIGHT=-1, STRAIGHT=0.
STEER_SIGN = np.array([1.0, -1.0, 0.0], dtype=np.float64)


@numba.njit(cache=True, inline="always")
def advance(
    x: float, y: float, h: float, steer: float, step_px: float, yaw_step_rad: float
) -> tuple[float, float, float]:
    """One step of one car: returns the new (x_px, y_px, heading_rad), heading wrapped to (-pi, pi]."""
    dh = steer * yaw_step_rad
    hm = h + 0.5 * dh
    x = x + step_px * math.cos(hm)
    y = y - step_px * math.sin(hm)
    h = h + dh
    if h > math.pi:
        h -= 2.0 * math.pi
    elif h <= -math.pi:
        h += 2.0 * math.pi
    return x, y, h


@numba.njit(cache=True, inline="always")
def steer_of(sign: float, level: int, levels: int) -> tuple[float, int]:
    """The steer in [-1, 1] for this step and the new steering level, for an action's sign.

    `levels <= 0`: the paper's car, steer = sign (level stays 0). Else the level moves by the
    sign, clamped to +-levels, and steer = level / levels.
    """
    if levels <= 0:
        return sign, 0
    level = min(max(level + int(sign), -levels), levels)
    return level / levels, level


@numba.njit(cache=True)
def _step_batch(x, y, h, actions, steer_sign, step_px, yaw_step_rad) -> None:
    for i in range(x.shape[0]):
        x[i], y[i], h[i] = advance(x[i], y[i], h[i], steer_sign[actions[i]], step_px, yaw_step_rad)


def step_kinematics(
    x: np.ndarray,
    y: np.ndarray,
    heading: np.ndarray,
    actions: np.ndarray,
    step_px: float,
    yaw_step_rad: float,
) -> None:
    """Advance N cars in place (float64 arrays) by one step for actions 0=LEFT, 1=RIGHT, 2=STRAIGHT."""
    actions = np.asarray(actions, dtype=np.int64)
    if actions.size and (actions.min() < 0 or actions.max() > 2):
        raise ValueError(f"actions must be 0, 1 or 2, got {actions}")
    _step_batch(x, y, heading, actions, STEER_SIGN, float(step_px), float(yaw_step_rad))
