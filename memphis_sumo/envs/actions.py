"""The discrete actions of the paper's car, in the paper's order: steer left, steer right, straight.

With speed control (the track env's `speed_control`, the traffic env's "steer+speed") there are
nine: action = steer + 3 x speed change, the change one of KEEP, ACCELERATE, BRAKE; so 0..2 are
the paper's three at an unchanged speed.
"""

from __future__ import annotations

LEFT = 0  # turn counter-clockwise by the yaw rate for one step
RIGHT = 1  # turn clockwise by the yaw rate for one step
STRAIGHT = 2  # keep the heading ("do nothing")
NAMES = ("LEFT", "RIGHT", "STRAIGHT")
N_ACTIONS = 3
KEEP, ACCELERATE, BRAKE = 0, 1, 2  # the speed change, action // 3 (sim.batch's numbering)
SPEED_CHANGE_NAMES = ("KEEP", "ACCELERATE", "BRAKE")
STEER_SPEED_ACTIONS = N_ACTIONS * len(SPEED_CHANGE_NAMES)


def action_names(n_actions: int) -> str:
    """What the valid actions are, for an error message."""
    if n_actions == N_ACTIONS:
        return "0 (LEFT), 1 (RIGHT) or 2 (STRAIGHT)"
    return "0..8 (steer a % 3: LEFT, RIGHT, STRAIGHT; speed change a // 3: KEEP, ACCELERATE, BRAKE)"
