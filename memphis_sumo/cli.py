"""The `memphis-sumo` command: one subcommand per stage, user errors as one line and exit 2."""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from memphis_sumo.errors import ToolError, UserError

# Subcommand modules under memphis_sumo/commands/, in the order `--help` lists them. Each module
# keeps heavy imports (torch, SUMO) inside its run function so `--help` stays fast.
COMMANDS = (
    "build_network",
    "fetch_osm",
    "rasterise",
    "play",
    "train",
    "evaluate",
    "compare",
    "traffic",
    "demo",
    "sweep",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="memphis-sumo",
        description=(
            "RL driving research on real street networks: build a SUMO network from OSM, "
            "train the DQN family on its rasterised track, run the car in SUMO traffic. "
            "Defaults use the embedded, approximate University of Memphis map."
        ),
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        importlib.import_module(f"memphis_sumo.commands.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        return int(args.func(args) or 0)
    except (UserError, ToolError) as exc:
        print(f"memphis-sumo {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"memphis-sumo {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
