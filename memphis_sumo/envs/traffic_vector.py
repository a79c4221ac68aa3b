"""Several traffic envs in parallel, one subprocess each (libsumo holds one simulation per process).

A thin use of gymnasium's AsyncVectorEnv (its autoreset conventions apply). Workers start
with the 'spawn' method so no SUMO state is ever inherited from the parent by fork.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import gymnasium


def _make_worker_env(scenario: Any, index: int, seed: int, overrides: dict[str, Any]):
    """Build env `index` of the vector in its subprocess (module level: picklable)."""
    from memphis_sumo.scenario import Scenario, load_scenario

    if not isinstance(scenario, Scenario):
        scenario = load_scenario(Path(scenario))
    return scenario.make_env(seed=seed + index, **overrides)


def make_traffic_vector_env(
    scenario: Any,
    num_envs: int,
    *,
    seed: int = 0,
    context: str = "spawn",
    **overrides: Any,
) -> gymnasium.vector.AsyncVectorEnv:
    """`num_envs` envs of `scenario` (a Scenario or a scenario file) in subprocesses; env i
    seeds SUMO with `seed + i`. `overrides` are TrackEnvConfig fields."""
    if num_envs < 1:
        raise ValueError(f"num_envs must be >= 1, got {num_envs}")
    if isinstance(scenario, (str, Path)):
        scenario = str(scenario)
    fns = [
        functools.partial(_make_worker_env, scenario, i, seed, dict(overrides))
        for i in range(num_envs)
    ]
    return gymnasium.vector.AsyncVectorEnv(fns, context=context)
