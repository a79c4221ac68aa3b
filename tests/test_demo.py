"""`memphis-sumo demo`: a tiny end-to-end run (slow) and its bad input (fast)."""

from __future__ import annotations

import json
import re

import pytest

from memphis_sumo.cli import main


@pytest.mark.slow
def test_tiny_demo_writes_the_report(tmp_path, capsys):
    out = tmp_path / "demo"
    argv = ["demo", "--train-minutes", "0.3", "--eval-episodes", "2", "--traffic-episodes", "1",
            "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    printed = capsys.readouterr().out
    for n in range(1, 7):
        assert f"[{n}/6]" in printed  # it says what each stage is doing
    assert f"report: {out / 'report.md'}" in printed
    report = (out / "report.md").read_text()
    assert "approximate" in report.lower()
    for heading in ("Network and track", "Training", "Evaluation", "In SUMO traffic"):
        assert heading in report
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", report)
    assert {"map.png", "learning_curve.png", "trajectory.png", "traffic.gif"} <= set(images)
    for name in images:
        data = (out / name).read_bytes()
        assert data[:4] in (b"\x89PNG", b"GIF8"), name
    traffic = json.loads((out / "traffic.json").read_text())
    assert traffic["model"]["episodes"] == 1
    assert traffic["model"]["max_vehicles_running"] > 100
    assert (out / "run" / "last.pt").is_file()
    assert not list(tmp_path.glob(".demo.tmp-*"))  # written atomically, no leftovers


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["--train-minutes", "0"], "--train-minutes 0: expected a finite number > 0"),
        (["--eval-episodes", "0"], "--eval-episodes"),
        (["--traffic-scenario", "nope.toml"], "nope.toml: file not found"),
    ],
)
def test_demo_bad_input(tmp_path, capsys, argv, expected):
    assert main(["demo", "--out", str(tmp_path / "d"), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and expected in err
    assert not (tmp_path / "d").exists()
