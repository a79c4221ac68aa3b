"""`memphis-sumo demo`: a tiny end-to-end run (slow) and its bad input (fast)."""

from __future__ import annotations

import json
import re

import pytest

from memphis_sumo import paths
from memphis_sumo.cli import main
from memphis_sumo.commands.demo import lanes_counterpart

LANES = paths.SCENARIOS_DIR / "rush_hour_lanes.toml"


@pytest.mark.slow
def test_tiny_demo_writes_the_report(tmp_path, capsys):
    out = tmp_path / "demo"
    argv = ["demo", "--train-minutes", "0.3", "--eval-episodes", "2", "--traffic-episodes", "1",
            "--traffic-train-minutes", "0.3", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    printed = capsys.readouterr().out
    for n in range(1, 8):
        assert f"[{n}/7]" in printed  # it says what each stage is doing
    assert f"report: {out / 'report.md'}" in printed
    report = (out / "report.md").read_text()
    assert "approximate" in report.lower()
    for heading in ("Network and track", "Training", "Evaluation", "In SUMO traffic"):
        assert heading in report
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", report)
    assert {"map.png", "learning_curve.png", "trajectory.png", "traffic.gif",
            "traffic_rule.gif", "traffic_learned.gif"} <= set(images)  # fmt: skip
    for name in images:
        data = (out / name).read_bytes()
        assert data[:4] in (b"\x89PNG", b"GIF8"), name
    traffic = json.loads((out / "traffic.json").read_text())
    assert traffic["model"]["episodes"] == 1
    assert traffic["model"]["max_vehicles_running"] > 100
    # side by side on the same seeds: the rules and SUMO's driver (the anchor) in one table
    assert traffic["speed_aware"]["scenario_name"] == "rush_hour_lanes"
    assert (
        traffic["priority"]["per_episode"][0]["seed"] == traffic["model"]["per_episode"][0]["seed"]
    )
    assert traffic["sumo_driver"]["lap_completion_rate"] == 1.0
    table = [line for line in report.splitlines() if line.startswith("| ")]
    rows = ("trained model", "priority rule", "speed-aware rule", "model trained in traffic",
            "SUMO driver (anchor)")  # fmt: skip
    for row in rows:
        assert any(line.startswith(f"| {row} |") for line in table), row
    learned = traffic["learned_in_traffic"]
    assert learned["scenario_name"] == "rush_hour_lanes" and learned["training"]["steps"] > 0
    assert learned["per_episode"][0]["seed"] == traffic["speed_aware"]["per_episode"][0]["seed"]
    assert learned["sumo_driver"] == traffic["speed_aware"]["sumo_driver"]  # the same anchor
    assert (out / "run" / "last.pt").is_file() and (out / "run_traffic" / "last.pt").is_file()
    assert not list(tmp_path.glob(".demo.tmp-*"))  # written atomically, no leftovers


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["--train-minutes", "0"], "--train-minutes 0: expected a finite number > 0"),
        (["--eval-episodes", "0"], "--eval-episodes"),
        (["--traffic-train-minutes", "-1"], "--traffic-train-minutes -1"),
        (["--traffic-scenario", "nope.toml"], "nope.toml: file not found"),
        (["--traffic-scenario", str(LANES)], "expected the track's actions and observation"),
        (
            ["--rule-scenario", str(paths.SCENARIOS_DIR / "rush_hour.toml")],
            "--rule-scenario: expected SUMO traffic with action_set = 'steer+speed'",
        ),
    ],
)
def test_demo_bad_input(tmp_path, capsys, argv, expected):
    assert main(["demo", "--out", str(tmp_path / "d"), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and expected in err
    assert not (tmp_path / "d").exists()


def test_the_rule_drives_the_lanes_counterpart_of_the_traffic_scenario(tmp_path):
    assert lanes_counterpart(paths.SCENARIOS_DIR / "rush_hour.toml") == LANES
    assert lanes_counterpart(paths.SCENARIOS_DIR / "light_traffic.toml") == (
        paths.SCENARIOS_DIR / "light_traffic_lanes.toml"
    )
    assert lanes_counterpart(tmp_path / "rush_hour.toml") is None  # none beside it
