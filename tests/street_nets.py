"""Real street nets for circuit and feasibility tests, built with SUMO's own tools.

The spreewaldring nets come from the OSM extract shipped in the eclipse-sumo wheel
(`tools/game/racing/spreewaldring.osm`, a curvy race track): its raceway is opened to passenger
cars by a one-line type file, since SUMO's typemap allows it only for `vip`. Grids and spiders
come from `netgenerate`. Each builder writes into the directory it is given (a per-session tmp
dir in the fixtures) and returns the net file.
"""

from __future__ import annotations

import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

from memphis_sumo.sumo.locate import binary, sumo_home

SPREEWALDRING_OSM = Path("tools") / "game" / "racing" / "spreewaldring.osm"
A10KW_NET = Path("tools") / "game" / "A10KW" / "osm.net.xml"
RACEWAY_TYPE = (
    '<types><type id="highway.raceway" numLanes="1" speed="27.78" priority="14" '
    'oneway="false" width="3.5"/></types>'
)
# the project's own netconvert options that matter for circuits (memphis_sumo.sumo.build)
COMMON = ["--geometry.remove", "--junctions.corner-detail", "5", "--no-turnarounds.except-deadend"]


def _run(tool: str, args: list[str], cwd: Path) -> None:
    subprocess.run([str(binary(tool)), *args], cwd=cwd, check=True, capture_output=True)


def a10kw() -> Path:
    """The OSM-derived motorway junction net shipped in the wheel (held-out evaluation net)."""
    return sumo_home() / A10KW_NET


def spreewaldring(out: Path) -> Path:
    """The one-way raceway of spreewaldring.osm (main loop plus two shortcuts)."""
    net = out / "spreewaldring.net.xml"
    if not net.is_file():
        (out / "raceway.typ.xml").write_text(RACEWAY_TYPE)
        _run(
            "netconvert",
            [
                "--osm-files", str(sumo_home() / SPREEWALDRING_OSM),
                "--type-files", "raceway.typ.xml",
                "--keep-edges.components", "1", "--proj.utm", *COMMON,
                "-o", net.name,
            ],
            out,
        )  # fmt: skip
    return net


def spreewaldring_ring(out: Path) -> Path:
    """Only the raceway's outer loop: netconvert merges it into two edges between the same
    two junctions (a ring road closed by a straight-on connection, not a U-turn)."""
    net = out / "spreewaldring_ring.net.xml"
    if not net.is_file():
        loop = "172927073#0,172927073#2,172927073#3,172927073#4,172927073#5,172927499#0"
        src = spreewaldring(out)
        _run(
            "netconvert",
            ["-s", src.name, "--keep-edges.explicit", loop, *COMMON, "-o", net.name],
            out,
        )
    return net


def spreewaldring_two_way(out: Path) -> Path:
    """The outer loop as a two-way ring road: every edge gets a reverse edge `-<id>` (SUMO's
    naming), lanes right of the centreline both ways."""
    net = out / "spreewaldring_2way.net.xml"
    if not net.is_file():
        src = spreewaldring_ring(out)
        _run(
            "netconvert",
            ["-s", src.name, "--plain-output-prefix", "plain2", "--no-internal-links"],
            out,
        )
        tree = ET.parse(out / "plain2.edg.xml")
        root = tree.getroot()
        for edge in list(root.iter("edge")):
            edge.attrib.pop("spreadType", None)  # lanes right of the centreline, both ways
            rev = ET.SubElement(root, "edge", dict(edge.attrib))
            rev.set("id", "-" + edge.get("id", ""))
            rev.set("from", edge.get("to", ""))
            rev.set("to", edge.get("from", ""))
            if edge.get("shape"):
                rev.set("shape", " ".join(reversed(edge.get("shape", "").split())))
            for lane in edge.iter("lane"):
                rev.append(lane)
        tree.write(out / "plain2_twoway.edg.xml")
        args = ["-n", "plain2.nod.xml", "-e", "plain2_twoway.edg.xml", *COMMON, "-o", net.name]
        _run("netconvert", args, out)
    return net


def grid(out: Path, seed: int = 0) -> Path:
    """A netgenerate grid: 4 x 4 junctions 120 m apart, two lanes each way."""
    net = out / "grid.net.xml"
    if not net.is_file():
        args = ["--grid", "--grid.number", "4", "--grid.length", "120", "-L", "2"]
        _run("netgenerate", [*args, "--seed", str(seed), *COMMON, "-o", net.name], out)
    return net


def spider(out: Path, seed: int = 0) -> Path:
    """A netgenerate spider web: 6 arms, 3 rings 80 m apart, one lane each way."""
    net = out / "spider.net.xml"
    if not net.is_file():
        args = ["--spider", "--spider.arm-number", "6", "--spider.circle-number", "3"]
        args += ["--spider.space-radius", "80", "--spider.omit-center"]
        _run("netgenerate", [*args, "--seed", str(seed), *COMMON, "-o", net.name], out)
    return net


def spreewaldring_access_road(out: Path) -> Path:
    """spreewaldring.osm through the project's own netconvert options: the raceway is not for
    passenger cars, so what is left is a two-way access road whose ends are dead ends (SUMO
    leaves only a turnaround there)."""
    from memphis_sumo.sumo.build import netconvert_argv

    net = out / "spreewaldring_access.net.xml"
    if not net.is_file():
        argv = netconvert_argv(sumo_home() / SPREEWALDRING_OSM, net.name)
        subprocess.run(argv, cwd=out, check=True, capture_output=True)
    return net
