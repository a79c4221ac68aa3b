"""Several tracks as one env: train a car on many circuits and networks at once.

`MultiTrackEnv` (one car): each reset draws the track to drive with the env's seeded RNG, so
`reset(seed=s)` gives the same track and spawn for the same s. `MultiTrackVectorEnv` (N cars):
the batch is cut into K blocks of near-equal size, block k's cars drive track k for their whole
life, stepped by that track's `MemphisTrackVectorEnv` (one kernel call per track and step), so
every track gets the same share of the experience. Both report `info["track"]` (the track's index) with the track env's
info keys, and need the same sensors and actions on every track.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from memphis_sumo.envs.track_env import MemphisTrackEnv, TrackEnvConfig
from memphis_sumo.envs.vector_env import MemphisTrackVectorEnv
from memphis_sumo.errors import UserError


def _check_same_spaces(envs: Sequence[Any], where: str) -> None:
    first = envs[0]
    for k, env in enumerate(envs[1:], start=1):
        obs_a, obs_b = first.observation_space, env.observation_space
        if hasattr(first, "single_observation_space"):
            obs_a, obs_b = first.single_observation_space, env.single_observation_space
        if obs_a != obs_b:
            raise UserError(f"{where}: track {k} observes {obs_b}, track 0 {obs_a}")
        layout_a, layout_b = first.metadata.get("obs_layout"), env.metadata.get("obs_layout")
        if layout_a != layout_b:
            raise UserError(f"{where}: track {k} observes {layout_b}, track 0 {layout_a}")


class MultiTrackEnv(gymnasium.Env):
    """The track env on one of several tracks, drawn at each reset."""

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 30}

    def __init__(
        self,
        configs: Sequence[TrackEnvConfig],
        names: Sequence[str] | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        if not configs:
            raise UserError("MultiTrackEnv: expected at least one track")
        self.envs = [MemphisTrackEnv(c, render_mode=render_mode, **overrides) for c in configs]
        _check_same_spaces(self.envs, "MultiTrackEnv")
        self.names = list(names) if names is not None else [str(k) for k in range(len(configs))]
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "obs_layout": self.envs[0].metadata["obs_layout"]}
        self.observation_space = self.envs[0].observation_space
        self.action_space = self.envs[0].action_space
        self.current = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Draw a track (options={'track': k} to choose), then reset it with a seed drawn from
        the same RNG."""
        super().reset(seed=seed)
        options = dict(options or {})
        k = options.pop("track", None)
        self.current = int(self.np_random.integers(len(self.envs)) if k is None else k)
        obs, info = self.envs[self.current].reset(
            seed=int(self.np_random.integers(2**31)), options=options
        )
        return obs, self._tag(info)

    def draw_track(self, seed: int) -> tuple[int, int]:
        """(track, that track env's reset seed) of `reset(seed=seed)`, without resetting: what
        a batched evaluation needs to run the same episodes side by side."""
        rng, _ = gymnasium.utils.seeding.np_random(seed)
        track = int(rng.integers(len(self.envs)))
        return track, int(rng.integers(2**31))

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.envs[self.current].step(action)
        return obs, reward, terminated, truncated, self._tag(info)

    def _tag(self, info: dict[str, Any]) -> dict[str, Any]:
        info["track"] = self.current
        info["track_name"] = self.names[self.current]
        return info

    @property
    def track(self):
        """The track being driven (for rendering and plots)."""
        return self.envs[self.current].track

    def render(self):
        return self.envs[self.current].render()

    def close(self) -> None:
        for env in self.envs:
            env.close()


