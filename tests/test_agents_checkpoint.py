"""Checkpoints: round trip under weights_only loading, and one-line errors for bad files."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from memphis_sumo.agents.algorithms import GreedyPolicy, make_config
from memphis_sumo.agents.checkpoint import (
    load_checkpoint,
    load_policy,
    model_payload,
    save_checkpoint,
)
from memphis_sumo.agents.networks import QNetwork
from memphis_sumo.agents.priority import PriorityPolicy
from memphis_sumo.config import to_dict
from memphis_sumo.errors import UserError


def _save(tmp_path, algo="modified-dqn", net=None, **overrides):
    cfg = make_config(algo, "tuned", **overrides)
    net = net if net is not None else QNetwork(7, 3, cfg.hidden_sizes, cfg.input_transform)
    path = tmp_path / "model.pt"
    save_checkpoint(path, model_payload(cfg, net, 7))
    return path, cfg, net


def test_round_trip_gives_the_same_policy(tmp_path):
    torch.manual_seed(0)
    path, cfg, net = _save(tmp_path)
    # plain data only: the safe loader reads it
    raw = torch.load(path, weights_only=True)
    assert raw["algo"] == "modified-dqn" and raw["agent_config"] == to_dict(cfg)
    policy = load_policy(path, obs_size=7)
    assert isinstance(policy, GreedyPolicy) and policy.config == cfg
    obs = np.random.default_rng(0).random((64, 7), dtype=np.float32)
    with torch.no_grad():
        expected = net(torch.from_numpy(obs)).numpy()
    np.testing.assert_allclose(policy.q_values(obs), expected, rtol=1e-5, atol=1e-6)


def test_priority_checkpoint_has_no_weights(tmp_path):
    cfg = make_config("priority")
    path = tmp_path / "rule.pt"
    save_checkpoint(path, model_payload(cfg, None, 7))
    assert isinstance(load_policy(path), PriorityPolicy)


def test_missing_file(tmp_path):
    with pytest.raises(UserError, match="checkpoint not found"):
        load_policy(tmp_path / "nope.pt")


@pytest.mark.parametrize("content", [b"", b"not a checkpoint at all", b"PK\x03\x04garbage"])
def test_corrupt_file(tmp_path, content):
    path = tmp_path / "bad.pt"
    path.write_bytes(content)
    with pytest.raises(UserError, match="not a readable checkpoint") as info:
        load_policy(path)
    assert "\n" not in str(info.value)


def test_truncated_file(tmp_path):
    path, _, _ = _save(tmp_path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(UserError, match="not a readable checkpoint"):
        load_policy(path)


def test_foreign_torch_file(tmp_path):
    path = tmp_path / "foreign.pt"
    torch.save({"state_dict": QNetwork().state_dict()}, path)
    with pytest.raises(UserError, match="not a memphis-sumo agent checkpoint"):
        load_checkpoint(path)


def test_pickled_objects_are_refused(tmp_path):
    path = tmp_path / "pickled.pt"
    torch.save({"format": "memphis_sumo.agent", "net": QNetwork()}, path)  # a whole module
    with pytest.raises(UserError, match="not a readable checkpoint"):
        load_checkpoint(path)


def test_wrong_architecture(tmp_path):
    path, cfg, _ = _save(tmp_path, net=QNetwork(7, 3, (32, 32)))  # config says (64, 64)
    with pytest.raises(UserError, match="do not fit the architecture 7 -> 64 -> 64 -> 3"):
        load_policy(path)


def test_wrong_observation_size(tmp_path):
    path, _, _ = _save(tmp_path)
    with pytest.raises(UserError, match="trained for 7 sensors.*observes 9"):
        load_policy(path, obs_size=9)


def test_bad_config_inside_checkpoint(tmp_path):
    path, _, net = _save(tmp_path)
    payload = torch.load(path, weights_only=True)
    payload["agent_config"]["gamma"] = "high"
    torch.save(payload, path)
    with pytest.raises(UserError, match="agent_config.gamma: expected a number"):
        load_policy(path)


@pytest.mark.parametrize(
    "key, value, message",
    [
        ("obs_size", -3, "obs_size -3: expected an integer in"),
        ("n_actions", 3.5, "n_actions 3.5: expected an integer in"),
        ("agent_config", [1, 2], "agent_config: expected a table, got list"),
    ],
)
def test_nonsense_entries_are_one_line_errors(tmp_path, key, value, message):
    path, _, _ = _save(tmp_path)
    payload = torch.load(path, weights_only=True)
    payload[key] = value
    torch.save(payload, path)
    with pytest.raises(UserError, match=message):
        load_policy(path)


def test_resume_with_another_sensor_count_is_a_one_line_error(tmp_path, capsys):
    from memphis_sumo.cli import main

    out = tmp_path / "run"
    assert main(["train", "--algo", "dqn", "--episodes", "2", "--eval-episodes", "0",
                 "--max-episode-steps", "20", "--out", str(out), "--no-progress"]) == 0  # fmt: skip
    scenario = tmp_path / "nine.toml"
    scenario.write_text('[network]\n[track]\ncircuit = "campus_loop"\n[env]\nnum_sensors = 9\n')
    code = main(["train", "--algo", "dqn", "--episodes", "4", "--resume", "--out", str(out),
                 "--scenario", str(scenario), "--no-progress"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and "observes 7 values" in err and "these envs 9" in err
    assert err.count("\n") == 1
