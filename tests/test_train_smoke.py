"""The training loop on CartPole: outputs, seeding (same seed -> same curve), resume."""

from __future__ import annotations

import csv
import json

import gymnasium as gym
import pytest
import torch

from memphis_sumo.agents.algorithms import make_config
from memphis_sumo.agents.checkpoint import load_checkpoint, load_policy, save_checkpoint
from memphis_sumo.agents.train import TrainConfig, train
from memphis_sumo.errors import UserError


def cartpole() -> gym.Env:
    return gym.make("CartPole-v1")


def _config(algo="dqn", episodes=30, seed=0, **agent) -> TrainConfig:
    # learning starts early so a few hundred steps include real updates
    agent = {"learning_starts": 100, "epsilon_decay_steps": 400, **agent}
    return TrainConfig(
        agent=make_config(algo, "paper", **agent),
        seed=seed,
        episodes=episodes,
        eval_every_steps=200,
        eval_episodes=2,
    )


@pytest.mark.parametrize("algo", ["dqn", "double-dqn", "vanilla-nn"])
def test_smoke_run_writes_logs_and_checkpoints(tmp_path, algo):
    result = train(_config(algo), tmp_path / "run", cartpole, progress_bar=False)
    run = tmp_path / "run"
    assert result.episodes == 30 and result.global_step > 300
    rows = list(csv.DictReader((run / "episodes.csv").open()))
    assert len(rows) == 30 and int(rows[-1]["global_step"]) == result.global_step
    assert all(float(r["reward"]) >= 8 for r in rows)  # CartPole: +1 per step, >= 8 steps
    assert any(r["loss"] != "nan" for r in rows)  # updates happened
    record = json.loads((run / "config.json").read_text())
    assert record["agent"]["algo"] == algo and "flags" in record["agent"]
    assert list((run / "tb").iterdir())
    last = load_checkpoint(run / "last.pt")
    assert last["training"]["episode"] == 30 and last["training"]["history"].shape == (30, 11)
    assert load_policy(run / "best.pt").obs_size == 4


def test_same_seed_same_curve_other_seed_other_curve(tmp_path):
    def curve(seed, name):
        result = train(_config(seed=seed), tmp_path / name, cartpole, progress_bar=False)
        return json.dumps([(h["reward"], h["loss"], h["global_step"]) for h in result.history])

    a, b, c = curve(3, "a"), curve(3, "b"), curve(4, "c")
    assert a == b
    assert a != c
    wa = load_checkpoint(tmp_path / "a" / "last.pt")["q_network"]
    wb = load_checkpoint(tmp_path / "b" / "last.pt")["q_network"]
    assert all(torch.equal(wa[k], wb[k]) for k in wa)


def test_resume_continues_counters_history_and_buffer(tmp_path):
    run = tmp_path / "run"
    first = train(_config(episodes=12), run, cartpole, progress_bar=False)
    before = load_checkpoint(run / "last.pt")["training"]
    second = train(_config(episodes=20), run, cartpole, resume=True, progress_bar=False)
    assert second.episodes == 20
    assert json.dumps(second.history[:12]) == json.dumps(first.history)  # NaN-safe
    assert second.history[12]["global_step"] > first.global_step
    rows = list(csv.DictReader((run / "episodes.csv").open()))
    assert [int(r["episode"]) for r in rows] == list(range(1, 21))
    after = load_checkpoint(run / "last.pt")["training"]
    assert after["buffer"]["size"] >= before["buffer"]["size"]
    assert after["elapsed_s"] > before["elapsed_s"]


def test_refuses_to_overwrite_and_to_resume_a_different_config(tmp_path):
    run = tmp_path / "run"
    train(_config(episodes=3), run, cartpole, progress_bar=False)
    with pytest.raises(UserError, match="already holds a run"):
        train(_config(episodes=3), run, cartpole, progress_bar=False)
    with pytest.raises(UserError, match="different agent config: algo='dqn'"):
        train(_config("double-dqn", episodes=5), run, cartpole, resume=True, progress_bar=False)
    with pytest.raises(UserError, match="nothing to resume"):
        train(_config(episodes=3), tmp_path / "empty", cartpole, resume=True, progress_bar=False)


def test_a_resumed_run_settles_its_learning_rate_when_best_pt_lapped_enough(tmp_path):
    """settle_lap_rate survives a resume: last.pt keeps best.pt's lap rate (CartPole never
    laps, so the test writes one into last.pt as a lapping run's would be)."""

    def lr_after(name: str, best_lap_rate: float | None) -> float:
        run = tmp_path / name
        config = _config(episodes=12, settle_lap_rate=0.9, settled_learning_rate=1e-5)
        train(config, run, cartpole, progress_bar=False)
        if best_lap_rate is not None:
            last = load_checkpoint(run / "last.pt")
            last["training"]["best_lap_rate"] = best_lap_rate
            save_checkpoint(run / "last.pt", last)
        config = _config(episodes=20, settle_lap_rate=0.9, settled_learning_rate=1e-5)
        train(config, run, cartpole, resume=True, progress_bar=False)
        training = load_checkpoint(run / "last.pt")["training"]
        return training["optimizer"]["param_groups"][0]["lr"]

    assert lr_after("never-lapped", None) == pytest.approx(1e-3)  # the paper profile's rate
    assert lr_after("lapped", 0.95) == pytest.approx(1e-5)