class MultiTrackVectorEnv(VectorEnv):
    """N cars over K tracks (a block of cars per track), with the track env's vector API."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int, configs: Sequence[TrackEnvConfig], **overrides: Any) -> None:
        if not configs:
            raise UserError("MultiTrackVectorEnv: expected at least one track")
        if num_envs < len(configs):
            raise UserError(
                f"num_envs: expected at least one car per track ({len(configs)}), got {num_envs}"
            )
        self.num_envs = int(num_envs)
        # cars of track k: the slice [start_k, start_k + count_k) of the batch; counts differ
        # by at most one
        counts = [len(range(k, num_envs, len(configs))) for k in range(len(configs))]
        self.envs = [
            MemphisTrackVectorEnv(n, config=c, **overrides)
            for n, c in zip(counts, configs, strict=True)
        ]
        _check_same_spaces(self.envs, "MultiTrackVectorEnv")
        self._slices = []
        start = 0
        for n in counts:
            self._slices.append(slice(start, start + n))
            start += n
        self._track_of_car = np.concatenate(
            [np.full(n, k, dtype=np.int64) for k, n in enumerate(counts)]
        )
        self.metadata = {**self.metadata, "obs_layout": self.envs[0].metadata["obs_layout"]}
        self.single_observation_space = self.envs[0].single_observation_space
        self.single_action_space = self.envs[0].single_action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every track's cars; track k's vector env gets a seed derived from (seed, k)."""
        super().reset(seed=seed)
        results = []
        for k, env in enumerate(self.envs):
            sub_seed = None if seed is None else [int(seed), k]
            results.append(env.reset(seed=sub_seed, options=options))
        obs = np.concatenate([r[0] for r in results])
        return obs, self._join_infos([r[1] for r in results])

    def step(self, actions: Any):
        acts = np.asarray(actions, dtype=np.int64).reshape(self.num_envs)
        results = [env.step(acts[s]) for env, s in zip(self.envs, self._slices, strict=True)]
        obs, rewards, terminated, truncated = (
            np.concatenate([r[i] for r in results]) for i in range(4)
        )
        return obs, rewards, terminated, truncated, self._join_infos([r[4] for r in results])

    def _join_infos(self, infos: list[dict[str, Any]]) -> dict[str, Any]:
        joined = {key: np.concatenate([info[key] for info in infos]) for key in infos[0]}
        joined["track"] = self._track_of_car
        joined["_track"] = np.ones(self.num_envs, dtype=bool)
        return joined

    def close_extras(self, **kwargs: Any) -> None:
        for env in self.envs:
            env.close()


def track_envs(env: Any) -> list[MemphisTrackEnv]:
    """The single-track envs inside `env`: a MultiTrackEnv's tracks, the track env itself, or
    none (e.g. a traffic env)."""
    base = env.unwrapped
    if isinstance(base, MultiTrackEnv):
        return list(base.envs)
    return [base] if isinstance(base, MemphisTrackEnv) else []


def laps_out_of_reach(env: Any) -> list[str]:
    """A line for each track of `env` where no random-spawn episode can complete a lap, so
    every lap rate on it reads 0: its episode limit is shorter than one lap, or its circuit
    doubles back more tightly than the car can turn round (`track.bends`)."""
    from memphis_sumo.track.bends import tight_u_bends

    base = env.unwrapped
    names = base.names if isinstance(base, MultiTrackEnv) else None
    lines = []
    for k, track_env in enumerate(track_envs(env)):
        circuit = track_env.track.circuit
        if circuit is None:  # network mode: no lap to complete
            continue
        name = names[k] if names is not None else circuit.name
        c = track_env.config
        reach_m, lap_m = c.max_steps * c.top_speed_mps * c.dt_s, circuit.length_m
        if reach_m < lap_m:
            lines.append(
                f"track {name!r}: an episode ends after {c.max_steps} steps ({reach_m:.0f} m), "
                f"less than one lap ({lap_m:.0f} m), so no episode can complete a lap (raise "
                "[env] max_steps)"
            )
        gap = c.u_bend_gap_m()
        lines.extend(f"track {name!r}: {bend.warning(gap)}" for bend in tight_u_bends(circuit, gap))
    return lines
