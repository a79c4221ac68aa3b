"""Checkpoint files: weights, config and training counters as plain tensors/dicts/numbers.

Every file loads with `torch.load(weights_only=True)` (no pickled classes, nothing executed).
A model file (`best.pt`) holds the Q-network and its config; a run checkpoint (`last.pt`) adds
the `training` entry that `--resume` needs (target net, optimizer, counters, RNG states, replay
contents, episode history). A missing, corrupt or mismatched file is a one-line `UserError`.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import torch

from memphis_sumo.agents.algorithms import ALGORITHMS, AgentConfig, GreedyPolicy
from memphis_sumo.agents.networks import QNetwork
from memphis_sumo.agents.priority import PriorityPolicy
from memphis_sumo.atomic import atomic_write_bytes
from memphis_sumo.config import from_dict, to_dict
from memphis_sumo.envs.observation import ObsLayout
from memphis_sumo.errors import UserError

FORMAT = "memphis_sumo.agent"
VERSION = 1


def model_payload(
    config: AgentConfig, net: QNetwork | None, obs_size: int, layout: ObsLayout | None = None
) -> dict[str, Any]:
    """The part of every checkpoint that `evaluate` needs: config, sizes, columns, weights."""
    layout = layout if layout is not None else ObsLayout(rays=obs_size)
    return {
        "format": FORMAT,
        "version": VERSION,
        "algo": config.algo,
        "obs_size": int(obs_size),
        "obs_layout": layout.to_dict(),
        "n_actions": 3 if net is None else net.n_actions,
        "agent_config": to_dict(config),
        "q_network": None if net is None else net.state_dict(),
    }


def save_checkpoint(path: Path, payload: dict[str, Any]) -> None:
    """Serialise `payload` and write it atomically (a kill never leaves half a file)."""
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    atomic_write_bytes(Path(path), buffer.getvalue())


def load_checkpoint(path: Path) -> dict[str, Any]:
    """Read a checkpoint safely; a missing, unreadable or foreign file is a UserError."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: checkpoint not found")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a corrupt file
        first_line = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise UserError(f"{path}: not a readable checkpoint ({first_line[:120]})") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise UserError(f"{path}: not a memphis-sumo agent checkpoint (no '{FORMAT}' format tag)")
    if payload.get("version") != VERSION:
        raise UserError(
            f"{path}: checkpoint version {payload.get('version')!r}, expected {VERSION}"
        )
    for key in ("algo", "obs_size", "n_actions", "agent_config", "q_network"):
        if key not in payload:
            raise UserError(f"{path}: checkpoint lacks the '{key}' entry")
    for key in ("obs_size", "n_actions"):
        value = payload[key]
        if not isinstance(value, int) or isinstance(value, bool) or not 1 <= value <= 4096:
            raise UserError(f"{path}: checkpoint {key} {value!r}: expected an integer in [1, 4096]")
    if not isinstance(payload["agent_config"], dict):
        kind = type(payload["agent_config"]).__name__
        raise UserError(f"{path}: checkpoint agent_config: expected a table, got {kind}")
    return payload


def config_from_payload(payload: dict[str, Any], path: Path) -> AgentConfig:
    """The AgentConfig stored in a checkpoint (validated like a config file)."""
    data = dict(payload["agent_config"])
    if "hidden_sizes" in data:
        data["hidden_sizes"] = tuple(data["hidden_sizes"])
    return from_dict(AgentConfig, data, where=f"{path}: agent_config")


def layout_from_payload(payload: dict[str, Any], path: Path) -> ObsLayout:
    """The observation columns a checkpoint's model reads (older ones: all rays)."""
    try:
        return ObsLayout.from_dict(
            payload.get("obs_layout"), int(payload["obs_size"]), f"{path}: checkpoint"
        )
    except ValueError as exc:
        raise UserError(str(exc)) from None


def network_from_payload(payload: dict[str, Any], config: AgentConfig, path: Path) -> QNetwork:
    """Rebuild the Q-network and load its weights; a shape mismatch is a UserError."""
    net = QNetwork(
        int(payload["obs_size"]),
        int(payload["n_actions"]),
        config.hidden_sizes,
        config.input_transform,
        log_columns=layout_from_payload(payload, path).rays,
    )
    state = payload["q_network"]
    if not isinstance(state, dict):
        raise UserError(f"{path}: checkpoint has no Q-network weights for algo {config.algo!r}")
    try:
        net.load_state_dict(state)
    except RuntimeError as exc:
        detail = " ".join(str(exc).split())[:160]
        raise UserError(
            f"{path}: weights do not fit the architecture {net.obs_size} -> "
            f"{' -> '.join(map(str, config.hidden_sizes))} -> {net.n_actions} ({detail})"
        ) from None
    return net


def load_policy(path: Path, obs_size: int | None = None) -> GreedyPolicy | PriorityPolicy:
    """A greedy policy from a checkpoint; `obs_size` (if given) must match the model's."""
    path = Path(path)
    payload = load_checkpoint(path)
    config = config_from_payload(payload, path)
    if config.algo not in ALGORITHMS:  # pragma: no cover - from_dict already checks
        raise UserError(f"{path}: unknown algo {config.algo!r}")
    model_obs = int(payload["obs_size"])
    if obs_size is not None and model_obs != obs_size:
        raise UserError(
            f"{path}: model was trained for {model_obs} sensors, but the environment "
            f"observes {obs_size}"
        )
    layout = layout_from_payload(payload, path)
    if config.algo == "priority":
        return PriorityPolicy(layout, config.priority_margin)
    return GreedyPolicy(network_from_payload(payload, config, path), config, layout)
