"""The demo's report.md: map, learning curve, evaluation table and traffic results in one page."""

from __future__ import annotations

from typing import Any

from memphis_sumo.report.traffic_report import comparison_markdown, traffic_markdown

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


def demo_markdown(
    *,
    network: dict[str, Any],
    track: dict[str, Any],
    training: dict[str, Any],
    evaluation: dict[str, Any],
    evaluation_text: str,
    traffic: dict[str, dict[str, Any]],
    files: dict[str, str],
    timings_s: dict[str, float],
) -> str:
    """The report page; `traffic` holds the summaries by role (model, priority, speed_aware
    when run, sumo_driver); `files` maps roles (map, curve, trajectory, gif, rule_gif) to file
    names."""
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
    out += _traffic_section(traffic, files)
    out += ["## Timings", "", "| stage | seconds |", "|---|---|"]
    out += [f"| {k} | {v:.1f} |" for k, v in timings_s.items()]
    out += ["", "Files: " + ", ".join(f"`{v}`" for v in files.values() if v), ""]
    return "\n".join(out)


def _traffic_section(traffic: dict[str, dict[str, Any]], files: dict[str, str]) -> list[str]:
    """Section 4: the model, the rules and SUMO's driver side by side, then the model's
    details and the GIFs."""
    model = traffic["model"]
    out = [
        f"## 4. In SUMO traffic: scenario `{model['scenario_name']}`",
        "",
        f"The trained model, unchanged, driven amid SUMO traffic ({model['backend']}); "
        "SUMO vehicles near the car are obstacles its sensors see, and its pose is pushed "
        "into SUMO each step so SUMO drivers react to it. It was trained on the empty track "
        "and drives at constant speed (the paper's car cannot brake).",
        "",
    ]
    rows = [("trained model", model), ("priority rule", traffic["priority"])]
    rule = traffic.get("speed_aware")
    learned = traffic.get("learned_in_traffic")
    if rule is not None:
        rows.append(("speed-aware rule", rule))
        out += [
            f"The speed-aware rule (brakes for a vehicle, a bend or a red light ahead) drives "
            f"`{rule['scenario_name']}`: the same traffic with the lane-correct corridor, the "
            "ego on its SUMO route keeping its lane, speed control, signals and the vehicle "
            "ahead observed. The track model's three steering actions and rays-only observation "
            "do not fit that scenario, so it is not run there.",
            "",
        ]
    if learned is not None:
        t = learned["training"]
        rows.append(("model trained in traffic", learned))
        out += [
            f"The model trained in traffic ({t['algo']}, {t['profile']} profile, seed "
            f"{t['seed']}: {t['steps']} env steps, {t['episodes']} episodes in "
            f"{t['minutes']:.1f} min with 2 SUMO workers) drives `{learned['scenario_name']}` "
            "on the same seeds as the rule; it keeps its lane by the env's lane follower and "
            "drives the pedals. docs/results/traffic has the same recipe over 3 seeds "
            "with 20 episodes each.",
            "",
        ]
    out += [
        "On the same seeds, against SUMO's own driver model on the circuit's route in the "
        "same traffic (the anchor; lap time and speed ratios are against it):",
        "",
        comparison_markdown(rows, traffic.get("sumo_driver")),
        "",
        "<details><summary>the model's traffic figures</summary>",
        "",
        traffic_markdown(model),
        "",
        "</details>",
        "",
    ]
    if model["collisions_vehicle"]:
        out += [
            f"{model['collisions_vehicle_oncoming']} of the model's {model['collisions_vehicle']} "
            "collisions with SUMO vehicles were with oncoming traffic (the vehicle hit was "
            "heading more than 90 degrees away). The circuit's drivable mask spans both "
            "directions of each street (the paper's corridor track), so a car trained to keep "
            "clear of the road edges drives near the middle of the road.",
            "",
        ]
    out += [f"![the trained car in traffic]({files['gif']})", ""]
    if files.get("rule_gif"):
        out += [f"![the speed-aware rule in traffic]({files['rule_gif']})", ""]
    if files.get("learned_gif"):
        out += [f"![the model trained in traffic]({files['learned_gif']})", ""]
    return out
