"""`train`, `evaluate` and `compare` commands: bad input is one line on stderr and exit 2."""

from __future__ import annotations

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
