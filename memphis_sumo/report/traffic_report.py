"""Episodes of a policy in SUMO traffic: run them, summarise them, and show them as tables/video.

Used by `memphis-sumo traffic` and by the demo report. A summary holds `episodes`,
`mean_reward`, `mean_progress`, `lap_completion_rate`, `collisions_road`, `collisions_vehicle`,
`mean_vehicles_nearby`, `max_vehicles_running` and per-episode rows.
"""

from __future__ import annotations

import io
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from memphis_sumo.atomic import atomic_write_bytes
from memphis_sumo.errors import UserError

VIDEO_SUFFIXES = (".gif", ".mp4")


@dataclass
class TrafficEpisode:
    """What one episode in traffic did."""

    seed: int
    reward: float
    steps: int
    lap_completed: bool
    progress: float
    distance_m: float
    collision: str | None  # 'road', 'vehicle' or None
    collision_vehicle: str | None  # SUMO id of the vehicle hit
    collision_oncoming: bool  # the vehicle hit was heading the other way (> 90 deg apart)
    mean_vehicles_nearby: float
    mean_vehicles_running: float
    max_vehicles_running: int
    teleported: int
    sumo_error: str | None


def check_video_path(path: Path | None) -> None:
    """A UserError unless `path` ends in .gif or .mp4 (checked before any episode runs)."""
    if path is not None and Path(path).suffix.lower() not in VIDEO_SUFFIXES:
        raise UserError(f"--video {path}: expected a .gif or .mp4 file name")


def run_traffic_episodes(
    policy: Any,
    env: Any,
    episodes: int,
    seed: int = 0,
    *,
    video: Path | None = None,
    frame_every: int = 3,
    max_frames: int = 400,
    progress_bar: bool = True,
) -> tuple[list[TrafficEpisode], float]:
    """Run `episodes` greedy episodes (episode k reset with `seed + k`); frames of the first
    one go to `video` when given (the env must render rgb_array). Returns the episodes and
    the env steps per second."""
    from tqdm import tqdm

    frames: list[np.ndarray] = []
    results: list[TrafficEpisode] = []
    total_steps = 0
    started = time.perf_counter()
    bar = tqdm(total=episodes, desc="traffic", unit="ep", disable=not progress_bar)
    try:
        for k in range(episodes):
            obs, info = env.reset(seed=seed + k)
            record = video is not None and k == 0
            if record:
                frames.append(env.render())
            reward = 0.0
            nearby: list[int] = []
            running: list[int] = []
            steps = 0
            while True:
                action = int(np.asarray(policy.act(obs[None]))[0])
                obs, r, terminated, truncated, info = env.step(action)
                steps += 1
                reward += float(r)
                nearby.append(int(info.get("vehicles_nearby", 0)))
                running.append(int(info.get("sumo_running", 0)))
                if record and steps % frame_every == 0 and len(frames) < max_frames:
                    frames.append(env.render())
                if terminated or truncated or info.get("lap_completed"):
                    break
            if record:
                frames.append(env.render())
            total_steps += steps
            results.append(
                TrafficEpisode(
                    seed=seed + k,
                    reward=reward,
                    steps=steps,
                    lap_completed=bool(info.get("lap_completed")),
                    progress=float(info.get("progress", 0.0)),
                    distance_m=float(info.get("distance_m", 0.0)),
                    collision=info.get("collision_type"),
                    collision_vehicle=info.get("collision_vehicle"),
                    collision_oncoming=bool(info.get("collision_oncoming")),
                    mean_vehicles_nearby=float(np.mean(nearby)) if nearby else 0.0,
                    mean_vehicles_running=float(np.mean(running)) if running else 0.0,
                    max_vehicles_running=max(running, default=0),
                    teleported=int(info.get("sumo_teleported", 0)),
                    sumo_error=info.get("sumo_error_message"),
                )
            )
            bar.update()
            bar.set_postfix(reward=f"{reward:.0f}", progress=f"{results[-1].progress:.2f}")
    finally:
        bar.close()
    elapsed = time.perf_counter() - started
    if video is not None and frames:
        write_video([f for f in frames if f is not None], Path(video))
    return results, total_steps / max(elapsed, 1e-9)


def summarise_traffic(results: list[TrafficEpisode], **meta: Any) -> dict[str, Any]:
    """The summary JSON: means over episodes, collision counts, traffic figures, per episode."""
    n = len(results)
    rewards = np.array([r.reward for r in results], dtype=np.float64)
    summary: dict[str, Any] = {
        **meta,
        "episodes": n,
        "mean_reward": float(rewards.mean()) if n else math.nan,
        "std_reward": float(rewards.std()) if n else math.nan,
        "mean_progress": float(np.mean([r.progress for r in results])) if n else math.nan,
        "lap_completion_rate": float(np.mean([r.lap_completed for r in results])) if n else 0.0,
        "collisions_road": sum(r.collision == "road" for r in results),
        "collisions_vehicle": sum(r.collision == "vehicle" for r in results),
        "collisions_vehicle_oncoming": sum(r.collision_oncoming for r in results),
        "mean_vehicles_nearby": (
            float(np.mean([r.mean_vehicles_nearby for r in results])) if n else 0.0
        ),
        "mean_vehicles_running": (
            float(np.mean([r.mean_vehicles_running for r in results])) if n else 0.0
        ),
        "max_vehicles_running": max((r.max_vehicles_running for r in results), default=0),
        "sumo_errors": sum(r.sumo_error is not None for r in results),
        "per_episode": [asdict(r) for r in results],
    }
    return summary


