"""report.md of the paper comparison (`memphis-sumo compare`), from the results it is given."""

from __future__ import annotations

from typing import Any

from memphis_sumo.report.table import comparison_table

# paper's ordering of average reward: modified DQN 40 > DQN 25 > vanilla NN 23
PAPER_ORDER = ("modified-dqn", "dqn", "vanilla-nn")


def ordering_note(rows: list[dict[str, Any]]) -> str:
    by_algo = {r["algo"]: r for r in rows}
    present = [a for a in PAPER_ORDER if a in by_algo]
    ours = sorted(present, key=lambda a: -by_algo[a]["eval_mean_reward"])
    ours_text = " > ".join(f"{a} ({by_algo[a]['eval_mean_reward']:.0f})" for a in ours)
    paper_text = "modified-dqn (40) > dqn (25) > vanilla-nn (23)"
    if ours == present:
        return f"Ordering by greedy evaluation reward matches the paper's: {ours_text}; paper: {paper_text}."
    return (
        f"Ordering by greedy evaluation reward: {ours_text}; the paper's: {paper_text}. "
        "It differs: see the notes below for the likely reasons."
    )


def compare_markdown(
    config: dict[str, Any],
    rows: list[dict[str, Any]],
    best_name: str,
    outcome: str,
    paper_priority_factor: float,
    tuned_priority_factor: float,
) -> str:
    """report.md of `memphis-sumo compare`: its settings (`config`: CompareConfig as a dict),
    the table beside the paper's numbers, first laps, lap rates and notes."""
    first_laps = "\n".join(
        f"- {r['algo']}: "
        + ", ".join("none" if m is None else f"{m:.1f} min" for m in r["first_lap_minutes"])
        for r in rows
        if r["first_lap_minutes"]
    )
    if config["max_episode_steps"] and all(m is None for r in rows for m in r["first_lap_minutes"]):
        first_laps += (
            f"\n\n(None can: training episodes are cut at {config['max_episode_steps']} steps, "
            "fewer than one lap takes at the default speed, ~1800 steps on the campus loop; the "
            "greedy lap completion below is the lap measure.)"
        )
    lap_rates = "\n".join(
        f"- {r['algo']}: " + ", ".join(f"{x:.0%}" for x in r["per_seed_lap_rate"])
        for r in rows
        if r["per_seed_lap_rate"]
    )
    return f"""# DQN family on the campus loop: comparison with the paper

Setting: profile `{config["profile"]}`, {config["seeds"]} seed(s) per algorithm, each run at most
{config["minutes_per_run"]:g} min of wall time or {config["episodes"]} episodes, training episodes cut
at {config["max_episode_steps"]} steps (short-episode setting); each run's `best.pt` evaluated
greedily on {config["eval_episodes"]} full-length episodes from random spawns (an episode ends at a
crash, a completed lap, or the env's time limit). The rule-based `priority` policy is evaluated on
{config["eval_episodes"] * config["seeds"]} episodes without training.

{comparison_table(rows)}

"paper:" columns are the numbers reported in the paper (its own hand-drawn track, a GPU, hours
of training); they are labelled as the paper's and are not on our reward scale: our reward is
+5 per step on a ~1800-step lap, so a lap is worth ~9000, and our training time is a fixed
wall-time budget on a 2-core CPU. "avg reward / episode (training)" is the mean over all
training episodes (including exploration), as the paper reports it; the greedy evaluation
columns measure the learnt policy.

{ordering_note(rows)}

Time to the first completed lap during training, per seed:
{first_laps or "- (no training laps)"}

Greedy lap completion per seed:
{lap_rates or "- (none)"}

Best agent: {best_name}; from the circuit's start pose it {outcome}
(`trajectory.png`, `lap.gif`). Reward curves: `reward_curves.png`. All figures: `results.json`.

Notes on differences from the paper: the track here is a real street circuit rasterised from
SUMO (right-angle junctions, ~6.5 m streets) rather than a hand-drawn course; training is
limited to minutes, not hours, so algorithms that learn slowly (vanilla NN without replay, and
the paper-profile epsilon that decays per episode) are measured early in their learning, and
one seed's result varies a lot (the greedy lap rate of a DQN oscillates between evaluations);
the modified DQN's priority factor acts from its first greedy step, but at this track's
right-angle corners the rule steers into the side opening as soon as the side rays see it and
clips the inner corner, so with the paper's factor it can hurt as well as help (the tuned
profile lowers it from {paper_priority_factor:g} to {tuned_priority_factor:g}).
"""
