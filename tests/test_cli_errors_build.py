"""Bad input to `memphis-sumo build-network`: exit 2, one line on stderr naming the file or value,
no traceback, and no output directory left behind."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from memphis_sumo.cli import main

FOOTWAY_ONLY = (
    '<?xml version="1.0"?><osm version="0.6"><node id="1" lat="35.1" lon="-89.9"/>'
    '<node id="2" lat="35.1" lon="-89.89"/><way id="1"><nd ref="1"/><nd ref="2"/>'
    '<tag k="highway" v="footway"/></way></osm>'
)
# a residential road cars may not use: passes the tag check, netconvert keeps no edge
NO_ACCESS = FOOTWAY_ONLY.replace('v="footway"/>', 'v="residential"/><tag k="access" v="no"/>')


def _check_one_line_error(capsys, code: int, *needles: str) -> str:
    captured = capsys.readouterr()
    assert code == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert "Traceback" not in captured.err
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        (None, "OSM file not found"),
        ("not <xml at all", "not a valid XML file"),
        ('<?xml version="1.0"?><html><body>nope</body></html>', "not OpenStreetMap data"),
        (FOOTWAY_ONLY, "no drivable roads"),
        (NO_ACCESS, "no drivable roads"),
    ],
    ids=["missing", "not-xml", "not-osm", "no-roads", "netconvert-no-edges"],
)
def test_bad_osm(tmp_path: Path, capsys, content: str | None, needle: str) -> None:
    osm = tmp_path / "input.osm"
    if content is not None:
        osm.write_text(content)
    out = tmp_path / "deep" / "net"
    code = main(["build-network", "--osm", str(osm), "--out", str(out)])
    _check_one_line_error(capsys, code, str(osm), needle)
    assert not out.exists() and not out.parent.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == (["input.osm"] if content else [])


@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("--vehicles-per-hour", "-5"),
        ("--vehicles-per-hour", "0"),
        ("--period", "0"),
        ("--period", "-2"),
        ("--duration", "0"),
        ("--duration", "-60"),
        ("--vehicles-per-hour", "nan"),
    ],
)
def test_bad_traffic_amount(tmp_path: Path, capsys, option: str, value: str) -> None:
    out = tmp_path / "net"
    code = main(["build-network", "--out", str(out), option, value])
    _check_one_line_error(capsys, code, option, "expected a number > 0")
    assert not out.exists()


def test_sumo_not_installed(tmp_path: Path) -> None:
    empty = tmp_path / "no_sumo"
    empty.mkdir()
    out = tmp_path / "net"
    env = {**os.environ, "SUMO_HOME": str(empty)}
    proc = subprocess.run(
        [sys.executable, "-m", "memphis_sumo.cli", "build-network", "--out", str(out)],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert str(empty) in lines[0] and "pip install eclipse-sumo" in lines[0]
    assert not out.exists()
