"""`memphis-sumo fetch-osm`: download a real OSM extract of a bbox from an Overpass API."""

from __future__ import annotations

import argparse
from pathlib import Path

from memphis_sumo.sumo.fetch import (  # stdlib-only module
    DEFAULT_MAX_MB,
    DEFAULT_TIMEOUT_S,
    DEFAULT_URL,
)


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "fetch-osm",
        help="download a real OSM extract (highways) of a bounding box from Overpass",
        description=(
            "Download every highway way in a bounding box, with its nodes, from an "
            "Overpass-compatible API as OSM XML. The answer is checked (OSM XML, data inside the "
            "bbox) before the file is written; an existing file is kept unless --force. Build "
            "the result with `memphis-sumo build-network --osm PATH`. OSM data is "
            "(c) OpenStreetMap contributors, ODbL 1.0."
        ),
    )
    p.add_argument(
        "--bbox",
        required=True,
        metavar="S,W,N,E",
        help="bounding box in degrees: south,west,north,east (e.g. the embedded map's "
        "35.1040,-89.9535,35.1335,-89.9205); write --bbox=S,W,N,E when S is negative",
    )
    p.add_argument("--out", required=True, type=Path, metavar="PATH", help="OSM XML file to write")
    p.add_argument(
        "--url", default=DEFAULT_URL, help="Overpass API interpreter URL (default: %(default)s)"
    )
    p.add_argument("--force", action="store_true", help="overwrite PATH if it exists")
    p.add_argument(
        "--timeout",
        type=float,
        default=DEFAULT_TIMEOUT_S,
        metavar="S",
        help="give up after S seconds in total (connecting and downloading); also the "
        "Overpass query timeout (default: %(default)g)",
    )
    p.add_argument(
        "--max-mb",
        type=float,
        default=DEFAULT_MAX_MB,
        metavar="MB",
        help="give up when the answer exceeds MB megabytes (default: %(default)g)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from memphis_sumo.sumo.fetch import fetch_osm, parse_bbox

    bbox = parse_bbox(args.bbox)
    result = fetch_osm(
        bbox, args.out, url=args.url, force=args.force, timeout_s=args.timeout, max_mb=args.max_mb
    )
    print(
        f"wrote {result.path} ({result.bytes} bytes: {result.nodes} nodes, {result.ways} ways, "
        f"{result.nodes_inside} nodes inside the bbox) from {result.url} in {result.seconds:.1f} s"
    )
    print(
        "OSM data (c) OpenStreetMap contributors, ODbL 1.0 (https://www.openstreetmap.org/copyright)"
    )
    print(f"build it with: memphis-sumo build-network --osm {result.path}")
    return 0
