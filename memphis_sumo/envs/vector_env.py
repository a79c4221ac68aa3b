"""`MemphisTrackVectorEnv`: N cars of MemphisTrack-v0 in one process, one kernel call per step.

`gymnasium.make_vec("MemphisTrack-v0", num_envs=N, vectorization_mode="vector_entry_point")`
builds it. The cars share one track and never see each other. Autoreset follows gymnasium's
default NEXT_STEP mode: after a car's episode ends (terminated or truncated), its next `step`
ignores its action, respawns it and runs the paper's do-nothing step, and returns the new first
observation with reward 0 and terminated = truncated = False.

`infos` holds arrays of length N (with the usual `_key` masks, all True) of the track env's
info keys (`memphis_sumo.envs.episode`).
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numba
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from memphis_sumo.envs.actions import STRAIGHT, action_names
from memphis_sumo.envs.episode import (
    COLLISION_TYPES,
    INFO_FLAGS,
    INFO_FLOATS,
    INFO_INTS,
    INFO_KEYS,
    episode_end,
    fill_info,
    fill_infos,
    info_arrays,
)
from memphis_sumo.envs.track_env import TrackEnvConfig, cached_track, obs_space, resolve_config
from memphis_sumo.errors import UserError
from memphis_sumo.sim import batch
from memphis_sumo.sim.rays import EMPTY_OBSTACLES
from memphis_sumo.sim.world import CarWorld, SpawnPool, place_car_at_s

SPAWN_POOL = 4096  # spawn poses drawn at a time


@numba.njit(cache=True)
def _first_bad_action(actions, n_actions) -> int:
    """Index of the first action outside 0..n_actions-1, or -1."""
    for i in range(actions.shape[0]):
        if actions[i] < 0 or actions[i] >= n_actions:
            return i
    return -1


@numba.njit(cache=True)
def _begin_step(
    actions, autoreset, spawn_s_px, centre_x_px, centre_y_px, cum_s_px, state, istate,
    lap_completed, out,
):  # fmt: skip
    """out = actions, except for the cars whose episode ended last step: respawn those (the
    k-th at arc length spawn_s_px[k]) and give them STRAIGHT, the paper's do-nothing step."""
    k = 0
    for i in range(actions.shape[0]):
        if autoreset[i]:
            place_car_at_s(i, spawn_s_px[k], centre_x_px, centre_y_px, cum_s_px, state, istate)
            k += 1
            lap_completed[i] = False
            out[i] = STRAIGHT
        else:
            out[i] = actions[i]


@numba.njit(cache=True)
def _finish_step(
    state, istate, reward, autoreset, end_on_lap, max_steps, steps, lap_completed, terminated,
    truncated, rewards, info_args, floats, flags, ints,
) -> int:  # fmt: skip
    """Per car after the kernel: step counts, lap flags, terminated / truncated, rewards and
    the info arrays (`episode.fill_info`); a car that was just respawned (`autoreset`) reports reward 0
    and neither flag. Sets `autoreset` for the next step and returns how many it holds."""
    n_ended = 0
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
            term, trunc = episode_end(
                istate[i, batch.CTYPE], lap_completed[i], end_on_lap, steps[i], max_steps
            )
            rewards[i] = reward[i]
        terminated[i] = term
        truncated[i] = trunc
        autoreset[i] = term or trunc
        n_ended += autoreset[i]
        fill_info(i, state, istate, steps, lap_completed, info_args, floats, flags, ints)
    return n_ended


_INFO_MASKS = tuple(f"_{name}" for name in INFO_KEYS)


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
        self.track = track if track is not None else cached_track(self.config)
        self.world = CarWorld(
            self.track,
            self.config.car_params(),
            self.num_envs,
            parallel,
            route_speed=self.config.route_speed(self.track.circuit),
        )
        self.metadata = {**self.metadata, "obs_layout": self.config.obs_layout}
        self.single_observation_space = obs_space(self.config.obs_layout.size)
        self.single_action_space = spaces.Discrete(self.config.n_actions)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.steps = np.zeros(self.num_envs, dtype=np.int64)
        self.lap_completed = np.zeros(self.num_envs, dtype=bool)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._actions = np.zeros(self.num_envs, dtype=np.int64)  # this step's, after autoreset
        self._n_ended = 0  # cars whose episode ended last step (autoreset respawns them)
        c = self.config
        w = self.world
        self._info_args = (w.m_per_px, w.x_min_m, w.y_max_m, c.reward_step, c.reward_crash)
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
        self._n_ended = int(self._autoreset.sum())
        return self.world.obs.copy(), self._infos()

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        acts = np.asarray(actions, dtype=np.int64).reshape(self.num_envs)
        if _first_bad_action(acts, self.single_action_space.n) >= 0:
            raise ValueError(
                f"actions: expected values {action_names(self.single_action_space.n)}, "
                f"got {actions!r}"
            )
        w = self.world
        spawn_s_m = self._spawns.next_s(self._n_ended, self.np_random, self.config.random_spawn)
        _begin_step(
            acts,
            self._autoreset,
            spawn_s_m / w.m_per_px,
            w.centre_x_px,
            w.centre_y_px,
            w.cum_s_px,
            w.state,
            w.istate,
            self.lap_completed,
            self._actions,
        )
        w.step(self._actions, self._obstacles())
        terminated = np.empty(self.num_envs, dtype=bool)
        truncated = np.empty(self.num_envs, dtype=bool)
        rewards = np.empty(self.num_envs, dtype=np.float64)
        floats, flags, ints = info_arrays(self.num_envs)
        self._n_ended = _finish_step(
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
            self._info_args,
            floats,
            flags,
            ints,
        )
        return w.obs.copy(), rewards, terminated, truncated, self._info_dict(floats, flags, ints)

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
        floats, flags, ints = info_arrays(self.num_envs)
        fill_infos(
            w.state, w.istate, self.steps, self.lap_completed, self._info_args, floats, flags, ints
        )
        return self._info_dict(floats, flags, ints)

    def _info_dict(self, floats, flags, ints) -> dict[str, Any]:
        """`infos`: the rows of the info arrays by name, each with its all-True `_name` mask."""
        info: dict[str, Any] = {}
        for rows, names in ((floats, INFO_FLOATS), (flags, INFO_FLAGS), (ints, INFO_INTS)):
            info.update(zip(names, rows, strict=True))
        info["collision_type"] = COLLISION_TYPES[info["collision_code"]]
        info.update(dict.fromkeys(_INFO_MASKS, self._true))
        return info
