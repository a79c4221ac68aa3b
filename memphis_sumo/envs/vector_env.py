"""`MemphisTrackVectorEnv`: N cars of MemphisTrack-v0 in one process, one kernel call per step.

`gymnasium.make_vec("MemphisTrack-v0", num_envs=N, vectorization_mode="vector_entry_point")`
builds it. The cars share one track and never see each other. Autoreset follows gymnasium's
default NEXT_STEP mode: after a car's episode ends (terminated or truncated), its next `step`
ignores its action, respawns it and runs the paper's do-nothing step, and returns the new first
observation with reward 0 and terminated = truncated = False.

`infos` holds arrays of length N (with the usual `_key` masks, all True): lap_completed,
progress, distance_m, x_m, y_m, heading_rad, collision, collision_code (0 none, 1 road,
2 vehicle), steps, reward_step, reward_crash.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numba
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from memphis_sumo.envs.actions import N_ACTIONS, STRAIGHT
from memphis_sumo.envs.track_env import TrackEnvConfig, load_track, obs_space, resolve_config
from memphis_sumo.errors import UserError
from memphis_sumo.sim import batch
from memphis_sumo.sim.rays import EMPTY_OBSTACLES
from memphis_sumo.sim.world import CarWorld, SpawnPool

SPAWN_POOL = 4096  # spawn poses drawn at a time


@numba.njit(cache=True)
def _prepare_actions(actions, autoreset, out) -> int:
    """out = actions, with STRAIGHT (the do-nothing step) for cars being respawned; returns the
    index of the first action outside 0..N_ACTIONS-1, or -1."""
    for i in range(actions.shape[0]):
        a = actions[i]
        if a < 0 or a >= N_ACTIONS:
            return i
        out[i] = STRAIGHT if autoreset[i] else a
    return -1


@numba.njit(cache=True)
def _finish_step(
    state, istate, reward, autoreset, end_on_lap, max_steps, steps, lap_completed, terminated,
    truncated, rewards,
):  # fmt: skip
    """Per car after the kernel: step counts, lap flags, terminated / truncated and rewards; a
    car that was just respawned (`autoreset`) reports reward 0 and neither flag. Sets
    `autoreset` for the next step."""
    for i in range(state.shape[0]):
        if autoreset[i]:
            steps[i] = 0
            term = False
            trunc = False
            rewards[i] = 0.0
        else:
            steps[i] += 1
            if state[i, batch.PROGRESS] >= 1.0:
                lap_completed[i] = True
            term = istate[i, batch.CTYPE] != batch.COLLISION_NONE or (
                end_on_lap and lap_completed[i]
            )
            trunc = steps[i] >= max_steps and not term
            rewards[i] = reward[i]
        terminated[i] = term
        truncated[i] = trunc
        autoreset[i] = term or trunc


@numba.njit(cache=True)
def _fill_infos(
    state, istate, steps, lap_completed, m_per_px, x_min_m, y_max_m, reward_step, reward_crash,
    floats, flags, ints,
):  # fmt: skip
    """The info arrays, as rows of `floats`, `flags` and `ints` in the order of INFO_FLOATS,
    INFO_FLAGS and INFO_INTS (one call instead of a dozen numpy expressions a step)."""
    for i in range(state.shape[0]):
        code = istate[i, batch.CTYPE]
        crashed = code != batch.COLLISION_NONE
        floats[0, i] = state[i, batch.PROGRESS]
        floats[1, i] = state[i, batch.DIST] * m_per_px
        floats[2, i] = x_min_m + state[i, batch.X] * m_per_px
        floats[3, i] = y_max_m - state[i, batch.Y] * m_per_px
        floats[4, i] = state[i, batch.H]
        floats[5, i] = 0.0 if crashed else reward_step
        floats[6, i] = reward_crash if crashed else 0.0
        flags[0, i] = lap_completed[i]
        flags[1, i] = crashed
        ints[0, i] = code
        ints[1, i] = steps[i]


INFO_FLOATS = ("progress", "distance_m", "x_m", "y_m", "heading_rad", "reward_step", "reward_crash")
INFO_FLAGS = ("lap_completed", "collision")
INFO_INTS = ("collision_code", "steps")
_INFO_MASKS = tuple(f"_{name}" for name in INFO_FLOATS + INFO_FLAGS + INFO_INTS)


class MemphisTrackVectorEnv(VectorEnv):
    """N independent cars on the same circuit, stepped together by `batch_step`."""

    metadata = {"render_modes": ["rgb_array"], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        config: TrackEnvConfig | None = None,
        render_mode: str | None = None,
        track=None,
        max_episode_steps: int | None = None,
        parallel: bool | None = None,
        **overrides: Any,
    ) -> None:
        """`parallel=True`: step the cars on numba's threads (only for num_envs >= 256; off by
        default because on a busy machine it is slower than one thread)."""
        if int(num_envs) < 1:
            raise UserError(f"num_envs: expected >= 1, got {num_envs!r}")
        if max_episode_steps is not None:
            overrides["max_steps"] = int(max_episode_steps)
        self.config = resolve_config(config, overrides)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise UserError(f"render_mode: expected 'rgb_array' or None, got {render_mode!r}")
        self.render_mode = render_mode
        self.num_envs = int(num_envs)
        self.track = track if track is not None else load_track(self.config)
        self.world = CarWorld(self.track, self.config.car_params(), self.num_envs, parallel)
        self.single_observation_space = obs_space(self.config.num_sensors)
        self.single_action_space = spaces.Discrete(N_ACTIONS)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.steps = np.zeros(self.num_envs, dtype=np.int64)
        self.lap_completed = np.zeros(self.num_envs, dtype=bool)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._actions = np.zeros(self.num_envs, dtype=np.int64)  # this step's, after autoreset
        self._true = np.ones(self.num_envs, dtype=bool)
        self._renderer = None
        self._spawns = SpawnPool(self.world, SPAWN_POOL)

    # -- gymnasium API --------------------------------------------------------------------------
    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Respawn every car, then the do-nothing step. Options: 'reset_mask' bool[N] (respawn
        only those), 'poses_m' (n, 3) x_m, y_m, heading_rad for the respawned cars."""
        if isinstance(seed, (list, tuple)):
            seed = int(np.random.SeedSequence(list(seed)).generate_state(1)[0])
        super().reset(seed=seed)
        if seed is not None:
            self._spawns.clear()
        which = np.ones(self.num_envs, dtype=bool)
        if options and "reset_mask" in options:
            which = np.asarray(options["reset_mask"], dtype=bool)
        idx = np.flatnonzero(which)
        if options and "poses_m" in options:
            self.world.place(idx, np.asarray(options["poses_m"], dtype=np.float64))
            self.lap_completed[idx] = False
        else:
            self._respawn(idx)
        actions = np.full(self.num_envs, STRAIGHT, dtype=np.int64)
        # cars not being reset still must not move: step only the respawned ones
        self._step_subset(idx, actions)
        self.steps[idx] = 0
        self._autoreset[idx] = False
        return self.world.obs.copy(), self._infos()

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        acts = np.asarray(actions, dtype=np.int64).reshape(self.num_envs)
        bad = _prepare_actions(acts, self._autoreset, self._actions)
        if bad >= 0:
            raise ValueError(f"actions: expected values in 0..{N_ACTIONS - 1}, got {actions!r}")
        if self._autoreset.any():
            self._respawn(np.flatnonzero(self._autoreset))
        w = self.world
        w.step(self._actions, self._obstacles())
        terminated = np.empty(self.num_envs, dtype=bool)
        truncated = np.empty(self.num_envs, dtype=bool)
        rewards = np.empty(self.num_envs, dtype=np.float64)
        _finish_step(
            w.state,
            w.istate,
            w.reward,
            self._autoreset,
            self.config.end_on_lap,
            self.config.max_steps,
            self.steps,
            self.lap_completed,
            terminated,
            truncated,
            rewards,
        )
        return w.obs.copy(), rewards, terminated, truncated, self._infos()

    def render(self) -> tuple[np.ndarray, ...] | None:
        """rgb_array frames of every car (each drawn alone on the track)."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode")
            return None
        from memphis_sumo.envs.render import car_render_state, renderer_for

        if self._renderer is None:
            self._renderer = renderer_for(self.world, self.config)
        dist = self.world.distances_px()
        no_trail = np.zeros((0, 2))
        frames = [
            self._renderer.frame(
                car_render_state(self.world, i, dist[i], no_trail, EMPTY_OBSTACLES)
            )
            for i in range(self.num_envs)
        ]
        return tuple(frames)

    def close_extras(self, **kwargs: Any) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- internals ------------------------------------------------------------------------------
    def _obstacles(self) -> np.ndarray:
        """Obstacles all cars see (K, 5) px; none on the track."""
        return EMPTY_OBSTACLES

    def _respawn(self, idx: np.ndarray) -> None:
        """Place cars `idx` at the next spawn poses (autoreset respawns a few cars every step:
        the pool draws them SPAWN_POOL at a time)."""
        if idx.size == 0:
            return
        self._spawns.respawn(idx, self.np_random, self.config.random_spawn)
        self.lap_completed[idx] = False

    def _step_subset(self, idx: np.ndarray, actions: np.ndarray) -> None:
        """Step only cars `idx` (used by reset, so the other cars keep their state)."""
        if idx.size == self.num_envs:
            self.world.step(actions, self._obstacles())
            return
        if idx.size == 0:
            return
        saved = (self.world.state.copy(), self.world.istate.copy(), self.world.obs.copy())
        self.world.step(actions, self._obstacles())
        keep = np.ones(self.num_envs, dtype=bool)
        keep[idx] = False
        self.world.state[keep] = saved[0][keep]
        self.world.istate[keep] = saved[1][keep]
        self.world.obs[keep] = saved[2][keep]

    def _infos(self) -> dict[str, Any]:
        w = self.world
        c = self.config
        floats = np.empty((len(INFO_FLOATS), self.num_envs), dtype=np.float64)
        flags = np.empty((len(INFO_FLAGS), self.num_envs), dtype=bool)
        ints = np.empty((len(INFO_INTS), self.num_envs), dtype=np.int64)
        _fill_infos(
            w.state,
            w.istate,
            self.steps,
            self.lap_completed,
            w.m_per_px,
            w.x_min_m,
            w.y_max_m,
            c.reward_step,
            c.reward_crash,
            floats,
            flags,
            ints,
        )
        info: dict[str, Any] = {}
        for rows, names in ((floats, INFO_FLOATS), (flags, INFO_FLAGS), (ints, INFO_INTS)):
            info.update(zip(names, rows, strict=True))
        info.update(dict.fromkeys(_INFO_MASKS, self._true))
        return info
