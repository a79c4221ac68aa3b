#!/usr/bin/env python
"""The traffic baselines report (docs/results/traffic/): SUMO's own driver, the speed-aware rule
and the paper's priority rule on the lanes scenarios, the same episodes and seeds each.

Writes `results.json` (every summary, per episode) and `README.md` (the table, the command, the
run's time and load average) into `--out`, atomically. No learned policy is in it.

    python scripts/traffic_baselines.py [--episodes 20] [--seed 30000]
        [--out docs/results/traffic] [--scenario FILE ...]
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ("light_traffic_lanes.toml", "rush_hour_lanes.toml")
SEED = 30_000  # `memphis-sumo traffic`'s default seed
LABELS = {"speed-aware": "speed-aware rule", "priority": "priority rule (paper)"}


def _shown(path: Path) -> str:
    """A path relative to the repository when it is inside it."""
    path = Path(path).resolve()
    return path.relative_to(ROOT).as_posix() if path.is_relative_to(ROOT) else str(path)


def report_markdown(results: dict[str, Any], command: str, meta: dict[str, Any]) -> str:
    """The README: what was run, the table per scenario, how it was produced."""
    from memphis_sumo.report.traffic_report import comparison_markdown

    out = [
        "# Baselines in SUMO traffic",
        "",
        "The rule baselines and the anchor on the lanes scenarios of issue 12 (own side of the "
        "road, the ego a SUMO vehicle on the circuit's route, speed control, signals, reward per "
        "metre): SUMO's own driver model on the circuit's route in the same traffic, the "
        "speed-aware rule (keeps its lane, brakes for a vehicle or a red light ahead) and the "
        "paper's priority rule (steering only, at the start speed). Same seeds for all: episode "
        f"k is reset with seed {meta['seed']} + k, which also seeds SUMO's warm-up.",
        "",
        "**No learned policy is in this report yet**: none drives in traffic so far.",
        "",
    ]
    for scenario, entry in results.items():
        rows = [(LABELS[name], s) for name, s in entry["policies"].items()]
        driver = next(iter(entry["policies"].values())).get("sumo_driver")
        out += [f"## `{scenario}`", "", comparison_markdown(rows, driver), ""]
    out += [
        "Collisions per km count episodes ended by a collision (ours: exact rectangles) per km "
        "driven; the SUMO driver's are the steps SUMO's own collision check flagged it. Lap "
        "time and speed ratios are against the SUMO driver's mean; a lap time is shown only "
        "for completed laps. `results.json` holds every summary and episode.",
        "",
        "Episodes start from warmed-up SUMO states cached per seed (`sumo/warm_states.py`): "
        "runs that load them repeat episode for episode; a first run, which simulates and "
        "saves them, can differ by an episode or so.",
        "",
        "Produced by (from the repository root):",
        "",
        "```",
        command,
        "```",
        "",
        f"{meta['episodes']} episodes per policy and scenario, {meta['minutes']:.1f} min wall "
        f"time on {meta['cpus']} CPUs (load average before/after: {meta['load_before']} / "
        f"{meta['load_after']}; the machine was shared).",
        "",
    ]
    return "\n".join(out)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=SEED)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "results" / "traffic")
    parser.add_argument(
        "--scenario",
        type=Path,
        action="append",
        default=None,
        help="scenario file (repeatable; default: the two lanes scenarios)",
    )
    args = parser.parse_args()

    from memphis_sumo.atomic import atomic_write_bytes, atomic_write_json
    from memphis_sumo.experiments.traffic_baselines import run_rule_baselines

    scenarios = args.scenario or [ROOT / "scenarios" / name for name in SCENARIOS]
    load_before = " ".join(f"{x:.2f}" for x in os.getloadavg())
    started = time.perf_counter()
    results: dict[str, Any] = {}
    for path in scenarios:
        print(f"{path.name}: SUMO driver and the rules x {args.episodes} episodes ...")
        summaries, _ = run_rule_baselines(path, args.episodes, args.seed)
        for summary in summaries.values():
            summary["scenario"] = _shown(path)
        name = next(iter(summaries.values()))["scenario_name"]
        results[name] = {"scenario": _shown(path), "policies": summaries}
        print(f"{path.name}: done after {(time.perf_counter() - started) / 60:.1f} min")
    meta = {
        "episodes": args.episodes,
        "seed": args.seed,
        "minutes": (time.perf_counter() - started) / 60.0,
        "cpus": os.cpu_count(),
        "load_before": load_before,
        "load_after": " ".join(f"{x:.2f}" for x in os.getloadavg()),
    }
    argv = [_shown(Path(sys.argv[0])), *sys.argv[1:]]
    command = "python " + shlex.join(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(
        args.out / "results.json", {"meta": meta, "command": command, "scenarios": results}
    )
    text = report_markdown(results, command, meta)
    atomic_write_bytes(args.out / "README.md", text.encode())
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
