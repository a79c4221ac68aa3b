#!/usr/bin/env python3
"""Wall time of each build stage (netconvert, randomTrips, duarouter, headless sumo run) for the
embedded map with 1 h of traffic, built into a temporary directory; prints a table and totals.

Usage: python scripts/bench_build.py [--repeat N] [--vehicles-per-hour N] [--duration S]
Stage times are the tools' own wall times recorded in build.json; "build total" is the whole
build_network() call (checks, stages, manifest). With --repeat, the median of N runs is shown.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

from memphis_sumo.sumo import locate
from memphis_sumo.sumo.build import BuildConfig, build_network, run_headless

STAGES = ("netconvert", "randomTrips", "duarouter")


def bench_once(config: BuildConfig) -> dict[str, float]:
    t0 = time.perf_counter()
    build = build_network(config, force=True, progress=False)
    total = time.perf_counter() - t0
    times = {s: 0.0 for s in STAGES}
    for command in build.manifest["commands"]:
        times[command["stage"]] += command.get("wall_s", 0.0)
    times["build total"] = total
    stats = run_headless(build)
    times["headless run"] = stats["wall_s"]
    times["all"] = total + stats["wall_s"]
    times["_inserted"] = stats["inserted"]
    times["_teleported"] = stats["teleported"]
    return times


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=1, help="runs; median shown (default 1)")
    parser.add_argument("--vehicles-per-hour", type=float, default=BuildConfig.vehicles_per_hour)
    parser.add_argument("--duration", type=float, default=BuildConfig.duration_s)
    args = parser.parse_args(argv)
    runs = []
    with tempfile.TemporaryDirectory(prefix="bench_build-") as tmp:
        config = BuildConfig(
            out=Path(tmp) / "uofm",
            vehicles_per_hour=args.vehicles_per_hour,
            duration_s=args.duration,
        )
        for _ in range(max(1, args.repeat)):
            runs.append(bench_once(config))
    print(
        f"{locate.sumo_version()}, embedded map, {args.vehicles_per_hour:g} veh/h "
        f"for {args.duration:g} s, {len(runs)} run(s), median wall time"
    )
    print(f"{'stage':<16}{'seconds':>10}")
    print("-" * 26)
    for key in (*STAGES, "build total", "headless run", "all"):
        if key in ("build total", "all"):
            print("-" * 26)
        print(f"{key:<16}{statistics.median(r[key] for r in runs):>10.2f}")
    print(
        f"vehicles inserted {runs[-1]['_inserted']:.0f}, teleported {runs[-1]['_teleported']:.0f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
