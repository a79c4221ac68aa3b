"""`memphis-sumo generalise`: bad input is one line and exit 2 before anything trains; the
report's tables; a tiny end-to-end run (slow)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from memphis_sumo.report.generalise_report import circuit_tables, mean_spread

REPO = Path(__file__).resolve().parent.parent
GRID = 'generate = {type = "grid", seed = 5, grid_number = 4, lanes = 2}'


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run(
        [sys.executable, "-m", "memphis_sumo.cli", "generalise", *args],
        cwd=cwd, env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip


def _write(path: Path, network: str, track: str) -> Path:
    path.write_text(f'[network]\n{network}\n[track]\n{track}\n[env]\nsteering = "rate"\n')
    return path


@pytest.fixture()
def files(tmp_path):
    good = _write(tmp_path / "good.toml", GRID, 'circuit = "random"\nlength_m = [400, 2000]')
    # 300 scripted steps, not the tuned profile's 50k (~20 s)
    (tmp_path / "set.toml").write_text('tracks = ["good.toml"]\n[agent]\ndemo_steps = 300\n')
    return tmp_path, good


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("missing_holdout", "missing.toml: scenario file not found"),
        ("missing_track", "tracks: scenario file"),
        ("unreachable", "via point"),
        ("no_loop", "found 0 of 1 distinct loops of 90000-99000 m"),
        ("set_as_holdout", "a held-out file is one circuit, not a track set"),
        ("other_controls", "[env] steering = 'paper', but the training set"),
        ("bad_agent", "agent_set.toml: [agent]: unknown key 'demo_stepz'"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(files, case, message):
    tmp, good = files
    train, holdout = tmp / "set.toml", good
    if case == "missing_holdout":
        holdout = tmp / "missing.toml"
    elif case == "missing_track":
        train = tmp / "bad_set.toml"
        train.write_text('tracks = ["good.toml", "nowhere.toml"]\n')
    elif case == "unreachable":
        holdout = _write(tmp / "u.toml", GRID, 'circuit = "far"\nvia_xy = [[0, 0], [90000, 90000]]')
    elif case == "no_loop":
        holdout = _write(tmp / "n.toml", GRID, 'circuit = "random"\nlength_m = [90000, 99000]')
    elif case == "bad_agent":
        train = tmp / "agent_set.toml"
        train.write_text('tracks = ["good.toml"]\n\n[agent]\ndemo_stepz = 10\n')
    elif case == "other_controls":
        holdout = tmp / "paper.toml"
        holdout.write_text(good.read_text().replace('"rate"', '"paper"'))
    else:
        holdout = tmp / "set.toml"
    out = tmp / "report"
    proc = _cli("--train", str(train), "--holdout", str(holdout), "--no-ppo", "--out", str(out),
                "--max-minutes", "0.1", cwd=tmp)  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert message in lines[0]
    assert not out.exists() and not (tmp / "report-runs").exists()  # nothing trained or written


def test_bad_options(files):
    tmp, good = files
    for args, message in (
        (["--seeds", "0"], "--seeds: expected 1..100"),
        (["--max-minutes", "nan"], "--max-minutes: expected > 0"),
        (["--episodes", "0"], "--episodes: expected 1..10000"),
    ):
        proc = _cli("--train", str(tmp / "set.toml"), "--holdout", str(good), *args, cwd=tmp)
        assert proc.returncode == 2 and message in proc.stderr, proc.stderr


def test_evaluate_only_without_trained_runs_names_the_missing_model(files):
    tmp, good = files
    out = tmp / "report"
    proc = _cli("--train", str(tmp / "set.toml"), "--holdout", str(good), "--no-ppo",
                "--evaluate-only", "--out", str(out), cwd=tmp)  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    [line] = proc.stderr.strip().splitlines()
    assert "--evaluate-only:" in line and "modified-dqn-seed0/best.pt not found" in line
    assert not out.exists()


def test_tables_give_each_seed_and_the_mean_and_spread():
    rows = [
        {"circuit": "c", "algo": "a", "seed": s, "lap_completion_rate": v, "mean_progress": v,
         "crashes_per_km": float("nan") if s == 1 else 2.0, "episodes": 20}
        for s, v in ((0, 1.0), (1, 0.5))
    ]  # fmt: skip
    table = circuit_tables(rows)
    assert "### c" in table and "| a | 0 | 1.00 |" in table and "| a | 1 | 0.50 |" in table
    assert "0.75 ± 0.25" in table and "2.00 ± 0.00" in table  # NaN crash rate left out
    assert all(x != x for x in mean_spread([float("nan")]))
    one = circuit_tables([{**rows[0], "algo": "scripted driver", "seed": "-"}])
    assert "| scripted driver | - | 1.00 |" in one and "mean ± sd" not in one  # no spread of one


@pytest.mark.slow
def test_a_tiny_run_writes_the_report(files):
    pytest.importorskip("stable_baselines3")
    tmp, good = files
    out = tmp / "report"
    proc = _cli("--train", str(tmp / "set.toml"), "--holdout", str(good), "--seeds", "1",
                "--max-minutes", "0.15", "--episodes", "2", "--out", str(out), cwd=tmp)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    results = json.loads((out / "results.json").read_text())
    assert {(r["algo"], r["episodes"]) for r in results["rows"]} == {
        ("modified-dqn", 2),
        ("ppo", 2),
        ("scripted driver", 2),
    }
    scripted = next(r for r in results["rows"] if r["algo"].startswith("scripted"))
    assert scripted["lap_completion_rate"] == 1.0  # the held-out grid is feasible
    assert (out / "map-good-modified-dqn.png").is_file() and (out / "map-good-ppo.png").is_file()
    assert (out / "learning_curves.png").is_file()
    report = (out / "report.md").read_text()
    assert "### good" in report and "train --algo modified-dqn --profile tuned" in report
    assert "[agent] table: `demo_steps = 300`" in report
    assert "300 steps of the scripted driver" in report and "self-imitation" in report

    # the same models on one more held-out circuit: nothing trains again
    trained = (tmp / "report-runs" / "modified-dqn-seed0" / "best.pt").stat().st_mtime_ns
    other = _write(
        tmp / "other.toml", GRID, 'circuit = "random"\nrandom_seed = 2\nlength_m = [400, 2000]'
    )
    proc = _cli("--train", str(tmp / "set.toml"), "--holdout", str(good), str(other),
                "--seeds", "1", "--episodes", "2", "--out", str(out), "--evaluate-only",
                cwd=tmp)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (tmp / "report-runs" / "modified-dqn-seed0" / "best.pt").stat().st_mtime_ns == trained
    rows = json.loads((out / "results.json").read_text())["rows"]
    assert {r["circuit"] for r in rows} == {"good", "other"}
    assert "--evaluate-only" in (out / "report.md").read_text()


def test_report_commands_name_python_not_this_interpreters_path():
    from memphis_sumo.experiments.generalise import _shown

    assert _shown([sys.executable, "-m", "memphis_sumo.cli", "train"]) == (
        "python -m memphis_sumo.cli train"
    )
    assert _shown(["memphis-sumo", "evaluate", "--model", "a b.pt"]) == (
        "memphis-sumo evaluate --model 'a b.pt'"
    )


def test_the_report_says_what_the_training_sets_agent_table_and_the_profile_give_ours():
    from memphis_sumo.report.generalise_report import _agent_lines

    assert _agent_lines({}, {"demo_steps": 0}) == []
    text = " ".join(_agent_lines({"learning_rate": 1e-4}, {"demo_steps": 50000}))
    assert "[agent] table: `learning_rate = 0.0001`" in text
    assert "50000 steps of the scripted driver" in text and "self-imitation" not in text
    assert "PPO learns from its own experience only" in text
    text = " ".join(_agent_lines({}, {"demo_steps": 400, "self_imitation": True}))
    assert "[agent]" not in text and "400 steps" in text and "self-imitation" in text
