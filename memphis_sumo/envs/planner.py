"""A scripted driver that looks ahead: pure pursuit, unless the env's own kernel says it will crash.

Pure pursuit (`envs.pure_pursuit`) follows a smoothed centreline and cuts the inner corner of a
tight turn; on narrow streets that is a crash. At every step this driver first drives a copy of
the car `HORIZON_STEPS` ahead with pure pursuit, in the env's own kernel (same kinematics,
footprint test and progress: `sim.batch.batch_step`). If that copy survives, it takes pure
pursuit's action. If not, it tries a batch of steering plans the same way and takes the first
action of the one that survives longest, then scores best. A plan steps the steering toward
one level, holds it for k steps, then steps toward a second level: swinging wide before a
hairpin is such a plan. With speed control pure pursuit also keeps to a speed profile of its
path (`pure_pursuit.speed_profile`: slow enough for each bend, braking in time), and a plan
brakes for its first b steps, then speeds up (with `speed_by = "route"` the world keeps the car
to such a profile itself, `sim.world`, and plans only steer). It knows the track, so it proves
a circuit drivable with the env's controls; it is not a baseline for a learner that sees only
its rays.
"""

from __future__ import annotations

import copy
import itertools

import numpy as np

from memphis_sumo.envs.actions import ACCELERATE, BRAKE, KEEP, LEFT, N_ACTIONS, RIGHT, STRAIGHT
from memphis_sumo.envs.pure_pursuit import PurePursuit
from memphis_sumo.sim import batch
from memphis_sumo.sim.world import SPEED_SLACK_MPS, CarWorld

HORIZON_STEPS = 15  # 3 s at dt 0.2: 24 m at 8 m/s, several turning radii
HOLD_STEPS = (1, 3, 6)  # how long a plan holds its first level before its second
OFFSET_WEIGHT = 0.5  # score = progress - this x distance from the centreline (both in pixels)
BRAKE_STEPS = (0, 2, 5, HORIZON_STEPS)  # speed control: a plan brakes this long, then speeds up
# speed control: score -= this x (1 - cos(heading error to the path)). A slow car turns round in
# a junction's width, and at a U-bend one that circles there ends plans projected onto the far
# branch (progress) while facing across it; this keeps it pointing along the route
HEADING_WEIGHT_M = 2.0


def _plans(levels: int, speed_control: bool) -> np.ndarray:
    """(P, 4) int plans (first level, hold steps, second level, brake steps). The paper's
    steering has no levels: there a "level" is the action held (+1 LEFT, -1 RIGHT, 0 STRAIGHT).
    Without speed control every plan's brake steps are 0 (its speed is never changed)."""
    span = range(-max(levels, 1), max(levels, 1) + 1)
    brakes = BRAKE_STEPS if speed_control else (0,)
    return np.array(list(itertools.product(span, HOLD_STEPS, span, brakes)), dtype=np.int64)


