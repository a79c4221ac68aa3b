"""The paper's priority rule: steer toward the side whose sensors read more free space.

Used two ways: alone, as the rule-based `priority` baseline policy, and inside the modified DQN,
where a priority factor is added to the Q-value of the rule's action during exploitation.
Sensor 0 is the leftmost ray; with an odd count the middle ray belongs to neither side.
"""

from __future__ import annotations

import numpy as np

from memphis_sumo.envs.actions import LEFT, N_ACTIONS, RIGHT, STRAIGHT
from memphis_sumo.envs.observation import ObsLayout


def priority_actions(
    obs: np.ndarray, margin: float = 0.1, layout: ObsLayout | None = None
) -> np.ndarray:
    """The rule's action for each row of `obs` (shape `(N, n_obs)` or `(n_obs,)`).

    The side: left when the left half of the rays reads more free space than the right half
    by more than `margin` (relative to their sum), right in the mirror case, else neither.
    The paper's car (no steering column in `layout`; None: every column is a ray) steers to
    that side: LEFT, RIGHT or STRAIGHT. A rate-steered car whose steering level is observed
    moves the level toward full lock on that side, or back to straight when neither side is
    freer (STRAIGHT would hold a turn).
    """
    obs = np.asarray(obs, dtype=np.float64)
    rows = obs.reshape(-1, obs.shape[-1])
    layout = layout if layout is not None else ObsLayout(rays=rows.shape[1])
    half = layout.rays // 2
    if half == 0:  # one sensor: no sides to compare
        return np.full(rows.shape[0], STRAIGHT, dtype=np.int64)
    left = rows[:, :half].sum(axis=1)
    right = rows[:, layout.rays - half : layout.rays].sum(axis=1)
    balance = (left - right) / np.maximum(left + right, 1e-9)  # in [-1, 1]
    side = np.where(balance > margin, 1, np.where(balance < -margin, -1, 0))
    if layout.steer_column is None:
        return np.choose(side + 1, (RIGHT, STRAIGHT, LEFT)).astype(np.int64)
    levels = layout.steer_levels
    level = np.rint((rows[:, layout.steer_column] - 0.5) * 2.0 * levels)
    target = side * levels
    return np.where(level < target, LEFT, np.where(level > target, RIGHT, STRAIGHT)).astype(
        np.int64
    )


def priority_bonus(
    obs: np.ndarray,
    factor: float,
    margin: float = 0.1,
    layout: ObsLayout | None = None,
    n_actions: int = N_ACTIONS,
) -> np.ndarray:
    """The priority factor as an `(N, n_actions)` array to add to Q-values: `factor` on the
    rule's action; with speed control's 9 actions on every action that steers as the rule does
    (the rule reads free space, not speed: the Q-values choose the speed change)."""
    actions = priority_actions(obs, margin, layout)
    steer_of_action = np.arange(n_actions) % N_ACTIONS
    return np.where(steer_of_action[None, :] == actions[:, None], factor, 0.0).astype(np.float32)


class PriorityPolicy:
    """The rule alone, as a policy (no network): the `priority` baseline."""

    name = "priority"

    def __init__(self, layout: ObsLayout | int = 7, margin: float = 0.1) -> None:
        """`layout`: the observation's columns, or the number of rays (no steering column)."""
        self.layout = layout if isinstance(layout, ObsLayout) else ObsLayout(rays=int(layout))
        self.obs_size = self.layout.size
        self.margin = float(margin)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions, shape `(N,)`, for observations of shape `(N, obs_size)`; columns past
        the layout's (a traffic env's speed and signal) are ignored."""
        return priority_actions(np.asarray(obs)[..., : self.obs_size], self.margin, self.layout)


class SpeedAwarePriorityPolicy:
    """The priority rule with speed control, for the 'steer+speed' action set (issue 12).

    Steering is the priority rule on the rays, except with a wall within `corner_look_m`
    straight ahead (a corner of the one-lane corridor), where it turns toward the freer of
    the two rays beside the middle one (when it reads 30% more). Speed: brake for a red (or a stoppable yellow)
    light within stopping distance, brake for something straight ahead within stopping
    distance while the rule says go straight (a vehicle), hold `corner_speed_mps` while the
    rule turns (the front ray then sees the corner's wall), otherwise accelerate (the env
    caps the speed at the lane's limit). Needs observe_speed and observe_signal: the
    observation is the rays, speed / speed_norm_mps, signal state and distance / range.
    """

    name = "speed-aware"

    def __init__(
        self,
        num_sensors: int,
        ray_range_m: float,
        speed_norm_mps: float,
        signal_range_m: float,
        margin: float = 0.1,
        comfort_decel_mps2: float = 3.0,
        reaction_s: float = 1.0,
        gap_m: float = 4.0,
        corner_speed_mps: float = 4.0,
        corner_look_m: float = 12.0,
    ) -> None:
        self.num_sensors = int(num_sensors)
        self.obs_size = self.num_sensors + 3
        self.ray_range_m = float(ray_range_m)
        self.speed_norm_mps = float(speed_norm_mps)
        self.signal_range_m = float(signal_range_m)
        self.margin = float(margin)
        self.decel = float(comfort_decel_mps2)
        self.reaction_s = float(reaction_s)
        self.gap_m = float(gap_m)
        self.corner_speed_mps = float(corner_speed_mps)
        self.corner_look_m = float(corner_look_m)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions 0..8 (steer + 3 * change; change 0 keep, 1 accelerate, 2 brake)."""
        rows = np.asarray(obs, dtype=np.float64).reshape(-1, self.obs_size)
        n = self.num_sensors
        steer = priority_actions(rows[:, :n], self.margin)
        mid = rows[:, (n - 1) // 2 : n // 2 + 1].min(axis=1) * self.ray_range_m
        if n >= 3:  # a corner ahead: turn toward the freer of the two rays next to the middle
            inner_left, inner_right = rows[:, (n - 1) // 2 - 1], rows[:, n // 2 + 1]
            corner = mid < self.corner_look_m
            steer = np.where(
                corner & (inner_left > 1.3 * inner_right), LEFT,
                np.where(corner & (inner_right > 1.3 * inner_left), RIGHT, steer),
            )  # fmt: skip
        v = rows[:, n] * self.speed_norm_mps
        stop_state, sig_d = rows[:, n + 1], rows[:, n + 2] * self.signal_range_m
        stopping = v * v / (2.0 * self.decel) + self.gap_m
        change = np.full(len(rows), 1, dtype=np.int64)  # accelerate
        turning = steer != STRAIGHT
        change[turning & (v >= self.corner_speed_mps)] = 0
        change[turning & (v > self.corner_speed_mps + 1.0)] = 2
        blocked = ~turning & (mid < stopping + v * self.reaction_s)
        red = (stop_state >= 1.0) & (sig_d < stopping + v * self.reaction_s)
        yellow = (stop_state == 0.5) & (sig_d > v * v / (2.0 * self.decel)) & (sig_d < stopping)
        change[blocked | red | yellow] = 2
        return steer + 3 * change
