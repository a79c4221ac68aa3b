"""Text tables: one evaluation's episodes, and the paper-style comparison of the DQN family."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

# The paper's reported figures ("Enhanced Deep Q-Learning for 2D Self-Driving Cars"), on its own
# hand-drawn track and a GPU: average reward per episode and training time. Labelled as the
# paper's wherever shown; they are not comparable in scale with our rewards (our laps are long).
PAPER_RESULTS: dict[str, tuple[float, str]] = {
    "dqn": (25.0, "10 h"),
    "vanilla-nn": (23.0, "6 h"),
    "modified-dqn": (40.0, "4 h"),
}


def evaluation_table(summary: dict[str, Any]) -> str:
    """Per-episode rows and a summary line for `memphis-sumo evaluate`."""
    lines = [
        f"{'ep':>3} {'seed':>6} {'reward':>9} {'steps':>6} {'lap':>4} {'crash':>5} "
        f"{'progress':>8} {'dist_m':>8}"
    ]
    for k, ep in enumerate(summary["per_episode"]):
        lines.append(
            f"{k:>3} {ep['seed']:>6} {ep['reward']:>9.1f} {ep['steps']:>6} "
            f"{'yes' if ep['lap_completed'] else 'no':>4} {'yes' if ep['crashed'] else 'no':>5} "
            f"{ep['progress']:>8.3f} {ep['distance_m']:>8.1f}"
        )
    lines.append(
        f"{summary['episodes']} episodes: mean reward {summary['mean_reward']:.1f} "
        f"(std {summary['std_reward']:.1f}), lap completion {summary['lap_completion_rate']:.0%}, "
        f"mean progress {summary['mean_progress']:.3f}, crashes/km {_fmt(summary['crashes_per_km'], 3)}"
    )
    return "\n".join(lines)


def _fmt(value: float | None, digits: int = 1) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    return f"{value:.{digits}f}"


def comparison_table(rows: Sequence[dict[str, Any]]) -> str:
    """Markdown table in the paper's form (average reward, training time) plus lap completion.

    Each row: `algo`, `seeds`, `mean_train_reward`, `eval_mean_reward`, `eval_std_reward`,
    `lap_completion_rate`, `mean_progress`, `train_minutes`; the paper's numbers sit alongside.
    """
    header = (
        "| algorithm | seeds | avg reward / episode (training) | greedy eval reward (mean ± std) "
        "| lap completion | mean progress | training time | paper: avg reward | paper: training time |\n"
        "|---|---|---|---|---|---|---|---|---|"
    )
    lines = [header]
    for row in rows:
        paper_reward, paper_time = PAPER_RESULTS.get(row["algo"], (None, "—"))
        train_time = (
            "— (no training)" if row["train_minutes"] is None else f"{row['train_minutes']:.1f} min"
        )
        lines.append(
            f"| {row['algo']} | {row['seeds']} | {_fmt(row['mean_train_reward'])} | "
            f"{_fmt(row['eval_mean_reward'])} ± {_fmt(row['eval_std_reward'])} | "
            f"{row['lap_completion_rate']:.0%} | {_fmt(row['mean_progress'], 3)} | {train_time} | "
            f"{_fmt(paper_reward, 0) if paper_reward is not None else '—'} | {paper_time} |"
        )
    return "\n".join(lines)
