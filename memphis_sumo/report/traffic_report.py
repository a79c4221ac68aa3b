"""Tables of a traffic summary (from `experiments.traffic_runs.summarise_traffic`): for the
terminal and for the demo's markdown report."""

from __future__ import annotations

from typing import Any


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
    lines.append(driving_line(summary))
    return "\n".join(lines)


def _num(value: Any, fmt: str) -> str:
    return "-" if value is None else format(value, fmt)


def driving_line(summary: dict[str, Any]) -> str:
    """How it drove: collisions per km, red-light violations, speed, lap time against the
    SUMO driver's, minimum time to collision."""
    line = (
        f"driving: {summary['distance_km']:.2f} km, "
        f"{_num(summary['collisions_vehicle_per_km'], '.2f')} vehicle and "
        f"{_num(summary['collisions_road_per_km'], '.2f')} road collisions per km, "
        f"{summary['red_light_violations']} red-light violations, mean speed "
        f"{summary['mean_speed_mps']:.1f} m/s, lap time {_num(summary['mean_lap_time_s'], '.1f')} s"
        f", min time-to-collision {_num(summary['min_ttc_s'], '.1f')} s"
    )
    driver = summary.get("sumo_driver")
    if driver:
        line += (
            f"\nSUMO driver on the same route and traffic: {driver['laps']} laps, lap time "
            f"{_num(driver['mean_lap_time_s'], '.1f')} s, mean speed "
            f"{driver['mean_speed_mps']:.1f} m/s, {driver['collisions']} collisions; "
            f"lap time ratio {_num(summary.get('lap_time_vs_sumo_driver'), '.2f')}"
        )
    return line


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


def _ratio(value: float | None, anchor: float | None) -> str:
    return "-" if not value or not anchor else f"{value / anchor:.2f}"


def comparison_markdown(
    rows: list[tuple[str, dict[str, Any]]], driver: dict[str, Any] | None
) -> str:
    """Policies side by side with SUMO's driver (a summary's `sumo_driver`) as the last row:
    laps, collisions per km, red-light violations, mean speed, lap time, and speed and lap
    time against the driver's. `rows` are (label, summary)."""
    anchor_lap = driver["mean_lap_time_s"] if driver else None
    anchor_speed = driver["mean_speed_mps"] if driver else None
    lines = [
        "| policy | scenario | episodes | laps | vehicle collisions / km | road collisions / km "
        "| red-light violations | mean speed (m/s) | speed vs SUMO driver | lap time (s) "
        "| lap time vs SUMO driver | min TTC (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label, s in rows:
        lines.append(
            f"| {label} | {s.get('scenario_name', '-')} | {s['episodes']} | "
            f"{s['lap_completion_rate']:.0%} | {_num(s['collisions_vehicle_per_km'], '.2f')} | "
            f"{_num(s['collisions_road_per_km'], '.2f')} | {s['red_light_violations']} | "
            f"{s['mean_speed_mps']:.1f} | {_ratio(s['mean_speed_mps'], anchor_speed)} | "
            f"{_num(s['mean_lap_time_s'], '.1f')} | {_ratio(s['mean_lap_time_s'], anchor_lap)} | "
            f"{_num(s['min_ttc_s'], '.1f')} |"
        )
    if driver:
        km = sum(lap["distance_m"] for lap in driver["per_lap"]) / 1000.0
        per_km = driver["collisions"] / km if km > 0 else None
        lines.append(
            f"| SUMO driver (anchor) | same traffic | {driver['laps']} | "
            f"{driver['lap_completion_rate']:.0%} | {_num(per_km, '.2f')} | - | - | "
            f"{driver['mean_speed_mps']:.1f} | 1.00 | {_num(anchor_lap, '.1f')} | 1.00 | - |"
        )
    return "\n".join(lines)
