"""The discrete actions of the paper's car, in the paper's order: steer left, steer right, straight."""

from __future__ import annotations

LEFT = 0  # turn counter-clockwise by the yaw rate for one step
RIGHT = 1  # turn clockwise by the yaw rate for one step
STRAIGHT = 2  # keep the heading ("do nothing")
NAMES = ("LEFT", "RIGHT", "STRAIGHT")
N_ACTIONS = 3