class Planner:
    """act_info(info) -> LEFT | RIGHT | STRAIGHT (+ 3 x a speed change with speed control) for
    the car of a MemphisTrackEnv (its world's car 0): pure pursuit's action when a copy driven
    by it survives `horizon` steps, else the first action of the best plan."""

    def __init__(self, world: CarWorld, pursuit: PurePursuit, horizon: int = HORIZON_STEPS):
        self.world = world
        self.pursuit = pursuit
        self.scout = copy.copy(pursuit)  # pure pursuit for the copy ahead (its own hint, level)
        self.horizon = int(horizon)
        self.levels = int(world.kernel_params[batch.P_STEER_LEVELS])
        self.variable_speed = world.kernel_params[batch.P_SPEED_CONTROL] > 0
        # the driver chooses the speed changes (speed_by "agent"), or the world does ("route")
        self.speed_control = self.variable_speed and world.route_speed is None
        self.cruise_mps = world.params.speed_mps  # the speed at batch.SPEED = 1
        if self.speed_control:
            c = world.params
            for driver in (self.pursuit, self.scout):
                driver.use_speed_profile(c.max_speed_mps, c.min_speed_mps, c.decel_mps2)
        self.plans = _plans(self.levels, self.speed_control)
        self.heading_weight_px = HEADING_WEIGHT_M / world.m_per_px if self.variable_speed else 0.0
        # the circuit's direction along each centreline segment, in the kernel's pixel frame
        dx, dy = np.diff(world.centre_x_px), np.diff(world.centre_y_px)
        self.path_heading = np.arctan2(-dy, dx)
        route = world.route_speed  # maps are shared
        self.sim = CarWorld(world.track, world.params, len(self.plans), route_speed=route)
        self.ahead = CarWorld(world.track, world.params, 1, route_speed=route)  # horizon ahead
        self._ahead_valid = False
        self.searched = 0  # decisions where pure pursuit would have crashed (diagnostics)

    @classmethod
    def for_env(cls, env, horizon: int = HORIZON_STEPS) -> Planner:
        """The driver for a MemphisTrackEnv (it reads the env's car state at every step)."""
        return cls(env.unwrapped.world, PurePursuit.for_env(env.unwrapped), horizon)

    def reset(self) -> None:
        self.pursuit.reset()
        self._ahead_valid = False

    def resync(self) -> None:
        """The car just took an action that was not this driver's: re-read its state (steering
        level, the copy ahead) at the next act_info."""
        self._ahead_valid = False

    def act_info(self, info: dict) -> int:
        """The action for the car's state now (read from the env's world; `info` for the pose)."""
        if not self._ahead_valid:  # a new episode, or the last action was not pure pursuit's
            level = int(self.world.istate[0, batch.STEER])
            self.pursuit.sync(level)
            self.scout.sync(level, self.pursuit.hint)
            self.ahead.state[:] = self.world.state[0]
            self.ahead.istate[:] = self.world.istate[0]
            steps = self.horizon
        else:  # the copy is horizon - 1 steps ahead of the car now: one more
            steps = 1
        action = self._pursue(self.pursuit, info["x_m"], info["y_m"], info["heading_rad"],
                              self.world.state[0, batch.SPEED])  # fmt: skip
        self._ahead_valid = self._scout(steps)
        if self._ahead_valid:
            return int(action)
        self.searched += 1
        return int(self._first_actions()[self._best()])

    def _pursue(self, driver, x_m: float, y_m: float, heading: float, speed: float) -> int:
        """Pure pursuit's steering; with speed control, and the speed change toward its
        speed profile (`pure_pursuit.speed_profile`)."""
        if not self.variable_speed:
            return driver.act(x_m, y_m, heading)
        v = self.cruise_mps * speed
        driver.speed_mps = v
        steer = driver.act(x_m, y_m, heading)
        if not self.speed_control:  # the world keeps the speed to the route's profile
            return steer
        target = driver.target_speed_mps()
        change = (
            ACCELERATE if v < target - 1e-6 else BRAKE if v > target + SPEED_SLACK_MPS else KEEP
        )
        return steer + N_ACTIONS * change

    def _throttle(self, steer: int | np.ndarray, brake: bool | np.ndarray = False):
        """The action that steers so and, with speed control, brakes or else accelerates (the
        env holds the speed at its top)."""
        if not self.speed_control:
            return steer
        return steer + N_ACTIONS * np.where(brake, BRAKE, ACCELERATE)

    def _scout(self, steps: int) -> bool:
        """Drive the copy `steps` more steps with pure pursuit; False if it leaves the road.
        (Deterministic: what the copy meets is what the car meets if it follows pure pursuit.)"""
        ahead = self.ahead
        for _ in range(steps):
            ahead.actions[0] = self._pursue(
                self.scout, *ahead.pose_m(0), ahead.state[0, batch.SPEED]
            )
            ahead.step(ahead.actions)
            if ahead.istate[0, batch.CTYPE] != batch.COLLISION_NONE:
                return False
        return True

    def _first_actions(self) -> np.ndarray:
        steer = self._actions_toward(self.plans[:, 0], self.world.istate[0, batch.STEER])
        return self._throttle(steer, self.plans[:, 3] > 0)

    def _actions_toward(self, target: np.ndarray, level: np.ndarray | int) -> np.ndarray:
        """The action that moves each car's steering one step toward `target`."""
        if self.levels <= 0:  # the paper's car: the target is the action itself
            return np.where(target > 0, LEFT, np.where(target < 0, RIGHT, STRAIGHT))
        return np.where(target > level, LEFT, np.where(target < level, RIGHT, STRAIGHT))

    def _best(self) -> int:
        """Index of the plan that survives longest, then scores best (first one on ties): the
        score is progress along the circuit less OFFSET_WEIGHT x the distance from the
        centreline where the plan ends (so it keeps to the street rather than a wide junction's
        corner, from where the way on may take longer than the horizon), and with speed control
        less the heading term (HEADING_WEIGHT_M)."""
        sim, w = self.sim, self.world
        sim.state[:] = w.state[0]
        sim.istate[:] = w.istate[0]
        start = sim.state[0, batch.PROGRESS]
        survived = np.zeros(len(self.plans), dtype=np.int64)
        score = np.zeros(len(self.plans))
        alive = np.ones(len(self.plans), dtype=bool)
        for t in range(self.horizon):
            holding = t < self.plans[:, 1]
            target = np.where(holding, self.plans[:, 0], self.plans[:, 2])
            steer = self._actions_toward(target, sim.istate[:, batch.STEER])
            sim.actions[:] = self._throttle(steer, t < self.plans[:, 3])
            sim.step(sim.actions)
            alive &= sim.istate[:, batch.CTYPE] == batch.COLLISION_NONE
            survived += alive
            if not alive.any():
                break
            s_px = sim.state[:, batch.S]
            offset = np.hypot(
                sim.state[:, batch.X] - np.interp(s_px, w.cum_s_px, w.centre_x_px),
                sim.state[:, batch.Y] - np.interp(s_px, w.cum_s_px, w.centre_y_px),
            )
            progress_px = (sim.state[:, batch.PROGRESS] - start) * w.length_px
            plan_score = progress_px - OFFSET_WEIGHT * offset
            if self.heading_weight_px:
                along = self.path_heading[sim.istate[:, batch.SEG]]
                plan_score -= self.heading_weight_px * (1.0 - np.cos(sim.state[:, batch.H] - along))
            score = np.where(alive, plan_score, score)
        return int(np.lexsort((-score, -survived))[0])
