"""Scenarios: read scenario files (`files`) and build the envs they describe (`factories`)."""

from __future__ import annotations

from memphis_sumo.scenario.factories import (
    EnvFactory,
    VecFactory,
    env_factories,
    make_env,
    make_traffic_env,
    make_traffic_vector_env,
)
from memphis_sumo.scenario.files import (
    ExternalNetwork,
    Scenario,
    SumoFiles,
    TrackSet,
    default_scenario_path,
    load_scenario,
)

__all__ = [
    "EnvFactory",
    "ExternalNetwork",
    "Scenario",
    "SumoFiles",
    "TrackSet",
    "VecFactory",
    "default_scenario_path",
    "env_factories",
    "load_scenario",
    "make_env",
    "make_traffic_env",
    "make_traffic_vector_env",
]
