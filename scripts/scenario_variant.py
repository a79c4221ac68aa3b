#!/usr/bin/env python
"""Copy scenarios/ with [env] fields set in the street-car files, for a probe of an env option.

The street car's settings live in each file's [env] table (many_streets.toml,
tracks/campus_loop_street_car.toml, holdout/*.toml, pending/*.toml: sensors and controls must
agree between training and evaluation), so trying an option means changing all of them alike.
This writes such a copy; train, evaluate and generalise then take its files. The copy's relative
track paths resolve inside it, and every other file is copied unchanged. Usage:

    python scripts/scenario_variant.py --set speed_control=true --out runs/speed-scenarios
"""

from __future__ import annotations

import argparse
import re
import shutil
import sys
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent
STREET_CAR_FILES = (
    "many_streets.toml",
    "tracks/campus_loop_street_car.toml",
    "holdout/*.toml",
    "pending/*.toml",
)


def with_env_fields(text: str, fields: dict[str, str]) -> str:
    """`text` with `fields` (TOML values as written) first in its [env] table."""
    header = re.search(r"^\[env\][^\n]*\n", text, re.M)
    if header is None:
        return text
    lines = "".join(f"{key} = {value}\n" for key, value in fields.items())
    return text[: header.end()] + lines + text[header.end() :]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        required=True,
        help="a TrackEnvConfig field and its TOML value, e.g. speed_control=true (repeatable)",
    )
    parser.add_argument("--out", type=Path, required=True, help="new directory for the copy")
    args = parser.parse_args()
    fields = {}
    for item in args.set:
        key, sep, value = item.partition("=")
        try:
            tomllib.loads(f"{key.strip()} = {value.strip()}")
        except tomllib.TOMLDecodeError:
            sep = ""
        if not sep:
            print(f"--set {item!r}: expected FIELD=VALUE with a TOML value", file=sys.stderr)
            return 2
        fields[key.strip()] = value.strip()
    if args.out.exists():
        print(f"--out {args.out}: already exists (choose a new directory)", file=sys.stderr)
        return 2
    shutil.copytree(ROOT / "scenarios", args.out)
    changed = 0
    for pattern in STREET_CAR_FILES:
        for path in sorted(args.out.glob(pattern)):
            text = path.read_text()
            if any(re.search(rf"^{re.escape(k)}\s*=", text, re.M) for k in fields):
                print(f"{path}: already sets one of {sorted(fields)}", file=sys.stderr)
                shutil.rmtree(args.out)
                return 2
            path.write_text(with_env_fields(text, fields))
            changed += 1
    print(f"wrote {args.out} ({changed} street-car files with {', '.join(args.set)})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
