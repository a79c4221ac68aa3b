"""The generalisation report: a table per held-out circuit, maps with the driven path, curves.

`write_report(directory, config, results)` writes report.md, results.json, one map per
(circuit, algorithm) and learning_curves.png; `results` comes from
`memphis_sumo.experiments.generalise.run_generalise`.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from memphis_sumo.atomic import strict_json


def mean_spread(values: list[float]) -> tuple[float, float]:
    """Mean and standard deviation over seeds, ignoring NaN (no distance, no crash rate)."""
    arr = np.asarray(values, dtype=np.float64)
    if not np.isfinite(arr).any():
        return math.nan, math.nan
    return float(np.nanmean(arr)), float(np.nanstd(arr))


def _f(value: float, digits: int = 2) -> str:
    return "–" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def circuit_tables(rows: list[dict[str, Any]]) -> str:
    """Markdown: per circuit, a row per algorithm and seed and a mean ± spread row."""
    out = []
    for circuit in dict.fromkeys(r["circuit"] for r in rows):
        out += [
            f"### {circuit}",
            "",
            "| algorithm | seed | lap completion | mean progress | crashes/km |",
            "|---|---|---|---|---|",
        ]
        mine = [r for r in rows if r["circuit"] == circuit]
        for algo in dict.fromkeys(r["algo"] for r in mine):
            runs = [r for r in mine if r["algo"] == algo]
            for r in runs:
                out.append(
                    f"| {algo} | {r['seed']} | {_f(r['lap_completion_rate'])} | "
                    f"{_f(r['mean_progress'])} | {_f(r['crashes_per_km'])} |"
                )
            if len(runs) == 1:  # one run (the scripted driver): no spread to show
                continue
            cells = [
                mean_spread([r[k] for r in runs])
                for k in ("lap_completion_rate", "mean_progress", "crashes_per_km")
            ]
            out.append(
                f"| **{algo}** | mean ± sd ({len(runs)}) | "
                + " | ".join(f"{_f(m)} ± {_f(s)}" for m, s in cells)
                + " |"
            )
        out.append("")
    return "\n".join(out)


def learning_curves(curves: dict[str, list[list[tuple[float, float]]]], path: Path) -> None:
    """Training reward per episode against wall time, one line per algorithm and seed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from memphis_sumo.report.plots import moving_average

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for algo, runs in curves.items():
        for i, run in enumerate(runs):
            if not run:
                continue
            t, r = np.asarray(run, dtype=np.float64).T
            ax.plot(t / 60.0, moving_average(r, 20), label=f"{algo} seed {i}", lw=1)
    ax.set_xlabel("training wall time [min]")
    ax.set_ylabel("reward per episode (moving average of 20)")
    ax.set_title("Learning curves on the training track set")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _agent_lines(table: dict[str, Any], demonstrations: dict[str, Any]) -> list[str]:
    """What the training set's [agent] table changes for ours, and what ours learns from
    beside its own experience (PPO ignores both)."""
    lines = []
    if table:
        fields = ", ".join(f"`{key} = {value!r}`" for key, value in table.items())
        lines.append(f"modified-dqn also takes the training set's [agent] table: {fields}.")
    steps = demonstrations.get("demo_steps", 0)
    if steps:
        own = (
            ", joined by its own lapped training episodes (self-imitation)"
            if demonstrations.get("self_imitation")
            else ""
        )
        lines.append(
            f"It learns from {steps} steps of the scripted driver on the training tracks "
            f"(DQfD's large-margin loss){own}; PPO learns from its own experience only."
        )
    return [" ".join(lines), ""] if lines else []


def write_report(directory: Path, config: Any, results: dict[str, Any]) -> None:
    """Write report.md, results.json, maps and learning_curves.png into `directory`."""
    from memphis_sumo.report.plots import trajectory_plot

    directory = Path(directory)
    maps = []
    for (circuit, algo), item in results["maps"].items():
        ep, track = item["episode"], item["track"]
        t = track.transform
        outcome = (
            "lap"
            if ep.lap_completed
            else f"{ep.progress:.0%}, " + ("crash" if ep.crashed else "time limit")
        )
        name = f"map-{circuit}-{algo}.png"
        trajectory_plot(
            track.mask,
            (t.x_min_m, t.x_max_m, t.y_min_m, t.y_max_m),
            np.asarray(ep.trajectory_m),
            directory / name,
            title=f"{circuit}: {algo}, one greedy episode ({outcome})",
            centreline_m=None if track.circuit is None else track.circuit.centreline_m,
        )
        maps.append(name)
    learning_curves(results["curves"], directory / "learning_curves.png")
    seeds = ", ".join(str(s) for s in config.seeds)
    lines = [
        "# Generalisation: trained on a track set, evaluated on held-out circuits",
        "",
        f"Training set `{config.train_scenario}`, {len(config.seeds)} seed(s) ({seeds}), "
        f"{config.max_minutes:g} min of training each, algorithms side by side (one core each); "
        f"{config.episodes} greedy random-spawn episodes per held-out circuit (seeds "
        "20000+k, never seen in training or model selection).",
        "",
        "PPO is Stable-Baselines3's PPO with its default hyperparameters on 8 copies of the "
        "same track-set env; it is evaluated in-process by the same episode runner "
        "(`agents.evaluate.evaluate_policy`) on the same spawn seeds as `evaluate`. The "
        "scripted driver (`envs/planner.py`: pure pursuit with a look-ahead in the env's own "
        "kernel; the env's own controls, same spawns) is the feasibility reference: a circuit "
        "it cannot lap proves nothing.",
        "",
        *_agent_lines(results.get("agent", {}), results.get("demonstrations", {})),
        "## Training",
        "",
        "| algorithm | seed | env steps | training episodes | laps in training |",
        "|---|---|---|---|---|",
        *[
            f"| {t['algo']} | {t['seed']} | {t['env_steps']} | {t['episodes']} | "
            f"{t['training_laps']} |"
            for t in results.get("training", [])
        ],
        "",
        "## Held-out circuits",
        "",
        circuit_tables(results["rows"]),
        "## Maps (first seed, one greedy episode per circuit)",
        "",
        *[f"![{m}]({m})" for m in maps],
        "",
        "## Learning curves",
        "",
        "![learning curves](learning_curves.png)",
        "",
        "## Commands",
        "",
        *(
            [
                "The training commands ran earlier; this report evaluated their models again "
                "(`generalise --evaluate-only`).",
                "",
            ]
            if config.evaluate_only
            else []
        ),
        "```",
        *results["commands"],
        "```",
        "",
    ]
    (directory / "report.md").write_text("\n".join(lines))
    data = {
        "train_scenario": str(config.train_scenario),
        "holdout": [str(p) for p in config.holdout],
        "seeds": list(config.seeds),
        "max_minutes": config.max_minutes,
        "episodes": config.episodes,
        "rows": results["rows"],
        "training": results.get("training", []),
        "agent": results.get("agent", {}),
        "demonstrations": results.get("demonstrations", {}),
        "commands": results["commands"],
    }
    (directory / "results.json").write_text(strict_json(data))
