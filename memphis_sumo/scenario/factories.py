"""Envs from scenarios: the one place that turns a scenario (file) into gymnasium envs.

Envs themselves take resolved configs only; this layer reads the scenario, builds its network
on demand and hands the env its files and configs. It also holds the factory behind
`gymnasium.make("MemphisTraffic-v0", scenario=...)` and the worker of the traffic vector env.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym

from memphis_sumo.errors import UserError
from memphis_sumo.scenario.files import Scenario, TrackSet, default_scenario_path, load_scenario

TRACK_ENV_ID = "MemphisTrack-v0"

EnvFactory = Callable[[], gym.Env]
VecFactory = Callable[[int], gym.vector.VectorEnv]


def as_scenario(scenario: Scenario | TrackSet | str | Path | None) -> Scenario | TrackSet:
    """A Scenario (or TrackSet) from itself, a file, or None (the default light-traffic one)."""
    if isinstance(scenario, (Scenario, TrackSet)):
        return scenario
    return load_scenario(Path(scenario) if scenario is not None else default_scenario_path())


def resolved_traffic(
    scenario: Scenario,
    end_s: float | None,
    backend: str | None = None,
    gui: bool | None = None,
    sumo_seed: int | None = None,
):
    """The scenario's TrafficConfig with run-time choices applied (the env validates it)."""
    from memphis_sumo.sumo.backend import check_backend_name

    traffic = scenario.traffic_config()
    changes: dict[str, Any] = {}
    if traffic.duration_s is None and end_s is not None:
        changes["duration_s"] = end_s
    if backend is not None:
        changes["backend"] = check_backend_name(backend)
    if gui is not None:
        changes["gui"] = gui
        if gui and backend is None:
            changes["backend"] = "traci"
    if sumo_seed is not None:
        changes["sumo_seed"] = int(sumo_seed)
    return dataclasses.replace(traffic, **changes)


def make_env(
    scenario: Scenario | str | Path | None,
    render_mode: str | None = None,
    seed: int | None = None,
    backend: str | None = None,
    gui: bool | None = None,
    **overrides: Any,
) -> gym.Env:
    """MemphisTrafficEnv when the scenario has traffic, MultiTrackEnv for a track set, else
    MemphisTrackEnv.

    `seed` seeds SUMO's driver randomness (traffic envs); `backend` and `gui` override the
    scenario's [traffic] table; `overrides` are TrackEnvConfig fields (e.g. random_spawn=True).
    """
    scenario = as_scenario(scenario)
    if isinstance(scenario, TrackSet):
        from memphis_sumo.envs.multi_track import MultiTrackEnv

        names = [t.name for t in scenario.tracks]
        return MultiTrackEnv(scenario.env_configs(), names, render_mode=render_mode, **overrides)
    config = scenario.env_config()
    if not scenario.has_traffic:
        from memphis_sumo.envs.track_env import MemphisTrackEnv

        return MemphisTrackEnv(config=config, render_mode=render_mode, **overrides)
    from memphis_sumo.envs.traffic_env import MemphisTrafficEnv

    files = scenario.sumo_files()
    traffic = resolved_traffic(scenario, files.end_s, backend, gui, seed)
    return MemphisTrafficEnv(
        net_file=files.net_file,
        routes_file=files.routes_file,
        traffic=traffic,
        config=config,
        render_mode=render_mode,
        **overrides,
    )


def make_traffic_env(scenario: Scenario | str | Path | None = None, **kwargs: Any) -> gym.Env:
    """The entry point of `MemphisTraffic-v0`: `make_env` of a scenario with traffic."""
    scenario = as_scenario(scenario)
    if isinstance(scenario, TrackSet) or not scenario.has_traffic:
        where = scenario.path or scenario.name
        raise UserError(f"{where}: MemphisTraffic-v0 needs a scenario with a [traffic] table")
    return make_env(scenario, **kwargs)


def _make_worker_env(scenario: Scenario | str, index: int, seed: int, overrides: dict[str, Any]):
    """Env `index` of a traffic vector env, built in its subprocess (module level: picklable)."""
    return make_env(scenario, seed=seed + index, **overrides)


def make_traffic_vector_env(
    scenario: Scenario | str | Path,
    num_envs: int,
    *,
    seed: int = 0,
    context: str = "spawn",
    spin_s: float | None = None,
    local_first: bool = True,
    **overrides: Any,
) -> gym.vector.VectorEnv:
    """`num_envs` traffic envs, env 0 in this process and the others in worker processes
    (libsumo holds one simulation per process), so training scales with cores; env i seeds
    SUMO with `seed + i`. Workers start by 'spawn', so no SUMO state is ever inherited by fork;
    a killed worker is restarted and its episode ended (`envs.traffic_vector.RestartingVectorEnv`);
    gymnasium's next-step autoreset. `spin_s`: how long a worker polls for its next command
    before it blocks (default WORKER_SPIN_S); `local_first=False`: every env in a worker."""
    from memphis_sumo.envs.traffic_vector import WORKER_SPIN_S, RestartingVectorEnv

    if num_envs < 1:
        raise UserError(f"num_envs: expected >= 1, got {num_envs}")
    if isinstance(scenario, Path):
        scenario = str(scenario)
    fns = [
        functools.partial(_make_worker_env, scenario, i, seed, dict(overrides))
        for i in range(num_envs)
    ]
    spin_s = WORKER_SPIN_S if spin_s is None else spin_s
    return RestartingVectorEnv(fns, context=context, spin_s=spin_s, local_first=local_first)


def env_factories(
    scenario: Scenario | str | Path | None = None,
    render_mode: str | None = None,
    **overrides: Any,
) -> tuple[EnvFactory, VecFactory]:
    """`(make_env, make_vec)` for training and evaluation: single envs, and `make_vec(n)` for
    n cars in parallel.

    `overrides` are TrackEnvConfig fields (e.g. `random_spawn=True`, `max_steps=...`). Without
    a scenario, `MemphisTrack-v0` with its defaults (the empty campus loop). Track-only envs
    batch through the track env's vector entry point (one kernel call for all cars), traffic
    scenarios through `make_traffic_vector_env`.
    """
    import memphis_sumo  # noqa: F401  (registers the envs)

    loaded = None if scenario is None else as_scenario(scenario)
    config = (
        {} if loaded is None or isinstance(loaded, TrackSet) else {"config": loaded.env_config()}
    )

    def single() -> gym.Env:
        if loaded is None:
            return gym.make(TRACK_ENV_ID, render_mode=render_mode, **overrides)
        return make_env(loaded, render_mode=render_mode, **overrides)

    def vector(num_envs: int) -> gym.vector.VectorEnv:
        if num_envs == 1:  # one car: the plain env in a SyncVectorEnv (same env as evaluation)
            return gym.vector.SyncVectorEnv([single])
        if loaded is not None and loaded.has_traffic:
            return make_traffic_vector_env(loaded, num_envs, **overrides)
        if isinstance(loaded, TrackSet):
            from memphis_sumo.envs.multi_track import MultiTrackVectorEnv

            return MultiTrackVectorEnv(num_envs, loaded.env_configs(), **overrides)
        return gym.make_vec(
            TRACK_ENV_ID,
            num_envs=num_envs,
            vectorization_mode="vector_entry_point",
            **config,
            **overrides,
        )

    return single, vector
