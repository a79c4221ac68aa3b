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
    "generalise",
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


def _parsers(parser: argparse.ArgumentParser):
    """The parser and, recursively, every subcommand parser under it."""
    yield parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from _parsers(sub)


def attach_dash_values(parser: argparse.ArgumentParser, argv: list[str]) -> list[str]:
    """`--opt VALUE` -> `--opt=VALUE` where VALUE starts with '-' and is not itself an option.

    argparse reads such values (SUMO's reverse edge ids `-123#0`, a bbox `-33.9,151.2,...`) as
    options; the joined form is how argparse itself accepts them. Applies to every option of
    every subcommand that takes one value; `--` ends the rewriting.
    """
    takes_value: set[str] = set()
    options: set[str] = set()
    for p in _parsers(parser):
        for action in p._actions:
            options.update(action.option_strings)
            if action.option_strings and action.nargs is None:
                takes_value.update(action.option_strings)
    out: list[str] = []
    i = 0
    while i < len(argv):
        tok = argv[i]
        if tok == "--":
            out.extend(argv[i:])
            break
        nxt = argv[i + 1] if i + 1 < len(argv) else None
        if (
            tok in takes_value
            and nxt is not None
            and nxt.startswith("-")
            and nxt != "-"
            and nxt.split("=", 1)[0] not in options
        ):
            out.append(f"{tok}={nxt}")
            i += 2
            continue
        out.append(tok)
        i += 1
    return out


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(attach_dash_values(parser, argv))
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
