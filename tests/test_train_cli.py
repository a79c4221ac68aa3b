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
            "--agent", "learning_rate=2e-4", "--agent", "loss=mse", "--agent", "demo_steps=100",
            "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    agent = json.loads((out / "config.json").read_text())["agent"]
    assert agent["learning_rate"] == 2e-4 and agent["loss"] == "mse"
    assert agent["buffer_capacity"] == 500_000  # the rest is the tuned profile (a track env's)
    assert agent["self_imitation"] and agent["value_init"] == "survival"


def _scenario_with_agent(tmp_path, table: str):
    """The campus loop scenario with an [agent] table appended."""
    from memphis_sumo import paths

    path = tmp_path / "campus_agent.toml"
    path.write_text((paths.SCENARIOS_DIR / "campus_loop.toml").read_text() + "\n[agent]\n" + table)
    return path


def test_a_scenario_agent_table_applies_over_the_profile_and_under_agent_flags(tmp_path):
    scenario = _scenario_with_agent(tmp_path, "learning_rate = 3e-4\nbatch_size = 64\n")
    out = tmp_path / "run"
    argv = ["train", "--algo", "dqn", "--profile", "tuned", "--episodes", "1", "--out", str(out),
            "--scenario", str(scenario), "--max-episode-steps", "20", "--eval-episodes", "1",
            "--confirm-episodes", "0", "--agent", "batch_size=32", "--agent", "demo_steps=100",
            "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    agent = json.loads((out / "config.json").read_text())["agent"]
    assert agent["learning_rate"] == 3e-4  # the file's
    assert agent["batch_size"] == 32  # --agent wins over the file
    assert agent["loss"] == "huber"  # the rest is the tuned profile


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ("lerning_rate = 1e-4\n", r"campus_agent\.toml: \[agent\]: unknown key 'lerning_rate'"),
        ('demo_steps = "many"\n', r"campus_agent\.toml: \[agent\]\.demo_steps: expected an integer"),
        ('algo = "dqn"\n', r"\[agent\]: algo is chosen by train --algo"),
    ],
)  # fmt: skip
def test_a_bad_scenario_agent_table_is_one_line_naming_the_file(capsys, tmp_path, table, message):
    import re

    scenario = _scenario_with_agent(tmp_path, table)
    code, err = _run(capsys, ["train", "--algo", "dqn", "--scenario", str(scenario),
                              "--out", str(tmp_path / "r"), "--no-progress"])  # fmt: skip
    assert code == 2 and re.search(message, err) and "\n" not in err
