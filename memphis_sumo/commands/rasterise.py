"""`memphis-sumo rasterise`: SUMO net + circuit -> drivable mask, track.json and a preview."""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

from memphis_sumo.errors import UserError

DEFAULT_M_PER_PX = 0.5  # keep in sync with memphis_sumo.track.build (not imported: fast --help)
DEFAULT_MARGIN_M = 10.0
MAX_M_PER_PX = 5.0  # keep in sync with memphis_sumo.track.build


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "rasterise",
        help="rasterise a SUMO net and a circuit into the drivable mask the track env uses",
        description=(
            "Draw every lane (buffered by its width), internal lane and junction of a SUMO net "
            "into a boolean drivable mask, and route a closed circuit through it (via points "
            "or edges, completed with shortest paths). Writes mask.png, track.json (resolution, "
            "geo-transform, circuit centreline) and preview.png into the output directory. "
            "An up-to-date output is reused unless --force is given. Then checks the track: "
            "no enclosed holes in the road, a corridor wider than the car (1.8 m) plus "
            "0.3 m each side all along the circuit, and no U-bend tighter than the car can "
            "turn round in (opposite stretches under 8.8 m apart, e.g. a divided street's "
            "halves joined at its end), with a warning naming where it is not."
        ),
    )
    p.add_argument(
        "--net",
        type=Path,
        default=None,
        help="SUMO .net.xml to rasterise (default: the embedded, approximate University of "
        "Memphis network, built first with build-network's defaults if needed)",
    )
    p.add_argument(
        "--circuit",
        default="campus_loop",
        metavar="NAME",
        help="circuit name: looked up in the [[circuit]] tables of --circuits-file unless "
        "--via/--via-xy/--edges define it; 'none' for no circuit (network mode only) "
        "(default: %(default)s; with --via/--via-xy/--edges <net>-<kind>-<digest>, e.g. "
        "spreewaldring-edges-1a2b3c4d)",
    )
    p.add_argument(
        "--circuits-file",
        type=Path,
        default=None,
        help="TOML file with [[circuit]] tables (name + via [[lat, lon], ...] or edges) "
        "(default: osm/uofm_streets.toml)",
    )
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--via",
        default=None,
        metavar="LAT,LON;...",
        help="circuit via points in degrees, visited in order, e.g. '35.1224,-89.9417;"
        "35.1224,-89.9332;35.1162,-89.9332' (the loop closes back to the first)",
    )
    where.add_argument(
        "--via-xy",
        default=None,
        metavar="X,Y;...",
        help="circuit via points in SUMO x/y metres, visited in order",
    )
    where.add_argument(
        "--edges",
        default=None,
        metavar="ID,ID,...",
        help="circuit as SUMO edge ids in driving order; gaps and the closing leg are "
        "filled with shortest paths",
    )
    p.add_argument(
        "--mode",
        choices=("circuit", "network", "lanes"),
        default="circuit",
        help="'circuit': only the circuit's streets (both directions) and junctions are "
        "drivable, a closed corridor as in the paper; 'network': every road a passenger car "
        "may use; 'lanes': only the lanes of the circuit's direction of travel and the junction "
        "connections of its turns (drive on your own side) (default: %(default)s)",
    )
    p.add_argument(
        "--resolution",
        type=float,
        default=DEFAULT_M_PER_PX,
        metavar="M_PER_PX",
        help=f"metres per pixel, > 0 and <= {MAX_M_PER_PX:g} (default: %(default)g)",
    )
    p.add_argument(
        "--margin",
        type=float,
        default=DEFAULT_MARGIN_M,
        metavar="M",
        help="off-road border around the drivable area in metres (default: %(default)g)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output directory (default: <net dir>/tracks/<circuit>-<mode>-<res>m/, e.g. "
        "networks/uofm/tracks/campus_loop-circuit-0.5m/)",
    )
    p.add_argument("--force", action="store_true", help="rasterise even if up to date")
    p.set_defaults(func=run)


def _pairs(text: str, option: str) -> tuple[tuple[float, float], ...]:
    pairs = []
    for item in text.replace(" ", "").split(";"):
        if not item:
            continue
        parts = item.split(",")
        try:
            if len(parts) != 2:
                raise ValueError
            a, b = float(parts[0]), float(parts[1])
            if not (math.isfinite(a) and math.isfinite(b)):
                raise ValueError
        except ValueError:
            raise UserError(f"{option} {item!r}: expected two numbers 'a,b'") from None
        pairs.append((a, b))
    if len(pairs) < 2:
        raise UserError(f"{option} {text!r}: expected at least 2 points separated by ';'")
    return tuple(pairs)


def run(args: argparse.Namespace) -> int:
    from memphis_sumo.checks import check_number
    from memphis_sumo.outputs import check_output_dir
    from memphis_sumo.track.build import RasteriseConfig, load_track_dir, rasterise

    check_number(
        args.resolution, "--resolution", above=0, maximum=MAX_M_PER_PX, what="metres per pixel"
    )
    check_number(args.margin, "--margin", minimum=0)
    if args.out is not None:  # the default one is checked once the net is known
        check_output_dir(args.out, "track", inputs=[args.net, args.circuits_file])
    circuit = None if args.circuit.lower() == "none" else args.circuit
    edges = None
    if args.edges is not None:
        edges = tuple(e for e in args.edges.replace(" ", "").split(",") if e)
        if not edges:
            raise UserError(f"--edges {args.edges!r}: expected edge ids separated by commas")
    config = RasteriseConfig(
        net=args.net,
        circuit=circuit,
        via=_pairs(args.via, "--via") if args.via else None,
        via_xy=_pairs(args.via_xy, "--via-xy") if args.via_xy else None,
        edges=edges,
        circuits_file=args.circuits_file,
        mode=args.mode,
        m_per_px=args.resolution,
        margin_m=args.margin,
        out=args.out,
    )
    started = time.perf_counter()
    out = rasterise(config, force=args.force, progress=True)
    track = load_track_dir(out)
    seconds = time.perf_counter() - started
    t = track.transform
    print(f"track: {out}")
    print(f"size: {t.width_px} x {t.height_px} px at {t.m_per_px:g} m/px ({track.mode} mode)")
    if track.circuit is not None:
        print(
            f"circuit: {track.circuit.name}, {track.circuit.length_m:.1f} m, "
            f"{len(track.circuit.edges)} edges"
        )
    print(f"drivable: {track.mask.mean() * 100:.1f}% of pixels")
    from memphis_sumo.track.check import check_track

    for line in check_track(track.mask, t, track.circuit, track.georef).lines():
        print(line)
    if track.approximate:
        print("note: the embedded map is approximate (hand-digitised), not an OSM export")
    print(f"time: {seconds:.2f} s")
    return 0
