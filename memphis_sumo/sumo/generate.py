"""Generated networks: SUMO's `netgenerate` (grid, spider, random), and OSM files converted with
road types opened to cars, as network sources.

A scenario's `[network] generate = {type = "spider", seed = 3, ...}` names a `GenerateConfig`;
`generate_network` builds it into `networks/netgen-<type>-<digest>/` with the same conventions
as the OSM build (`memphis_sumo.sumo.build`): cached (same options + SUMO version -> the
existing net is reused, keyed in build.json), atomic (built in a temporary sibling, renamed into
place, with the owner marker) and serialised across processes. There is no traffic: generated
nets are empty training tracks.

`[network] convert = {osm = "sumo:tools/game/racing/spreewaldring.osm", open_types =
["highway.raceway"]}` (`OsmConvertConfig`) runs netconvert (`CONVERT_OPTIONS`) over an OSM file with the named types of SUMO's typemap opened to passenger cars (the typemap allows a
raceway only for `vip`), so race tracks and service roads can be circuits.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from memphis_sumo import paths
from memphis_sumo.atomic import atomic_directory, strict_json
from memphis_sumo.config import to_dict
from memphis_sumo.errors import UserError
from memphis_sumo.sumo import locate

log = logging.getLogger(__name__)

OUTPUT_KIND = "generated network"
MANIFEST_NAME = "build.json"
NET_NAME = "net.net.xml"
GENERATE_SCHEMA = 1  # bump when the argv below changes what netgenerate writes
# netgenerate options every generated net gets, each with the reason (as in sumo.build)
COMMON_OPTIONS: tuple[tuple[tuple[str, ...], str], ...] = (
    (("--no-turnarounds.except-deadend",), "U-turns only at dead ends, as in the OSM build"),
    (("--junctions.corner-detail", "5"), "smooth junction shapes (nicer rasterised kerbs)"),
    (("--geometry.remove",), "fewer, longer edges"),
)
# netconvert options of an OSM conversion: the OSM build's (sumo.build.NETCONVERT_OPTIONS)
# that shape a circuit's road, without the traffic-light and junction-joining ones, whose
# joined junction shapes on a race track made polygons the rasteriser's union rejects
CONVERT_OPTIONS: tuple[tuple[tuple[str, ...], str], ...] = (
    (("--keep-edges.by-vclass", "passenger"), "keep only roads a passenger car may use"),
    (("--keep-edges.components", "1"), "keep only the largest connected road network"),
    (("--proj.utm",), "metric x/y in the local UTM zone"),
    *COMMON_OPTIONS,
)
MAX_JUNCTIONS = 2500  # a grid of 50 x 50: far beyond a training track, bounds time and memory


@dataclass(frozen=True)
class GenerateConfig:
    """One netgenerate network. Lengths in metres; `perturb_m` moves each junction by up to
    that much in x and y (netgenerate's --perturb-x/y), turning right angles into any angle."""

    type: Literal["grid", "spider", "random"] = "grid"
    seed: int = 0  # netgenerate --seed (random nets and perturbation)
    lanes: int = 1  # lanes per direction (-L)
    # each edge's lane count drawn from 1..lanes (netgenerate's --random-lanenumber): streets of
    # mixed widths, so loops turn from wide streets into narrow ones as real cities' do
    random_lanes: bool = False
    # the chance that a street also runs the other way (netgenerate's --bidi-probability): under
    # 1, some streets are one-way, one lane wide on a one-lane net, as a divided street's halves
    bidi_probability: float = 1.0
    speed_mps: float = 13.89  # -S
    perturb_m: float = 0.0
    grid_number: int = 4  # junctions per side (grid)
    grid_length_m: float = 120.0
    spider_arms: int = 6
    spider_circles: int = 3
    spider_radius_m: float = 80.0  # distance between the spider's circles
    rand_iterations: int = 60  # random nets: edges netgenerate tries to add
    rand_min_distance_m: float = 60.0
    rand_max_distance_m: float = 200.0
    rand_min_angle_deg: float = 45.0  # no sharper junction angles than this

    def validate(self) -> None:
        if self.type not in ("grid", "spider", "random"):
            raise ValueError(f"type: expected 'grid', 'spider' or 'random', got {self.type!r}")
        if not 0 <= self.seed <= 2**31 - 1:
            raise ValueError(f"seed: expected 0..{2**31 - 1}, got {self.seed!r}")
        if not 1 <= self.lanes <= 6:
            raise ValueError(f"lanes: expected 1..6, got {self.lanes!r}")
        if self.random_lanes and self.lanes < 2:
            raise ValueError(f"random_lanes: needs lanes >= 2 to draw from, got {self.lanes!r}")
        if not 0 < self.bidi_probability <= 1:
            raise ValueError(
                f"bidi_probability: expected 0 < p <= 1, got {self.bidi_probability!r}"
            )
        for name in ("speed_mps", "grid_length_m", "spider_radius_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: expected > 0, got {value!r}")
        if not (math.isfinite(self.perturb_m) and self.perturb_m >= 0):
            raise ValueError(f"perturb_m: expected >= 0, got {self.perturb_m!r}")
        if not 2 <= self.grid_number or self.grid_number**2 > MAX_JUNCTIONS:
            raise ValueError(f"grid_number: expected 2..50, got {self.grid_number!r}")
        if not 3 <= self.spider_arms or self.spider_arms * self.spider_circles > MAX_JUNCTIONS:
            raise ValueError(f"spider_arms: expected >= 3, got {self.spider_arms!r}")
        if not 1 <= self.spider_circles:
            raise ValueError(f"spider_circles: expected >= 1, got {self.spider_circles!r}")
        if not 1 <= self.rand_iterations <= MAX_JUNCTIONS:
            raise ValueError(
                f"rand_iterations: expected 1..{MAX_JUNCTIONS}, got {self.rand_iterations!r}"
            )
        lo, hi = self.rand_min_distance_m, self.rand_max_distance_m
        if not (math.isfinite(hi) and 0 < lo <= hi):
            raise ValueError(f"rand_min/max_distance_m: expected 0 < min <= max, got {lo}, {hi}")
        if not 0 <= self.rand_min_angle_deg < 180:
            raise ValueError(
                f"rand_min_angle_deg: expected 0..180, got {self.rand_min_angle_deg!r}"
            )


def netgenerate_argv(config: GenerateConfig, out_name: str = NET_NAME) -> list[str]:
    """The netgenerate command line for `config` (without the binary's path)."""
    n = _num
    flag = "--rand" if config.type == "random" else f"--{config.type}"
    argv = [flag, "--seed", str(config.seed)]
    if config.type == "grid":
        argv += ["--grid.number", str(config.grid_number)]
        argv += ["--grid.length", n(config.grid_length_m)]
    elif config.type == "spider":
        argv += ["--spider.arm-number", str(config.spider_arms)]
        argv += ["--spider.circle-number", str(config.spider_circles)]
        argv += ["--spider.space-radius", n(config.spider_radius_m), "--spider.omit-center"]
    else:
        argv += ["--rand.iterations", str(config.rand_iterations)]
        argv += ["--rand.min-distance", n(config.rand_min_distance_m)]
        argv += ["--rand.max-distance", n(config.rand_max_distance_m)]
        argv += ["--rand.min-angle", n(config.rand_min_angle_deg)]
    if config.perturb_m > 0:
        argv += ["--perturb-x", n(config.perturb_m), "--perturb-y", n(config.perturb_m)]
    argv += ["-L", str(config.lanes), "-S", n(config.speed_mps)]
    if config.random_lanes:
        argv.append("--random-lanenumber")
    if config.bidi_probability < 1:
        argv += ["--bidi-probability", n(config.bidi_probability)]
    for option, _why in COMMON_OPTIONS:
        argv += list(option)
    return [*argv, "-o", out_name]


def _num(value: float) -> str:
    return str(int(value)) if float(value).is_integer() else repr(float(value))


def cache_key(config: GenerateConfig | OsmConvertConfig, sumo_version: str) -> str:
    """Digest of the command line, schema and SUMO version (the OSM input's bytes are added
    by `generate_network`)."""
    payload = {"schema": GENERATE_SCHEMA, "sumo_version": sumo_version, "argv": _source(config)[1]}
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def network_dir(config: GenerateConfig | OsmConvertConfig, root: Path | None = None) -> Path:
    """Where `config` is built: `<root>/<kind>-<digest of the options>`. The digest leaves out
    the SUMO version, so the path is known before SUMO is asked (at parse time)."""
    _, argv, stem = _source(config)
    extra = list(config.open_types) if isinstance(config, OsmConvertConfig) else []
    digest = hashlib.sha256(json.dumps([argv, extra]).encode()).hexdigest()[:12]
    return Path(root or paths.NETWORKS_DIR) / f"{stem}-{digest}"


def net_file(config: GenerateConfig | OsmConvertConfig, root: Path | None = None) -> Path:
    return network_dir(config, root) / NET_NAME


@dataclass(frozen=True)
class OsmConvertConfig:
    """An OSM file through the OSM build's netconvert options, `open_types` (typemap ids such
    as "highway.raceway") allowed for passenger cars."""

    osm: Path
    open_types: tuple[str, ...] = ()

    def validate(self) -> None:
        if not Path(self.osm).is_file():
            raise ValueError(f"osm: OSM file {self.osm} not found")


def _typemap() -> Path:
    return locate.sumo_home() / "data" / "typemap" / "osmNetconvert.typ.xml"


def open_types_xml(open_types: tuple[str, ...]) -> str:
    """A type file re-declaring `open_types` from SUMO's typemap with passenger cars allowed."""
    import xml.etree.ElementTree as ET

    types = {t.get("id"): t for t in ET.parse(_typemap()).getroot().iter("type")}
    out = ET.Element("types")
    for type_id in open_types:
        if type_id not in types:
            raise UserError(f"[network].convert.open_types: {type_id!r} is not in {_typemap()}")
        attrs = dict(types[type_id].attrib)
        attrs["allow"] = " ".join(sorted({*attrs.get("allow", "").split(), "passenger"}))
        ET.SubElement(out, "type", attrs)
    return ET.tostring(out, encoding="unicode") + "\n"


def convert_argv(config: OsmConvertConfig, out_name: str = NET_NAME) -> list[str]:
    """The netconvert command line (without the binary) for `config`, run in its build dir."""
    argv = ["--osm-files", str(config.osm), "--type-files", f"{_typemap()},open.typ.xml"]
    for option, _why in CONVERT_OPTIONS:
        argv += list(option)
    return [*argv, "-o", out_name]


def _source(config: GenerateConfig | OsmConvertConfig) -> tuple[str, list[str], str]:
    """(tool, argv, directory stem) for either kind of generated network."""
    if isinstance(config, OsmConvertConfig):
        stem = Path(config.osm).name.split(".")[0]
        return "netconvert", convert_argv(config), f"convert-{stem}"
    return "netgenerate", netgenerate_argv(config), f"netgen-{config.type}-{config.seed}"


def generate_network(
    config: GenerateConfig | OsmConvertConfig, root: Path | None = None, force: bool = False
) -> Path:
    """Build (or return the cached) net file for `config`; see the module docstring."""
    from memphis_sumo.sumo.build import _build_lock, _run_stage, file_sha256

    try:
        config.validate()
    except ValueError as exc:
        raise UserError(f"[network]: {exc}") from None
    tool, tool_argv, _ = _source(config)
    binary = locate.binary(tool)
    sumo_version = locate.sumo_version()
    key = cache_key(config, sumo_version)
    if isinstance(config, OsmConvertConfig):
        types_xml = open_types_xml(config.open_types)
        key = hashlib.sha256((key + file_sha256(Path(config.osm)) + types_xml).encode()).hexdigest()
    out = network_dir(config, root)
    with _build_lock(out):
        if not force and _cached(out, key):
            log.info("generated network %s is up to date", out)
            return out / NET_NAME
        with atomic_directory(out, OUTPUT_KIND) as tmp:
            if isinstance(config, OsmConvertConfig):
                (tmp / "open.typ.xml").write_text(types_xml)
            stage = _run_stage(tool, [str(binary), *tool_argv], tmp, out)
            if not (tmp / NET_NAME).is_file():
                raise UserError(f"{out}: {tool} wrote no net")
            manifest = {
                "cache_key": key,
                "config": to_dict(config),
                "stages": [stage],
                "files": {"net": NET_NAME},
                "sumo": {"version": sumo_version, "home": str(locate.sumo_home())},
            }
            (tmp / MANIFEST_NAME).write_text(strict_json(manifest))
    return out / NET_NAME


def _cached(out: Path, key: str) -> bool:
    try:
        manifest = json.loads((out / MANIFEST_NAME).read_text())
    except (OSError, ValueError):
        return False
    return manifest.get("cache_key") == key and (out / NET_NAME).is_file()
