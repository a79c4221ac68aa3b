"""Feasibility on real street nets: seam holes before/after filling, and the pure-pursuit
driver's laps from N random spawns per circuit, paper vs rate steering, holes kept vs filled.

    PYTHONPATH=. python scripts/street_feasibility.py --episodes 20 --nets /tmp/street_nets

Nets are built with SUMO's tools into --nets (tests/street_nets.py): spreewaldring (the wheel's
OSM raceway), the wheel's A10KW net, a netgenerate grid and spider. Timings are noisy on a
shared machine; the lap counts are deterministic (seeded spawns).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import street_nets as sn  # noqa: E402

from memphis_sumo.envs.pure_pursuit import PurePursuit, drive_episodes  # noqa: E402
from memphis_sumo.envs.track_env import MemphisTrackEnv  # noqa: E402
from memphis_sumo.track.build import Track, ensure_track  # noqa: E402
from memphis_sumo.track.circuit import build_circuit  # noqa: E402
from memphis_sumo.track.netdata import read_net  # noqa: E402
from memphis_sumo.track.raster import MAX_HOLE_M2, drivable_parts, rasterise_parts, small_holes  # noqa: E402
from memphis_sumo.track.sampling import random_circuits  # noqa: E402

RES = 0.5


def circuits(out: Path) -> dict:
    spree, a10 = read_net(sn.spreewaldring(out)), read_net(sn.a10kw())
    grid, spider = read_net(sn.grid(out)), read_net(sn.spider(out))
    raceway = ["172927073#0", "172927073#3", "172927499#0"]
    return {
        "spreewaldring": (spree, build_circuit(spree, "spreewaldring", edges=raceway)),
        "a10kw_loop": (a10, random_circuits(a10, 1, 1, 1000, 4000, "a10kw")[0]),
        "a10kw_381m": (
            a10,
            build_circuit(
                a10,
                "a10kw_381m",
                edges=["-279915149", "-279915150#0", "-279915143#1", "279915145#0", "279915142#1"],
            ),
        ),
        "a10kw_69m": (a10, build_circuit(a10, "a10kw_69m", edges=["8008671", "436150918"])),
        "grid_loop": (grid, random_circuits(grid, 1, 1, 600, 2000)[0]),
        "spider_ring": (spider, build_circuit(spider, "spider_ring", edges=["B1B2", "B4B5"])),
    }


def track_of(net, circuit, fill: bool) -> Track:
    lanes, outlines = drivable_parts(net, circuit.edges)
    mask, t = rasterise_parts(lanes, outlines, RES, 10.0, max_hole_m2=MAX_HOLE_M2 if fill else 0)
    return Track(mask=mask, transform=t, circuit=circuit, name=circuit.name, approximate=False)


def laps(track: Track, steering: str, episodes: int) -> int:
    env = MemphisTrackEnv(track=track, random_spawn=True, steering=steering, max_steps=6000)
    infos = drive_episodes(env, PurePursuit.for_env(env), episodes, seed=1000)
    return sum(bool(i["lap_completed"]) for i in infos)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--nets", type=Path, default=Path("/tmp/street_nets"))
    args = ap.parse_args()
    args.nets.mkdir(parents=True, exist_ok=True)
    rows = [("campus_loop", ensure_track(), None)]
    for name, (net, c) in circuits(args.nets).items():
        rows.append((name, track_of(net, c, True), track_of(net, c, False)))
    n = args.episodes
    print(f"circuit          length  holes raw->filled  laps/{n}: paper raw, paper, rate raw, rate")
    for name, filled, raw in rows:
        max_px = MAX_HOLE_M2 / RES**2
        h_raw = len(small_holes(raw.mask, max_px)[1]) if raw is not None else 0  # campus: 0
        h = len(small_holes(filled.mask, max_px)[1])
        raw = raw if raw is not None else filled  # the campus loop has no holes to fill
        counts = [laps(t, s, n) for s in ("paper", "rate") for t in (raw, filled)]
        print(
            f"{name:15s} {filled.circuit.length_m:6.0f} m  {h_raw:3d} -> {h}"
            f"             {counts[0]:2d}  {counts[1]:2d}  {counts[2]:2d}  {counts[3]:2d}",
            flush=True,
        )


if __name__ == "__main__":
    main()
