"""Lap rates of trained models on random loops of networks that no scenario file names.

The held-out files are a handful of circuits; this asks the wider question, "does the car drive
streets it has never seen?", on loops sampled fresh from each given network. A loop counts only
if the env's scripted driver laps it from every one of `--feasibility-spawns` random spawns (on
a loop no driver can lap, a crash says nothing about the model). Each model then drives
`--episodes` greedy episodes from spawns 20000+. Prints a table, writes JSON. Usage:

    python scripts/probe_unseen.py --models RUNS/modified-dqn-seed*/best.pt \
        --nets sumo:tools/game/fkk_in/ingolstadt.net.xml.gz netgen:grid:7 --loops 3

A net is a file (`sumo:` = inside the eclipse-sumo wheel) or `netgen:TYPE:SEED`, a netgenerate
net built like the training set's `scenarios/tracks/netgen_TYPE_s1.toml` with another seed.
Every loop is a scenario file made from the held-out template (`--template`, the same car and
observation as the training set), so `memphis-sumo evaluate --scenario` replays any row.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TEMPLATE = ROOT / "scenarios" / "holdout" / "osm_drt_s1.toml"


def scenario_text(
    template: str, net: str, seed: int, name: str, length_m: tuple[float, float] | None = None
) -> str:
    """The held-out template with its [network] table, loop seed, name (and loop length range,
    if given) replaced."""
    if net.startswith("netgen:"):
        _, kind, net_seed = net.split(":")
        source = (ROOT / "scenarios" / "tracks" / f"netgen_{kind}_s1.toml").read_text()
        network = re.search(r"^generate = .*$", source, re.M)
        if network is None:
            raise SystemExit(f"{net}: no netgen_{kind}_s1.toml with a generate line to copy")
        table = re.sub(r"seed = \d+", f"seed = {int(net_seed)}", network.group(0), count=1)
    else:
        table = f'net_file = "{net}"'
    text = re.sub(r"^net_file = .*$", table, template, count=1, flags=re.M)
    text = re.sub(r"^random_seed = \d+", f"random_seed = {seed}", text, count=1, flags=re.M)
    text = re.sub(r'^name = ".*"', f'name = "{name}"', text, count=1, flags=re.M)
    if length_m is not None:
        lo, hi = length_m
        text = re.sub(r"^length_m = .*$", f"length_m = [{lo:g}, {hi:g}]", text, count=1, flags=re.M)
    return text


def load_model(model: Path):
    """Our checkpoint (best.pt), or the SB3 PPO baseline's model (ppo.zip)."""
    if model.suffix == ".zip":
        from memphis_sumo.experiments.ppo_baseline import PPOPolicy

        return PPOPolicy(model)
    from memphis_sumo.agents.checkpoint import load_policy

    return load_policy(model)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--models", type=Path, nargs="+", required=True, help="best.pt (ours) or ppo.zip files"
    )
    parser.add_argument("--nets", nargs="+", required=True, help="net files or netgen:TYPE:SEED")
    parser.add_argument("--loops", type=int, default=3, help="loop seeds 1..N tried per net")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--feasibility-spawns", type=int, default=10)
    parser.add_argument("--template", type=Path, default=TEMPLATE)
    parser.add_argument(
        "--length-m",
        type=float,
        nargs=2,
        metavar=("MIN", "MAX"),
        help="loop lengths (default: the template's)",
    )
    parser.add_argument("--keep", type=Path, help="directory for the loops' scenario files")
    parser.add_argument("--json", type=Path, help="write the rows here")
    args = parser.parse_args()
    from memphis_sumo.errors import UserError
    from memphis_sumo.experiments.feasibility import lap_counts
    from memphis_sumo.experiments.generalise import evaluate_on
    from memphis_sumo.scenario.files import load_scenario
    from memphis_sumo.track import ensure_track

    template = args.template.read_text()
    policies = {m: load_model(m) for m in args.models}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        where = args.keep or Path(tmp)
        where.mkdir(parents=True, exist_ok=True)
        for net in args.nets:
            stem = re.sub(r"[^A-Za-z0-9]+", "_", Path(net.split(":", 1)[-1]).name.split(".")[0])
            for seed in range(1, args.loops + 1):
                name = f"probe_{stem}_s{seed}"
                scenario = where / f"{name}.toml"
                scenario.write_text(scenario_text(template, net, seed, name, args.length_m))
                row: dict = {"net": net, "loop_seed": seed, "scenario": str(scenario)}
                try:
                    track = ensure_track(load_scenario(scenario).env_config().track)
                    [driver] = lap_counts(scenario, episodes=args.feasibility_spawns)
                except UserError as exc:  # no loop of that length, an unreadable net, ...
                    row["skipped"] = str(exc)
                    print(f"{name}: skipped ({exc})", file=sys.stderr)
                    rows.append(row)
                    continue
                row["length_m"] = float(track.circuit.length_m)
                row["driver"] = driver.laps / driver.episodes
                if driver.laps == driver.episodes:
                    row["models"] = {
                        str(m): evaluate_on(policy, scenario, args.episodes)["lap_completion_rate"]
                        for m, policy in policies.items()
                    }
                rows.append(row)
                rates = " ".join(f"{v:.2f}" for v in row.get("models", {}).values())
                print(
                    f"{name:34s} {row['length_m']:7.0f} m  driver {row['driver']:.2f}  "
                    f"models {rates or '(not feasible: skipped)'}",
                    flush=True,
                )
    feasible = [r for r in rows if "models" in r]
    print(f"\n{len(feasible)} feasible loops of {len(rows)} tried")
    for m in args.models:
        rates = [r["models"][str(m)] for r in feasible]
        if rates:
            good = sum(rate >= 0.9 for rate in rates)
            print(
                f"{m}: mean lap rate {sum(rates) / len(rates):.2f}, >= 0.9 on {good}/{len(rates)}"
            )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
