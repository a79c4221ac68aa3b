"""A training run's history: one episode table, mirrored to episodes.csv and TensorBoard, and
its periodic evaluations in evaluations.csv.

The table (float64, one row per finished episode, columns CSV_FIELDS) is what last.pt stores,
so a resume rewrites episodes.csv from it and never duplicates rows.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np
import torch

CSV_FIELDS = (
    "episode",
    "global_step",
    "reward",
    "length",
    "epsilon",
    "lap_completed",
    "progress",
    "distance_m",
    "crashed",
    "loss",
    "elapsed_s",
)
INT_FIELDS = frozenset({"episode", "global_step", "length", "lap_completed", "crashed"})
# evaluations.csv: one row per periodic greedy evaluation (for learning curves and stability)
EVAL_FIELDS = (
    "global_step", "episode", "elapsed_s", "lap_completion_rate", "mean_progress", "mean_reward",
)  # fmt: skip
EVAL_SUMMARY_FIELDS = EVAL_FIELDS[3:]
EPISODE_SCALARS = ("reward", "length", "progress", "lap_completed", "epsilon")


def rows_from_table(table: torch.Tensor | np.ndarray) -> list[dict[str, Any]]:
    """Episode rows (dicts keyed by CSV_FIELDS) from a saved `(episodes, fields)` table."""
    rows = []
    for values in np.asarray(table).tolist():
        row = dict(zip(CSV_FIELDS, values, strict=True))
        for key in INT_FIELDS:
            row[key] = int(row[key])
        rows.append(row)
    return rows


class EpisodeLog:
    """Append-only episode history of one run directory (CSV + TensorBoard + the table)."""

    def __init__(self, out_dir: Path, saved_table: torch.Tensor | None, resume_step: int | None):
        rows = [] if saved_table is None else rows_from_table(saved_table)
        self._table = np.zeros((max(256, 2 * len(rows)), len(CSV_FIELDS)))
        self.count = 0
        self.laps = 0
        self._csv_file = (Path(out_dir) / "episodes.csv").open("w", newline="")
        self._csv = csv.DictWriter(self._csv_file, fieldnames=CSV_FIELDS)
        self._csv.writeheader()
        for row in rows:
            self._append(row)
        self._csv_file.flush()
        self._eval_file = _open_evaluations(Path(out_dir) / "evaluations.csv", resume_step)
        self._eval_csv = csv.DictWriter(self._eval_file, fieldnames=EVAL_FIELDS)
        from torch.utils.tensorboard import SummaryWriter

        self._tb = SummaryWriter(str(Path(out_dir) / "tb"), purge_step=resume_step)

    def _append(self, row: dict[str, Any]) -> None:
        if self.count == len(self._table):
            self._table = np.concatenate([self._table, np.zeros_like(self._table)])
        self._table[self.count] = [row[k] for k in CSV_FIELDS]
        self.count += 1
        self.laps += int(row["lap_completed"])
        self._csv.writerow(row)

    def record(self, row: dict[str, Any]) -> None:
        """One finished episode: a table row, a CSV row and its TensorBoard scalars."""
        self._append(row)
        step = row["global_step"]
        for key in EPISODE_SCALARS:
            self._tb.add_scalar(f"episode/{key}", row[key], step)
        if not math.isnan(row["loss"]):
            self._tb.add_scalar("train/loss", row["loss"], step)

    def evaluation(
        self, global_step: int, episode: int, elapsed_s: float, summary: dict[str, Any]
    ) -> None:
        """One periodic evaluation (started `elapsed_s` into the run): a row of
        evaluations.csv and its TensorBoard scalars."""
        row = {"global_step": global_step, "episode": episode, "elapsed_s": round(elapsed_s, 3)}
        row.update({k: summary[k] for k in EVAL_SUMMARY_FIELDS})
        self._eval_csv.writerow(row)
        self._eval_file.flush()
        for key in EVAL_SUMMARY_FIELDS:
            self._tb.add_scalar(f"eval/{key}", summary[key], global_step)

    def scalar(self, tag: str, value: float, step: int) -> None:
        self._tb.add_scalar(tag, value, step)

    def last(self) -> dict[str, Any]:
        return rows_from_table(self._table[self.count - 1 : self.count])[0]

    def table(self) -> torch.Tensor:
        """A copy of the history table, for the checkpoint."""
        return torch.from_numpy(self._table[: self.count].copy())

    def rows(self) -> list[dict[str, Any]]:
        return rows_from_table(self._table[: self.count])

    def flush(self) -> None:
        self._csv_file.flush()

    def close(self) -> None:
        self._csv_file.close()
        self._eval_file.close()
        self._tb.close()


def _open_evaluations(path: Path, resume_step: int | None):
    """evaluations.csv for appending: a fresh run starts it; a resumed one keeps the rows up to
    the step it resumes from (later ones were not saved in last.pt and are run again)."""
    kept: list[dict[str, str]] = []
    if resume_step is not None and path.is_file():
        with path.open(newline="") as fh:
            try:
                kept = [r for r in csv.DictReader(fh) if int(r["global_step"]) <= resume_step]
            except (KeyError, TypeError, ValueError):  # not ours any more: start it again
                kept = []
    fh = path.open("w", newline="")
    writer = csv.DictWriter(fh, fieldnames=EVAL_FIELDS)
    writer.writeheader()
    writer.writerows(kept)
    fh.flush()
    return fh
