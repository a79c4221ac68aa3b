"""The demo's report.md: map, learning curve, evaluation table and traffic results in one page."""

from __future__ import annotations

from typing import Any

from memphis_sumo.report.traffic_report import traffic_markdown

APPROXIMATE_NOTE = (
    "The map is **approximate**: the embedded University of Memphis extract is a hand-digitised "
    "skeleton of the campus streets (positions off by up to ~150 m), not surveyed data."
)


def _eval_markdown(summary: dict[str, Any]) -> str:
    rows = [
        ("episodes (random spawns)", f"{summary['episodes']}"),
        ("mean reward (std)", f"{summary['mean_reward']:.1f} ({summary['std_reward']:.1f})"),
        ("lap completion rate", f"{summary['lap_completion_rate']:.0%}"),
        ("mean progress (fraction of a lap)", f"{summary['mean_progress']:.3f}"),
        ("crashes", f"{summary.get('crashes', 'n/a')}"),
        ("distance driven", f"{summary.get('distance_km', float('nan')):.2f} km"),
    ]
    return "\n".join(["| measure | value |", "|---|---|", *(f"| {a} | {b} |" for a, b in rows)])


def _traffic_comparison(rows: list[tuple[str, dict[str, Any]]]) -> str:
    lines = [
        "| policy | episodes | mean reward | mean progress | laps | road crashes "
        "| vehicle crashes | vehicles near | max running |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, s in rows:
        lines.append(
            f"| {name} | {s['episodes']} | {s['mean_reward']:.1f} | {s['mean_progress']:.3f} | "
            f"{s['lap_completion_rate']:.0%} | {s['collisions_road']} | "
            f"{s['collisions_vehicle']} | {s['mean_vehicles_nearby']:.2f} | "
            f"{s['max_vehicles_running']} |"
        )
    return "\n".join(lines)


def demo_markdown(
    *,
    network: dict[str, Any],
    track: dict[str, Any],
    training: dict[str, Any],
    evaluation: dict[str, Any],
    evaluation_text: str,
    traffic: dict[str, Any],
    traffic_baseline: dict[str, Any] | None,
    files: dict[str, str],
    timings_s: dict[str, float],
) -> str:
    """The report page; `files` maps roles (map, curve, trajectory, gif) to file names."""
    out = ["# memphis-sumo demo report", ""]
    out += [
        "One run of the whole pipeline on the embedded map: build the SUMO network, rasterise "
        "the circuit, train the modified DQN (tuned profile), evaluate it greedily, then drive "
        "it amid SUMO traffic.",
        "",
        f"> {APPROXIMATE_NOTE}",
        "",
        "## 1. Network and track",
        "",
        f"SUMO network `{network['net_file']}`: {network['summary']}.",
        "",
        f"Circuit `{track['name']}` ({track['mode']} mode), {track['length_m']:.0f} m long, "
        f"rasterised at {track['m_per_px']:g} m/px into {track['size']}.",
        "",
        f"![approximate map of the campus and the circuit]({files['map']})",
        "",
        "*Approximate map (hand-digitised skeleton of the University of Memphis streets).*",
        "",
        "## 2. Training",
        "",
        f"`{training['algo']}` with the `{training['profile']}` profile, seed {training['seed']}: "
        f"{training['episodes']} episodes, {training['steps']} env steps in "
        f"{training['minutes']:.1f} min (budget {training['budget_minutes']:g} min); "
        f"{training['laps']} laps completed while training.",
        "",
        f"![learning curve]({files['curve']})",
        "",
        "## 3. Evaluation on the empty circuit",
        "",
        _eval_markdown(evaluation),
        "",
        "<details><summary>per-episode table</summary>",
        "",
        "```",
        evaluation_text,
        "```",
        "",
        "</details>",
        "",
    ]
    if files.get("trajectory"):
        out += [f"![trajectory of one evaluation episode]({files['trajectory']})", ""]
    out += [
        f"## 4. In SUMO traffic: scenario `{traffic['scenario_name']}`",
        "",
        f"The trained model, unchanged, driven amid SUMO traffic ({traffic['backend']}); "
        "SUMO vehicles near the car are obstacles its sensors see, and its pose is pushed "
        "into SUMO each step so SUMO drivers react to it. It still drives at constant speed "
        "(the paper's car cannot brake).",
        "",
        traffic_markdown(traffic),
        "",
    ]
    if traffic["collisions_vehicle"]:
        out += [
            f"{traffic['collisions_vehicle_oncoming']} of the {traffic['collisions_vehicle']} "
            "collisions with SUMO vehicles were with oncoming traffic (the vehicle hit was "
            "heading more than 90 degrees away). The circuit's drivable mask spans both "
            "directions of each street (the paper's corridor track), so a car trained to keep "
            "clear of the road edges drives near the middle of the road.",
            "",
        ]
    if traffic_baseline is not None:
        out += [
            "Against the rule-based priority policy on the same episodes (same seeds):",
            "",
            _traffic_comparison([("trained model", traffic), ("priority rule", traffic_baseline)]),
            "",
        ]
    out += [f"![the trained car in traffic]({files['gif']})", ""]
    out += ["## Timings", "", "| stage | seconds |", "|---|---|"]
    out += [f"| {k} | {v:.1f} |" for k, v in timings_s.items()]
    out += ["", "Files: " + ", ".join(f"`{v}`" for v in files.values() if v), ""]
    return "\n".join(out)
