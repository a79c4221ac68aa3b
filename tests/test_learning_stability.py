"""scripts/learning_stability.py's figures: what counts as a later evaluation at the goal."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "learning_stability.py"


def _script():
    spec = importlib.util.spec_from_file_location("learning_stability", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _stability():
    return _script().stability


def _evals(rates):
    return [
        {"global_step": 5000.0 * (k + 1), "elapsed_s": 2.0 * (k + 1), "lap_completion_rate": r}
        for k, r in enumerate(rates)
    ]


def _write_evaluations(run: Path, rates) -> None:
    """An evaluations.csv as `train` writes it (the columns the script reads)."""
    run.mkdir(parents=True, exist_ok=True)
    rows = ["global_step,elapsed_s,lap_completion_rate"]
    rows += [
        f"{e['global_step']},{e['elapsed_s']},{e['lap_completion_rate']}" for e in _evals(rates)
    ]
    (run / "evaluations.csv").write_text("\n".join(rows) + "\n")


def test_counts_only_the_evaluations_after_the_first_at_the_goal():
    s = _stability()(_evals([0.0, 0.5, 0.9, 1.0, 0.85, 0.95, 0.2]))
    assert s["first_at_goal_step"] == 15000 and s["first_at_goal_s"] == 6.0
    assert (s["later_evaluations"], s["later_at_goal"]) == (4, 2)
    assert s["later_at_goal_fraction"] == 0.5
    assert abs(s["later_mean"] - 0.75) < 1e-12
    assert (s["best"], s["last"]) == (1.0, 0.2)


def test_a_run_that_never_reaches_the_goal_has_no_later_figures():
    s = _stability()(_evals([0.1, 0.85]))
    assert s["first_at_goal_step"] is None
    assert s["later_evaluations"] == 0 and s["later_at_goal_fraction"] is None
    assert s["later_mean"] is None


def test_until_step_drops_the_evaluations_after_it(tmp_path):
    _write_evaluations(tmp_path, [0.9, 1.0, 0.0, 0.0])
    read = _script().read_evaluations
    assert len(read(tmp_path)) == 4
    capped = read(tmp_path, until_step=10000)
    assert [e["global_step"] for e in capped] == [5000.0, 10000.0]
    assert _stability()(capped)["later_at_goal_fraction"] == 1.0


def test_analyse_reads_the_seeds_from_first_seed_on(tmp_path):
    """`--analyse --first-seed 3 --seeds 2` reports seeds 3 and 4 (and needs no seed 0)."""
    for seed, rates in ((3, [0.9, 1.0]), (4, [0.0, 0.95])):
        _write_evaluations(tmp_path / "runs" / f"seed-{seed}", rates)
    out = tmp_path / "out"
    subprocess.run(
        [sys.executable, str(SCRIPT), "--analyse", "--first-seed", "3", "--seeds", "2",
         "--runs", str(tmp_path / "runs"), "--out", str(out)],
        check=True, capture_output=True, env={**os.environ, "MPLBACKEND": "Agg"},
    )  # fmt: skip
    seeds = json.loads((out / "results.json").read_text())["seeds"]
    assert sorted(seeds) == ["3", "4"]
    assert seeds["3"]["first_at_goal_step"] == 5000 and seeds["4"]["first_at_goal_step"] == 10000
