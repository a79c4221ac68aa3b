"""Env factories for training and evaluation: the track env, or whatever a scenario file names."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym

TRACK_ENV_ID = "MemphisTrack-v0"

EnvFactory = Callable[[], gym.Env]
VecFactory = Callable[[int], gym.vector.VectorEnv]


def env_factories(
    scenario: Path | None = None,
    render_mode: str | None = None,
    **overrides: Any,
) -> tuple[EnvFactory, VecFactory]:
    """`(make_env, make_vec)`: single envs, and `make_vec(n)` for n cars in parallel.

    `overrides` are TrackEnvConfig fields (e.g. `random_spawn=True`, `max_steps=...`). Without
    a scenario, `MemphisTrack-v0` with its defaults (the empty campus loop); with one,
    `Scenario.make_env`. Track-only envs batch through the track env's vector entry point
    (one kernel call for all cars), traffic scenarios through `Scenario.make_vector_env`.
    """
    import memphis_sumo  # noqa: F401  (registers the envs)

    if scenario is None:

        def make_env() -> gym.Env:
            return gym.make(TRACK_ENV_ID, render_mode=render_mode, **overrides)

        def batched(num_envs: int) -> gym.vector.VectorEnv:
            return gym.make_vec(
                TRACK_ENV_ID,
                num_envs=num_envs,
                vectorization_mode="vector_entry_point",
                **overrides,
            )

    else:
        from memphis_sumo.scenario import load_scenario

        loaded = load_scenario(Path(scenario))

        def make_env() -> gym.Env:
            return loaded.make_env(render_mode=render_mode, **overrides)

        def batched(num_envs: int) -> gym.vector.VectorEnv:
            if loaded.has_traffic:
                return loaded.make_vector_env(num_envs, **overrides)
            return gym.make_vec(
                TRACK_ENV_ID,
                num_envs=num_envs,
                vectorization_mode="vector_entry_point",
                config=loaded.env_config(),
                **overrides,
            )

    def make_vec(num_envs: int) -> gym.vector.VectorEnv:
        if num_envs == 1:  # one car: the plain env in a SyncVectorEnv (same env as evaluation)
            return gym.vector.SyncVectorEnv([make_env])
        return batched(num_envs)

    return make_env, make_vec
