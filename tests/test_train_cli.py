"""`train`, `evaluate` and `compare` commands: bad input is one line on stderr and exit 2."""

from __future__ import annotations

import json

import pytest

from memphis_sumo.cli import main


def _run(capsys, argv):
    code = main(argv)
    err = capsys.readouterr().err.strip()
    return code, err


def test_evaluate_missing_model(capsys, tmp_path):
    code, err = _run(capsys, ["evaluate", "--model", str(tmp_path / "none.pt")])
    assert code == 2
    assert err.count("\n") == 0 and "checkpoint not found" in err and "none.pt" in err


def test_evaluate_corrupt_model(capsys, tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"\x00garbage")
    code, err = _run(capsys, ["evaluate", "--model", str(bad)])
    assert code == 2 and err.count("\n") == 0 and "not a readable checkpoint" in err


@pytest.mark.parametrize(
    "argv, message",
    [
        (["train", "--algo", "dqn", "--episodes", "0"], "--episodes: expected an integer >= 1"),
        (
            ["train", "--algo", "dqn", "--max-minutes", "-1"],
            "--max-minutes -1: expected a finite number > 0",
        ),
        (["train", "--algo", "dqn", "--num-envs", "0"], "--num-envs: expected an integer >= 1"),
        (["train", "--algo", "dqn", "--confirm-episodes", "-1"], "--confirm-episodes: expected"),
        (["train", "--algo", "dqn", "--confirm-episodes", "9990"], "at most 10000"),
        (["train", "--algo", "dqn", "--agent", "lr"], "--agent 'lr': expected FIELD=VALUE"),
        (["train", "--algo", "dqn", "--agent", "lr=1"], "--agent: unknown key 'lr'"),
        (["train", "--algo", "dqn", "--agent", "gamma=x"], "gamma: expected a number, got 'x'"),
        (["train", "--algo", "dqn", "--agent", "gamma=2"], "gamma: expected a number in [0, 1]"),
        (["train", "--algo", "dqn", "--agent", "algo=dqn"], "set it with --algo"),
        (["compare", "--algos", "dqn,sarsa"], "--algos: unknown algorithm 'sarsa'"),
        (["compare", "--seeds", "0"], "--seeds: expected an integer >= 1"),
    ],
)
def test_bad_arguments(capsys, argv, message):
    code, err = _run(capsys, argv)
    assert code == 2 and message in err and err.count("\n") == 0


def test_resume_without_a_run(capsys, tmp_path):
    code, err = _run(
        capsys,
        ["train", "--algo", "dqn", "--resume", "--out", str(tmp_path / "r"), "--no-progress"],
    )
    assert code == 2 and "nothing to resume" in err


def test_agent_overrides_apply_to_the_profile_and_are_recorded(tmp_path):
    out = tmp_path / "run"
    argv = ["train", "--algo", "dqn", "--profile", "tuned", "--episodes", "1", "--out", str(out),
            "--max-episode-steps", "20", "--eval-episodes", "1", "--confirm-episodes", "0",
            "--agent", "learning_rate=2e-4", "--agent", "loss=mse", "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    agent = json.loads((out / "config.json").read_text())["agent"]
    assert agent["learning_rate"] == 2e-4 and agent["loss"] == "mse"
    assert agent["buffer_capacity"] == 500_000  # the rest is the tuned profile
