"""PNG figures: reward-per-episode curves over seeds, and a trajectory drawn over the track."""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from memphis_sumo.atomic import atomic_write_bytes


def _figure():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path, dpi: int = 120) -> None:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi, bbox_inches="tight")
    atomic_write_bytes(Path(path), buffer.getvalue())


def moving_average(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over up to `window` values (same length as `values`)."""
    values = np.asarray(values, dtype=np.float64)
    if window <= 1 or values.size == 0:
        return values
    csum = np.cumsum(np.insert(values, 0, 0.0))
    idx = np.arange(1, values.size + 1)
    lo = np.maximum(0, idx - window)
    return (csum[idx] - csum[lo]) / (idx - lo)


def reward_curves(
    curves: Mapping[str, Sequence[Sequence[float]]],
    path: Path,
    window: int = 10,
    title: str = "Reward per episode (moving average; band: min-max over seeds)",
) -> None:
    """One line per algorithm: the mean over seeds of the smoothed reward per episode, with the
    spread (min to max over seeds) shaded. Seeds are cut to the shortest run's episode count."""
    plt = _figure()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for algo, runs in curves.items():
        runs = [np.asarray(r, dtype=np.float64) for r in runs if len(r)]
        if not runs:
            continue
        n = min(len(r) for r in runs)
        smooth = np.stack([moving_average(r[:n], window) for r in runs])
        x = np.arange(1, n + 1)
        (line,) = ax.plot(x, smooth.mean(axis=0), label=f"{algo} ({len(runs)} seeds)")
        if len(runs) > 1:
            ax.fill_between(
                x, smooth.min(axis=0), smooth.max(axis=0), alpha=0.2, color=line.get_color()
            )
    ax.set_xlabel("episode")
    ax.set_ylabel("reward per episode")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    _save(fig, path)
    plt.close(fig)


def trajectory_plot(
    mask: np.ndarray,
    extent_m: tuple[float, float, float, float],
    trajectory_m: np.ndarray,
    path: Path,
    title: str,
    centreline_m: np.ndarray | None = None,
    caption: str | None = None,
) -> None:
    """The drivable mask (extent in SUMO metres: x_min, x_max, y_min, y_max), the circuit's
    centreline (dashed) and the car's path (coloured by time, start and end marked)."""
    plt = _figure()
    traj = np.asarray(trajectory_m, dtype=np.float64).reshape(-1, 2)
    fig, ax = plt.subplots(figsize=(7, 7))
    ax.imshow(
        mask, cmap="Greys_r", extent=extent_m, origin="upper", interpolation="nearest", alpha=0.6
    )
    if centreline_m is not None:
        c = np.asarray(centreline_m)
        ax.plot(c[:, 0], c[:, 1], "--", color="tab:blue", lw=0.8, label="circuit centreline")
    if len(traj):
        ax.scatter(traj[:, 0], traj[:, 1], c=np.arange(len(traj)), cmap="plasma", s=2, label="car")
        ax.plot(*traj[0], "o", color="lime", ms=8, label="start")
        ax.plot(*traj[-1], "X", color="red", ms=9, label="end")
        pad = 30.0
        ax.set_xlim(
            min(traj[:, 0].min(), extent_m[0] + pad) - pad,
            max(traj[:, 0].max(), extent_m[1] - pad) + pad,
        )
        ax.set_ylim(
            min(traj[:, 1].min(), extent_m[2] + pad) - pad,
            max(traj[:, 1].max(), extent_m[3] - pad) + pad,
        )
    ax.set_aspect("equal")
    ax.set_xlabel("x [m] (SUMO, east)")
    ax.set_ylabel("y [m] (SUMO, north)")
    ax.set_title(title)
    ax.legend(loc="upper right", fontsize=8)
    if caption:
        fig.text(0.5, 0.01, caption, ha="center", fontsize=8)
    _save(fig, path)
    plt.close(fig)
