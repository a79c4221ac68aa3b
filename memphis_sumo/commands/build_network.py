"""`memphis-sumo build-network`: OSM -> SUMO net + random traffic, then a headless SUMO run."""

from __future__ import annotations

import argparse
import math
import re
from pathlib import Path

from memphis_sumo import paths
from memphis_sumo.errors import UserError

DEFAULTS = {"vehicles_per_hour": 1500.0, "duration_s": 3600.0, "seed": 42}


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "build-network",
        help="build a SUMO network with random traffic from OSM and run it headless",
        description=(
            "Convert an OSM extract with netconvert, generate validated random trips "
            "(randomTrips) and routes (duarouter), write <name>.sumocfg and a build.json "
            "manifest, then run the scenario in sumo without GUI and print what happened. "
            "A build with the same input and options is reused unless --force is given."
        ),
    )
    p.add_argument(
        "--osm",
        type=Path,
        default=paths.DEFAULT_OSM,
        help="OSM XML extract to build (default: the embedded, approximate University of "
        "Memphis map osm/uofm.osm.xml)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output directory (default: networks/<name>/, i.e. networks/uofm/ for the "
        "embedded map)",
    )
    p.add_argument(
        "--name",
        default=None,
        help="base name of the output files <name>.net.xml, .rou.xml, .sumocfg (default: "
        "'uofm' for the embedded map, else the OSM file name without extensions)",
    )
    amount = p.add_mutually_exclusive_group()
    amount.add_argument(
        "--vehicles-per-hour",
        type=float,
        default=None,
        metavar="N",
        help=f"random trips inserted per hour (default: {DEFAULTS['vehicles_per_hour']:g})",
    )
    amount.add_argument(
        "--period",
        type=float,
        default=None,
        metavar="S",
        help="seconds between two departures, instead of --vehicles-per-hour "
        f"(default: {3600 / DEFAULTS['vehicles_per_hour']:g})",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=DEFAULTS["duration_s"],
        metavar="S",
        help="simulated seconds with departures, also the headless run's length "
        "(default: %(default)g)",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=DEFAULTS["seed"],
        help="seed of randomTrips, duarouter and sumo; same seed -> same routes "
        "(default: %(default)s)",
    )
    p.add_argument(
        "--force", action="store_true", help="rebuild even if an up-to-date build exists"
    )
    p.add_argument("--no-run", action="store_true", help="only build; skip the headless SUMO run")
    p.set_defaults(func=run)


def _positive(value: float | None, option: str) -> None:
    if value is not None and not (value > 0 and math.isfinite(value)):
        raise UserError(f"{option} {value:g}: expected a number > 0")


def default_name(osm: Path) -> str:
    """'uofm' for the embedded map, else the OSM file's name up to its first dot, sanitised."""
    if Path(osm).resolve() == paths.DEFAULT_OSM.resolve():
        return "uofm"
    stem = Path(osm).name.split(".")[0]
    return re.sub(r"[^A-Za-z0-9_.-]", "_", stem) or "network"


def run(args: argparse.Namespace) -> int:
    import time

    from memphis_sumo.checks import check_number, check_seed
    from memphis_sumo.outputs import check_output_dir
    from memphis_sumo.sumo.build import (
        MAX_TRIPS,
        MAX_VEHICLES_PER_HOUR,
        BuildConfig,
        build_network,
        run_headless,
    )

    _positive(args.vehicles_per_hour, "--vehicles-per-hour")
    _positive(args.period, "--period")
    _positive(args.duration, "--duration")
    check_seed(args.seed)
    check_number(args.vehicles_per_hour, "--vehicles-per-hour", maximum=MAX_VEHICLES_PER_HOUR)
    check_number(args.period, "--period", minimum=3600 / MAX_VEHICLES_PER_HOUR)
    if args.period is not None:
        vph = 3600.0 / args.period
    elif args.vehicles_per_hour is not None:
        vph = args.vehicles_per_hour
    else:
        vph = DEFAULTS["vehicles_per_hour"]
    name = args.name or default_name(args.osm)
    out = args.out if args.out is not None else paths.NETWORKS_DIR / name
    config = BuildConfig(
        osm=args.osm, out=out, name=name, vehicles_per_hour=vph, duration_s=args.duration,
        seed=args.seed,
    )  # fmt: skip
    if config.trips_requested > MAX_TRIPS:
        raise UserError(
            f"--vehicles-per-hour {vph:g} over --duration {args.duration:g} s: "
            f"{config.trips_requested} trips, over the limit of {MAX_TRIPS}"
        )
    try:
        config.validate()
    except ValueError as exc:
        raise UserError(f"build-network: {exc}") from None
    check_output_dir(out, "network build", inputs=[args.osm])

    t0 = time.perf_counter()
    old_key = _existing_key(out)
    build = build_network(config, force=args.force)
    reused = not args.force and old_key == build.manifest.get("cache_key")
    elapsed = time.perf_counter() - t0
    c = build.counts
    print(
        f"network {build.directory} ({'up to date, reused' if reused else f'built in {elapsed:.1f} s'})"
    )
    print(
        f"  input      {build.manifest['input']['osm']} (sha256 {build.manifest['input']['sha256'][:12]})"
    )
    print(f"  SUMO       {build.manifest['sumo']['version']}")
    print(
        f"  network    {c['edges']} edges, {c['lanes']} lanes, {c['junctions']} junctions, "
        f"{c['traffic_lights']} traffic lights"
    )
    print(
        f"  traffic    {c['trips_valid']} valid trips of {c['trips_requested']} requested "
        f"({vph:g} veh/h over {args.duration:g} s, seed {args.seed})"
    )
    print(
        f"  files      {build.net_file.name}, {build.routes_file.name}, {build.sumocfg_file.name}, {build.manifest_file.name}"
    )
    if args.no_run:
        return 0
    stats = run_headless(build)
    print(f"headless run: sumo -c {build.sumocfg_file}")
    print(
        f"  vehicles   {stats['inserted']} inserted, {stats['arrived']} arrived, "
        f"{stats['running']} still running, {stats['waiting']} waiting to enter, "
        f"{stats['teleported']} teleported, {stats['collisions']} collisions"
    )
    print(
        f"  time       {stats['sim_time_s']:g} s simulated in {stats['wall_s']:.2f} s wall "
        f"(x{stats['real_time_factor']:.0f} real time); {stats['errors']} errors, "
        f"{stats['warnings']} warnings"
    )
    return 0


def _existing_key(out: Path) -> str | None:
    import json

    try:
        return json.loads((Path(out) / "build.json").read_text()).get("cache_key")
    except (OSError, ValueError, AttributeError):
        return None
