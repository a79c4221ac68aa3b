#!/usr/bin/env python3
"""Regenerate osm/uofm.osm.xml (the embedded, approximate map) from osm/uofm_streets.toml.

Usage: python scripts/make_uofm_osm.py [--table TOML] [--out OSM]
The output is deterministic; tests/test_osm.py checks the committed file matches it byte for byte.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from memphis_sumo import paths
from memphis_sumo.errors import UserError
from memphis_sumo.sumo.osm import generate_embedded_osm


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--table", type=Path, default=paths.STREET_TABLE, help="street table (default: %(default)s)"
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=paths.DEFAULT_OSM,
        help="OSM XML to write (default: %(default)s)",
    )
    args = parser.parse_args(argv)
    try:
        data = generate_embedded_osm(args.table, args.out)
    except UserError as exc:
        print(f"make_uofm_osm: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.out} ({len(data)} bytes) from {args.table}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
