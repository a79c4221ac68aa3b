"""Time the rasterise stage and report peak memory: the default circuit (target < 5 s) and the
whole default network at 0.25 m/px (target < 20 s).

Each case runs in a fresh Python process (so its peak RSS is its own) with `force=True`, i.e. a
full rebuild: read the net, route the circuit, rasterise, render the preview, write the files.
Output goes to a temporary directory. Usage: `python scripts/bench_rasterise.py [--repeat N]`.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CASES = {
    "circuit": {"mode": "circuit", "m_per_px": 0.5, "target_s": 5.0},
    "network-0.25": {"mode": "network", "m_per_px": 0.25, "target_s": 20.0},
}


def one(case: str, out: Path) -> dict:
    """Run one case in this process; returns timings and memory."""
    import resource
    import tracemalloc

    t0 = time.perf_counter()
    from memphis_sumo.sumo.build import ensure_network
    from memphis_sumo.track.build import RasteriseConfig, load_track_dir, rasterise

    net = ensure_network().net_file
    t_import = time.perf_counter() - t0
    spec = CASES[case]
    config = RasteriseConfig(net=net, mode=spec["mode"], m_per_px=spec["m_per_px"], out=out)
    tracemalloc.start()
    t1 = time.perf_counter()
    rasterise(config, force=True)
    t_rasterise = time.perf_counter() - t1
    _, traced_peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    track = load_track_dir(out)
    t2 = time.perf_counter()
    rasterise(config, force=True)  # warm: numba kernels and fonts already loaded
    t_warm = time.perf_counter() - t2
    return {
        "case": case,
        "size_px": [track.transform.width_px, track.transform.height_px],
        "import_s": round(t_import, 3),
        "rasterise_s": round(t_rasterise, 3),
        "rasterise_warm_s": round(t_warm, 3),
        "target_s": spec["target_s"],
        "traced_peak_mb": round(traced_peak / 2**20, 1),
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--one", choices=sorted(CASES), help=argparse.SUPPRESS)
    parser.add_argument("--out", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--repeat", type=int, default=1, help="runs per case (default: 1)")
    args = parser.parse_args()
    if args.one:
        print(json.dumps(one(args.one, args.out)))
        return 0
    print(
        f"{'case':<14}{'size px':>14}{'first s':>9}{'warm s':>8}{'target':>8}"
        f"{'traced MB':>11}{'RSS MB':>8}"
    )
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        for case in CASES:
            for i in range(args.repeat):
                out = Path(tmp) / f"{case}-{i}"
                proc = subprocess.run(
                    [sys.executable, __file__, "--one", case, "--out", str(out)],
                    capture_output=True,
                    text=True,
                )
                if proc.returncode != 0:
                    print(proc.stderr, file=sys.stderr)
                    return 1
                r = json.loads(proc.stdout.strip().splitlines()[-1])
                ok &= r["rasterise_s"] < r["target_s"]
                size = f"{r['size_px'][0]}x{r['size_px'][1]}"
                print(
                    f"{case:<14}{size:>14}{r['rasterise_s']:>9.2f}{r['rasterise_warm_s']:>8.2f}"
                    f"{r['target_s']:>8.0f}{r['traced_peak_mb']:>11.1f}{r['peak_rss_mb']:>8.1f}"
                )
    print("all within target" if ok else "SOME CASES OVER TARGET")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
