"""`compare` end to end on a tiny budget: runs, evaluation, and every report file."""

from __future__ import annotations

import json

from memphis_sumo.experiments.compare import CompareConfig, run_compare
from memphis_sumo.report.table import PAPER_RESULTS, comparison_table


def test_tiny_compare_writes_the_whole_report(tmp_path):
    config = CompareConfig(
        seeds=1,
        algos=("dqn", "vanilla-nn"),
        minutes_per_run=0.05,
        max_episode_steps=100,
        eval_episodes=1,
    )
    messages: list[str] = []
    report = run_compare(config, tmp_path, progress_bar=False, print_status=messages.append)
    names = {p.name for p in report.iterdir()}
    assert {"report.md", "results.json", "reward_curves.png", "trajectory.png", "lap.gif"} <= names
    for png in ("reward_curves.png", "trajectory.png"):
        assert (report / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (report / "lap.gif").read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    results = json.loads((report / "results.json").read_text())
    assert [r["algo"] for r in results["rows"]] == ["dqn", "vanilla-nn", "priority"]
    md = (report / "report.md").read_text()
    assert "paper: avg reward" in md and "| dqn | 1 |" in md and "| priority | 0 |" in md
    assert any("best agent" in m for m in messages)
    # a second call reuses the finished runs instead of training again
    messages.clear()
    run_compare(config, tmp_path, progress_bar=False, print_status=messages.append)
    assert any("finished earlier" in m for m in messages)


def test_comparison_table_shows_the_papers_numbers_labelled():
    row = {
        "algo": "modified-dqn",
        "seeds": 3,
        "mean_train_reward": 1234.5,
        "eval_mean_reward": 9000.0,
        "eval_std_reward": 10.0,
        "lap_completion_rate": 0.95,
        "mean_progress": 0.99,
        "train_minutes": 10.0,
    }
    table = comparison_table([row])
    assert "paper: avg reward" in table and "paper: training time" in table
    assert f"| {PAPER_RESULTS['modified-dqn'][0]:.0f} | 4 h |" in table
    assert "| 95% |" in table and "1234.5" in table


def test_compare_runs_take_the_scenario_files_agent_table(tmp_path):
    """compare trains each run as `train --scenario` would: the file's [agent] table applies."""
    from memphis_sumo import paths
    from memphis_sumo.experiments.compare import compare_specs

    scenario = tmp_path / "campus.toml"
    text = (paths.SCENARIOS_DIR / "campus_loop.toml").read_text()
    scenario.write_text(text + "\n[agent]\ndemo_steps = 100\nlearning_rate = 2e-4\n")
    config = CompareConfig(seeds=1, algos=("dqn", "vanilla-nn"), scenario=str(scenario))
    dqn, vanilla = (spec.train.agent for spec in compare_specs(config, tmp_path / "out"))
    assert dqn.demo_steps == 100 and dqn.learning_rate == 2e-4 and dqn.algo == "dqn"
    assert vanilla.algo == "vanilla-nn" and vanilla.learning_rate == 2e-4  # no replay: no demos
