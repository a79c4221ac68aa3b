"""Is this checkout slower than another revision? Runs the benchmarks of both, alternating.

Checks out REV (default: HEAD~1) into a temporary git worktree (removed afterwards), then runs
each chosen benchmark script from this checkout and from REV's in turn, `--rounds` times, each
in its own process with that checkout's package first on the path. It prints each run's
headline figures and, per figure, the median of this checkout over the median of REV's.

    python scripts/bench_against.py [--rev REV] [--rounds R] [--bench sensors,train,traffic]

Each benchmark is run with short settings (`ARGS`); the figures are for comparing the two
checkouts side by side on the same machine, not for quoting.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

# bench -> (script arguments, {figure name: regex whose first group is the figure})
BENCHES: dict[str, tuple[list[str], dict[str, str]]] = {
    "sensors": (
        ["--seconds", "2", "--rounds", "3"],
        {
            "single car steps/s": r"\(a\) single car env\.step: ours\s+([\d,]+)",
            "batched car-steps/s, 1 thread": r"\(b\) batched, N = \d+, 1 thread: ours\s+([\d,]+)",
        },
    ),
    "train": (
        ["--steps", "5000"],
        {
            "ours env steps/s": r"^\s*ours\s+median\s+([\d.]+)",
            "ours / SB3": r"ratio ours / SB3\s+median\s+([\d.]+)",
        },
    ),
    "traffic": (
        ["--steps", "600", "--rounds", "2"],
        {
            "libsumo env steps/s": r"libsumo env steps/s\s+: ([\d.]+)",
            "env / bare": r"libsumo env / bare SUMO : ([\d.]+)",
        },
    ),
}


def run_bench(checkout: Path, bench: str) -> dict[str, float]:
    """One run of `bench` from `checkout`: its headline figures."""
    args, patterns = BENCHES[bench]
    env = {**os.environ, "PYTHONPATH": str(checkout), "SDL_VIDEODRIVER": "dummy"}
    script = checkout / "scripts" / f"bench_{bench}.py"
    out = subprocess.run(
        [sys.executable, str(script), *args], env=env, capture_output=True, text=True, check=True
    ).stdout
    figures = {}
    for name, pattern in patterns.items():
        match = re.search(pattern, out, re.MULTILINE)
        if match is None:
            raise SystemExit(f"bench_{bench}.py of {checkout}: no {name!r} in its output")
        figures[name] = float(match.group(1).replace(",", ""))
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rev", default="HEAD~1", help="revision to compare with (HEAD~1)")
    parser.add_argument("--rounds", type=int, default=3, help="alternating runs of each (3)")
    parser.add_argument("--bench", default="sensors,train,traffic", help="which benchmarks")
    args = parser.parse_args()
    # a kill (SIGTERM) still runs the `finally` below, which removes the temporary worktree
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    benches = [b.strip() for b in args.bench.split(",") if b.strip()]
    unknown = sorted(set(benches) - set(BENCHES))
    if unknown:
        parser.error(f"--bench: unknown {unknown[0]!r} (expected {', '.join(BENCHES)})")
    with tempfile.TemporaryDirectory(prefix="bench-against-") as tmp:
        other = Path(tmp) / "rev"
        subprocess.run(
            ["git", "-C", str(REPO), "worktree", "add", "--detach", "-q", str(other), args.rev],
            check=True,
        )
        try:
            for bench in benches:
                results: dict[str, list[dict[str, float]]] = {"this": [], args.rev: []}
                for r in range(args.rounds):
                    for label, checkout in (("this", REPO), (args.rev, other)):
                        results[label].append(run_bench(checkout, bench))
                        print(f"bench_{bench} round {r + 1} {label}: {results[label][-1]}")
                for name in BENCHES[bench][1]:
                    mine = statistics.median(f[name] for f in results["this"])
                    theirs = statistics.median(f[name] for f in results[args.rev])
                    print(
                        f"bench_{bench}: {name}: this {mine:,.3f}, {args.rev} {theirs:,.3f}, "
                        f"ratio {mine / theirs:.3f} (medians of {args.rounds})"
                    )
        finally:
            subprocess.run(
                ["git", "-C", str(REPO), "worktree", "remove", "--force", str(other)], check=True
            )


if __name__ == "__main__":
    main()