def traffic_table(summary: dict[str, Any]) -> str:
    """Per-episode rows and summary lines for the terminal."""
    lines = [
        f"{'ep':>3} {'seed':>6} {'reward':>8} {'steps':>6} {'lap':>4} {'progress':>8} "
        f"{'collision':>9} {'vehicle':>10} {'nearby':>6} {'running':>7}"
    ]
    for k, ep in enumerate(summary["per_episode"]):
        lines.append(
            f"{k:>3} {ep['seed']:>6} {ep['reward']:>8.1f} {ep['steps']:>6} "
            f"{'yes' if ep['lap_completed'] else 'no':>4} {ep['progress']:>8.3f} "
            f"{ep['collision'] or ('sumo-error' if ep['sumo_error'] else '-'):>9} "
            f"{ep['collision_vehicle'] or '-':>10} {ep['mean_vehicles_nearby']:>6.2f} "
            f"{ep['max_vehicles_running']:>7}"
        )
    lines.append(
        f"{summary['episodes']} episodes: mean reward {summary['mean_reward']:.1f}, "
        f"mean progress {summary['mean_progress']:.3f}, "
        f"lap completion {summary['lap_completion_rate']:.0%}, collisions: "
        f"{summary['collisions_road']} road, {summary['collisions_vehicle']} vehicle "
        f"({summary['collisions_vehicle_oncoming']} with oncoming traffic)"
    )
    lines.append(
        f"traffic: {summary['mean_vehicles_nearby']:.2f} vehicles near the ego on average, "
        f"{summary['mean_vehicles_running']:.0f} running on average, "
        f"max {summary['max_vehicles_running']} running; SUMO errors {summary['sumo_errors']}"
        + (
            f"; {summary['env_steps_per_s']:.0f} env steps/s"
            if "env_steps_per_s" in summary
            else ""
        )
    )
    return "\n".join(lines)


def traffic_markdown(summary: dict[str, Any]) -> str:
    """The summary as a markdown table (for the demo report)."""
    rows = [
        ("episodes", f"{summary['episodes']}"),
        ("mean reward", f"{summary['mean_reward']:.1f}"),
        ("mean progress (fraction of a lap)", f"{summary['mean_progress']:.3f}"),
        ("lap completion rate", f"{summary['lap_completion_rate']:.0%}"),
        ("collisions with the road edge", f"{summary['collisions_road']}"),
        ("collisions with SUMO vehicles", f"{summary['collisions_vehicle']}"),
        ("... of which with oncoming traffic", f"{summary['collisions_vehicle_oncoming']}"),
        ("mean vehicles near the ego", f"{summary['mean_vehicles_nearby']:.2f}"),
        ("mean / max SUMO vehicles running", (
            f"{summary['mean_vehicles_running']:.0f} / {summary['max_vehicles_running']}"
        )),
    ]  # fmt: skip
    return "\n".join(["| measure | value |", "|---|---|", *(f"| {a} | {b} |" for a, b in rows)])


def write_video(frames: list[np.ndarray], path: Path, fps: int = 15) -> None:
    """Frames (H, W, 3) uint8 as a GIF or an MP4 (by suffix), written atomically."""
    import imageio.v3 as iio

    path = Path(path)
    suffix = path.suffix.lower()
    stack = np.stack([np.asarray(f, dtype=np.uint8) for f in frames])
    if suffix == ".gif":
        buffer = io.BytesIO()
        iio.imwrite(buffer, stack, extension=".gif", duration=1000 / fps, loop=0)
        atomic_write_bytes(path, buffer.getvalue())
        return
    if suffix == ".mp4":
        h, w = stack.shape[1] // 2 * 2, stack.shape[2] // 2 * 2  # yuv420p needs even sizes
        tmp = path.with_name(f".{path.stem}.tmp.mp4")
        path.parent.mkdir(parents=True, exist_ok=True)
        import imageio.v2 as iio2  # the ffmpeg writer of imageio-ffmpeg

        try:
            with iio2.get_writer(tmp, fps=fps, codec="libx264", macro_block_size=2) as writer:
                for frame in stack[:, :h, :w]:
                    writer.append_data(frame)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        tmp.replace(path)
        return
    raise UserError(f"{path}: expected a .gif or .mp4 file name")
