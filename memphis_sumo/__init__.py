"""memphis_sumo: RL driving research on real street networks (SUMO + gymnasium + torch).

Importing the package registers the gymnasium environments; it never needs SUMO binaries.
"""

from __future__ import annotations

import gymnasium

__version__ = "0.1.0"

gymnasium.register(
    id="MemphisTrack-v0",
    entry_point="memphis_sumo.envs.track_env:MemphisTrackEnv",
    vector_entry_point="memphis_sumo.envs.vector_env:MemphisTrackVectorEnv",
)
gymnasium.register(
    id="MemphisTraffic-v0",
    entry_point="memphis_sumo.scenario.factories:make_traffic_env",
)
