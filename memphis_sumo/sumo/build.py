"""The OSM -> SUMO network build: netconvert, randomTrips, duarouter, a .sumocfg and a manifest.

`build_network` is cached (same input bytes + options + SUMO version -> the existing build is
returned) and atomic (it builds into a temporary directory renamed into place on success).
`ensure_network` is what other modules call to get a built network; `run_headless` runs a build
in `sumo` without GUI and reports what happened.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import logging
import math
import os
import re
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from memphis_sumo import paths
from memphis_sumo.atomic import atomic_directory, strict_json
from memphis_sumo.errors import UserError
from memphis_sumo.sumo import locate
from memphis_sumo.sumo.osm import inspect_osm

log = logging.getLogger(__name__)

MANIFEST_NAME = "build.json"
OUTPUT_KIND = "network build"
# Upper bounds on the random traffic, so accepted options cannot exhaust memory or time:
# randomTrips, duarouter and sumo hold every trip (1e9 veh/h grew randomTrips past 8.8 GB).
# A million trips is ~300 per second of an hour, far beyond what a city network takes.
MAX_TRIPS = 1_000_000
MAX_VEHICLES_PER_HOUR = 360_000.0  # one departure every 0.01 s
# Bump when the pipeline changes in a way that changes outputs: old builds are then rebuilt.
BUILD_SCHEMA = 2  # 2: build.json records the projection (UTM zone)

# netconvert options for driving research, each with the reason it is there. The typemap
# (`--type-files`, SUMO's data/typemap/osmNetconvert.typ.xml) is added at run time because its
# path depends on the installation. OSM `maxspeed` values with a unit ("35 mph") are converted by
# netconvert itself, so speeds follow the unit the tags give; untagged roads get the typemap's
# speed for their highway class.
NETCONVERT_OPTIONS: tuple[tuple[tuple[str, ...], str], ...] = (
    (("--keep-edges.by-vclass", "passenger"), "keep only roads a passenger car may use"),
    (("--keep-edges.components", "1"), "keep only the largest connected road network"),
    (("--junctions.join",), "merge the clusters of nodes OSM uses for one big intersection"),
    (("--tls.guess",), "guess traffic lights where OSM has none tagged"),
    (("--tls.guess-signals",), "turn OSM highway=traffic_signals nodes around a crossing into one"),
    (("--tls.join",), "one controller for traffic lights close together"),
    (("--output.street-names",), "keep OSM street names on the edges (name attribute)"),
    (("--geometry.remove",), "merge edges split only by shape nodes (fewer, longer edges)"),
    (("--roundabouts.guess",), "give roundabouts their right of way"),
    (("--ramps.guess",), "add acceleration/deceleration lanes at motorway ramps"),
    (("--osm.speedlimit-none", "39.44"), "speed for maxspeed=none (netconvert's default, m/s)"),
    (("--junctions.corner-detail", "5"), "smooth junction shapes (nicer rasterised kerbs)"),
    (("--proj.utm",), "metric x/y in the local UTM zone"),
    (("--no-turnarounds.except-deadend",), "U-turns only at dead ends, as drivers do"),
)


@dataclass(frozen=True)
class BuildConfig:
    """What to build: input OSM, output directory and name, and the random traffic."""

    osm: Path = paths.DEFAULT_OSM
    out: Path = paths.DEFAULT_NETWORK_DIR
    name: str = "uofm"
    vehicles_per_hour: float = 1500.0  # randomTrips insertion rate [veh/h]
    duration_s: float = 3600.0  # simulated time with departures [s]
    begin_s: float = 0.0  # first departure / simulation begin [s]
    seed: int = 42  # randomTrips, duarouter and sumo seed
    fringe_factor: float = 5.0  # trips start/end at the network's edge this much more often
    min_distance_m: float = 300.0  # minimum straight-line trip length [m]

    @property
    def period_s(self) -> float:
        """Seconds between departures (randomTrips --period)."""
        return 3600.0 / self.vehicles_per_hour

    @property
    def end_s(self) -> float:
        return self.begin_s + self.duration_s

    @property
    def trips_requested(self) -> int:
        """Departures randomTrips generates: one every period in [begin, end)."""
        return max(0, math.ceil(self.duration_s / self.period_s - 1e-9))

    def validate(self) -> None:
        """Raise ValueError naming the first bad field."""
        if not (0 < self.vehicles_per_hour <= MAX_VEHICLES_PER_HOUR):
            raise ValueError(
                f"vehicles_per_hour must be > 0 and <= {MAX_VEHICLES_PER_HOUR:g}, "
                f"got {self.vehicles_per_hour}"
            )
        if not (self.duration_s > 0 and math.isfinite(self.duration_s)):
            raise ValueError(f"duration_s must be > 0, got {self.duration_s}")
        if self.trips_requested > MAX_TRIPS:
            raise ValueError(
                f"{self.vehicles_per_hour:g} vehicles/h over {self.duration_s:g} s is "
                f"{self.trips_requested} trips, over the limit of {MAX_TRIPS}"
            )
        if not (self.begin_s >= 0 and math.isfinite(self.begin_s)):
            raise ValueError(f"begin_s must be >= 0, got {self.begin_s}")
        if not 0 <= self.seed <= 2**31 - 1:
            raise ValueError(f"seed must be in [0, {2**31 - 1}], got {self.seed}")
        if not (self.fringe_factor > 0 and math.isfinite(self.fringe_factor)):
            raise ValueError(f"fringe_factor must be > 0, got {self.fringe_factor}")
        if not (self.min_distance_m >= 0 and math.isfinite(self.min_distance_m)):
            raise ValueError(f"min_distance_m must be >= 0, got {self.min_distance_m}")
        if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", self.name):
            raise ValueError(f"name must be letters, digits, '_', '.', '-', got {self.name!r}")


@dataclass(frozen=True)
class NetworkBuild:
    """A finished build directory: its files and the parsed build.json manifest."""

    directory: Path
    net_file: Path
    routes_file: Path
    sumocfg_file: Path
    manifest_file: Path
    manifest: dict[str, Any] = field(compare=False, repr=False)

    @classmethod
    def load(cls, directory: Path) -> NetworkBuild:
        """Open an existing build; UserError if `directory` is not a complete build."""
        directory = Path(directory)
        manifest_file = directory / MANIFEST_NAME
        hint = "run `memphis-sumo build-network` to create one"
        if not manifest_file.is_file():
            raise UserError(f"{directory}: not a network build (no {MANIFEST_NAME}); {hint}")
        try:
            manifest = json.loads(manifest_file.read_text())
            files = manifest["files"]
            build = cls(
                directory=directory,
                net_file=directory / files["net"],
                routes_file=directory / files["routes"],
                sumocfg_file=directory / files["sumocfg"],
                manifest_file=manifest_file,
                manifest=manifest,
            )
        except (ValueError, KeyError, TypeError) as exc:
            raise UserError(
                f"{manifest_file}: not a valid build manifest ({exc}); {hint}"
            ) from None
        for path in (build.net_file, build.routes_file, build.sumocfg_file):
            if not path.is_file():
                raise UserError(f"{directory}: incomplete network build ({path.name} missing)")
        return build

    @property
    def counts(self) -> dict[str, int]:
        return dict(self.manifest.get("counts", {}))


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with Path(path).open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


_HEADER_COMMENT = re.compile(rb"<!--.*?-->", re.S)


def routes_digest(path: Path) -> str:
    """sha256 of a SUMO XML output with its comments removed (SUMO's header comment holds the
    generation time), so equal digests mean identical routes."""
    return hashlib.sha256(_HEADER_COMMENT.sub(b"", Path(path).read_bytes())).hexdigest()


def netconvert_argv(osm: Path, net_name: str) -> list[str]:
    """The full netconvert command for `osm` -> `net_name` (relative to the build directory)."""
    typemap = locate.sumo_home() / "data" / "typemap" / "osmNetconvert.typ.xml"
    if not typemap.is_file():
        raise locate.SumoNotFoundError(f"SUMO typemap {typemap} not found; {locate.INSTALL_HINT}")
    argv = [str(locate.binary("netconvert")), "--osm-files", str(Path(osm).resolve())]
    argv += ["--type-files", str(typemap)]
    for option, _why in NETCONVERT_OPTIONS:
        argv += list(option)
    argv += ["--output-file", net_name]
    return argv


def randomtrips_argv(
    config: BuildConfig, net_name: str, trips_name: str, allow_fringe: bool = False
) -> list[str]:
    """randomTrips from the installed SUMO tools, run by this interpreter, with validation.

    `allow_fringe` lets trips depart on edges leaving the network; the build uses it only as a
    fallback for tiny networks (a single road) where randomTrips otherwise finds no edges."""
    return [
        sys.executable,
        str(locate.tool("randomTrips.py")),
        "--net-file", net_name,
        "--output-trip-file", trips_name,
        "--route-file", f"{trips_name}.validate.rou.xml",  # scratch output of --validate
        "--validate",
        "--seed", str(config.seed),
        "--begin", _num(config.begin_s),
        "--end", _num(config.end_s),
        "--period", repr(config.period_s),
        "--fringe-factor", _num(config.fringe_factor),
        "--min-distance", _num(config.min_distance_m),
        "--vehicle-class", "passenger",
        "--edge-permission", "passenger",
        "--prefix", "veh",
        "--trip-attributes", 'departLane="best" departSpeed="max"',
    ] + (["--allow-fringe"] if allow_fringe else [])  # fmt: skip


def duarouter_argv(config: BuildConfig, net_name: str, trips_name: str, routes: str) -> list[str]:
    return [
        str(locate.binary("duarouter")),
        "--net-file", net_name,
        "--route-files", trips_name,
        "--output-file", routes,
        "--alternatives-output", "NUL",  # SUMO's null device: no .rou.alt.xml
        "--seed", str(config.seed),
        "--begin", _num(config.begin_s),
        "--end", _num(config.end_s),
        "--no-step-log",
        "--no-warnings",
    ]  # fmt: skip


def _num(value: float) -> str:
    return str(int(value)) if float(value).is_integer() else repr(float(value))


def subprocess_env() -> dict[str, str]:
    """Environment for SUMO tools: SUMO_HOME set, and PROJ's database from the SUMO wheel."""
    env = dict(os.environ)
    home = locate.sumo_home()
    env["SUMO_HOME"] = str(home)
    proj = home / "data" / "proj"
    if (proj / "proj.db").is_file():
        env.setdefault("PROJ_LIB", str(proj))
        env.setdefault("PROJ_DATA", str(proj))
    return env


def _run_stage(stage: str, argv: Sequence[str], cwd: Path, subject: Path) -> dict[str, Any]:
    """Run one tool; a failure is a UserError naming `subject` and the tool's error line."""
    log.info("%s: %s", stage, " ".join(argv))
    t0 = time.perf_counter()
    proc = subprocess.run(
        list(argv), cwd=cwd, env=subprocess_env(), capture_output=True, text=True, check=False
    )
    wall_s = time.perf_counter() - t0
    if proc.stderr.strip():
        log.debug("%s stderr:\n%s", stage, proc.stderr.strip())
    if proc.returncode != 0:
        lines = [ln.strip() for ln in (proc.stderr + proc.stdout).splitlines() if ln.strip()]
        errors = [ln for ln in lines if ln.startswith("Error")] or lines[-1:] or ["no output"]
        raise UserError(f"{subject}: {stage} failed (exit {proc.returncode}): {errors[0]}")
    return {"stage": stage, "argv": list(argv), "cwd": ".", "wall_s": round(wall_s, 3)}


def net_counts(net_file: Path) -> dict[str, int]:
    """Non-internal edges, their lanes, non-internal junctions and traffic-light programs."""
    edges = lanes = junctions = 0
    tls: set[str] = set()
    for _event, elem in ET.iterparse(net_file):
        if elem.tag == "edge" and elem.get("function") != "internal":
            edges += 1
            lanes += len(elem.findall("lane"))
        elif elem.tag == "junction" and elem.get("type") != "internal":
            junctions += 1
        elif elem.tag == "tlLogic":
            tls.add(elem.get("id", ""))
        if elem.tag in ("edge", "junction", "tlLogic", "connection"):
            elem.clear()
    return {"edges": edges, "lanes": lanes, "junctions": junctions, "traffic_lights": len(tls)}


def net_projection(net_file: Path) -> dict[str, Any]:
    """The projection netconvert chose (the net's <location projParameter>) and its UTM zone,
    recorded in build.json so a network projected into the wrong zone is visible."""
    proj = ""
    for _event, elem in ET.iterparse(net_file):
        if elem.tag == "location":
            proj = elem.get("projParameter", "")
            break
    zone = re.search(r"\+zone=(\d+)", proj)
    return {"proj": proj, "utm_zone": int(zone.group(1)) if zone else None}


def _count_elements(path: Path, tags: set[str]) -> int:
    n = 0
    for _event, elem in ET.iterparse(path):
        if elem.tag in tags:
            n += 1
            elem.clear()
    return n


def write_sumocfg(path: Path, config: BuildConfig, net_name: str, routes_name: str) -> None:
    text = f"""<?xml version="1.0" encoding="UTF-8"?>
<!-- written by memphis-sumo build-network: {config.vehicles_per_hour:g} vehicles/h of random
     trips on {Path(config.osm).name}, seed {config.seed} -->
<configuration>
    <input>
        <net-file value="{net_name}"/>
        <route-files value="{routes_name}"/>
    </input>
    <time>
        <begin value="{_num(config.begin_s)}"/>
        <end value="{_num(config.end_s)}"/>
    </time>
    <random_number>
        <seed value="{config.seed}"/>
    </random_number>
</configuration>
"""
    path.write_text(text)


def network_cache_key(config: BuildConfig, input_sha256: str, sumo_version: str) -> str:
    """Digest of everything that determines the outputs (not the output location)."""
    options = {
        k: (str(v) if isinstance(v, Path) else v)
        for k, v in dataclasses.asdict(config).items()
        if k not in ("osm", "out")
    }
    payload = {
        "schema": BUILD_SCHEMA,
        "input_sha256": input_sha256,
        "sumo_version": sumo_version,
        "options": options,
        "netconvert": [list(o) for o, _ in NETCONVERT_OPTIONS],
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


@contextlib.contextmanager
def _build_lock(out: Path) -> Iterator[None]:
    """Serialise builds of the same output directory across processes (parallel test runs)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - non-POSIX
        yield
        return
    digest = hashlib.sha256(str(Path(out).resolve()).encode()).hexdigest()[:16]
    lock_path = Path(tempfile.gettempdir()) / f"memphis_sumo-build-{digest}.lock"
    while True:  # the holder deletes the file on release: lock it only while it is the file
        fh = lock_path.open("a")
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            if os.stat(lock_path).st_ino == os.fstat(fh.fileno()).st_ino:
                break
        except FileNotFoundError:
            pass
        fh.close()
    try:
        yield
    finally:
        lock_path.unlink(missing_ok=True)  # no lock file per --out left in the temp dir
        fh.close()


def _cached(out: Path, key: str) -> NetworkBuild | None:
    if not (out / MANIFEST_NAME).is_file():
        return None
    try:
        build = NetworkBuild.load(out)
    except UserError:
        return None
    return build if build.manifest.get("cache_key") == key else None


def _missing_ancestors(path: Path) -> list[Path]:
    missing = []
    p = Path(path).resolve()
    while not p.exists():
        missing.append(p)
        p = p.parent
    return missing


def build_network(
    config: BuildConfig | None = None, force: bool = False, progress: bool = True
) -> NetworkBuild:
    """Build (or return the cached) network for `config`; see the module docstring."""
    config = config or BuildConfig()
    try:
        config.validate()
    except ValueError as exc:
        raise UserError(f"build config: {exc}") from None
    # Everything that can fail on bad input is checked before anything is written.
    sumo_version = locate.sumo_version()
    for name in ("netconvert", "duarouter", "sumo"):
        locate.binary(name)
    locate.tool("randomTrips.py")
    osm = Path(config.osm)
    summary = inspect_osm(osm)
    input_sha = file_sha256(osm)
    key = network_cache_key(config, input_sha, sumo_version)
    out = Path(config.out)
    if out.exists() and not out.is_dir():
        raise UserError(f"{out}: output path exists and is not a directory")

    with _build_lock(out):
        if not force:
            cached = _cached(out, key)
            if cached is not None:
                log.info("network %s is up to date (cache key %s)", out, key[:12])
                return cached
        created = _missing_ancestors(out.parent)
        try:
            with atomic_directory(out, OUTPUT_KIND) as tmp:
                _build_into(tmp, config, summary.path, input_sha, key, sumo_version, progress)
        except BaseException:
            for d in created:  # innermost first: remove the parents we made, if still empty
                with contextlib.suppress(OSError):
                    d.rmdir()
            raise
    return NetworkBuild.load(out)


def _build_into(
    tmp: Path,
    config: BuildConfig,
    osm: Path,
    input_sha: str,
    key: str,
    sumo_version: str,
    progress: bool,
) -> None:
    from tqdm import tqdm

    name = config.name
    net, trips, routes = f"{name}.net.xml", f"{name}.trips.xml", f"{name}.rou.xml"
    sumocfg = f"{name}.sumocfg"
    commands: list[dict[str, Any]] = []
    # disable=None: tqdm shows the bar only on a terminal, so piped stderr stays clean
    bar = tqdm(
        total=4, desc=f"build {name}", unit="stage", disable=None if progress else True, leave=False
    )
    try:
        bar.set_postfix_str("netconvert")
        try:
            commands.append(_run_stage("netconvert", netconvert_argv(osm, net), tmp, osm))
        except UserError as exc:
            if "No edges loaded" in str(exc) or "No nodes loaded" in str(exc):
                detail = str(exc).split(": ", 1)[-1]
                raise UserError(f"{osm}: OSM has no drivable roads ({detail})") from None
            raise
        counts = net_counts(tmp / net)
        if counts["edges"] == 0:
            raise UserError(f"{osm}: OSM has no drivable roads (netconvert kept 0 edges)")
        bar.update()

        bar.set_postfix_str("randomTrips")
        try:
            argv = randomtrips_argv(config, net, trips)
            commands.append(_run_stage("randomTrips", argv, tmp, osm))
        except UserError as exc:
            if "--allow-fringe" not in str(exc):
                raise
            log.warning("%s: no inner edges for trips; retrying randomTrips --allow-fringe", osm)
            commands.append({"stage": "randomTrips", "argv": argv, "failed": str(exc)})
            argv = randomtrips_argv(config, net, trips, allow_fringe=True)
            commands.append(_run_stage("randomTrips", argv, tmp, osm))
        (tmp / f"{trips}.validate.rou.xml").unlink(missing_ok=True)
        for extra in tmp.glob(f"{trips}.validate.rou*"):
            extra.unlink()
        trips_valid = _count_elements(tmp / trips, {"trip"})
        if trips_valid == 0:
            raise UserError(
                f"{osm}: randomTrips found no valid trips (network too small for "
                f"min_distance_m={config.min_distance_m:g}?)"
            )
        bar.update()

        bar.set_postfix_str("duarouter")
        commands.append(
            _run_stage("duarouter", duarouter_argv(config, net, trips, routes), tmp, osm)
        )
        routed = _count_elements(tmp / routes, {"vehicle"})
        bar.update()

        bar.set_postfix_str("sumocfg")
        write_sumocfg(tmp / sumocfg, config, net, routes)
        bar.update()
    finally:
        bar.close()

    counts.update(
        trips_requested=config.trips_requested, trips_valid=trips_valid, vehicles_routed=routed
    )
    manifest = {
        "schema": BUILD_SCHEMA,
        "cache_key": key,
        "built_at_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "input": {
            "osm": str(osm.resolve()),
            "sha256": input_sha,
            "bytes": osm.stat().st_size,
        },
        "sumo": {"version": sumo_version, "home": str(locate.sumo_home())},
        "config": {
            **{
                k: (str(v) if isinstance(v, Path) else v)
                for k, v in dataclasses.asdict(config).items()
            },
            "period_s": config.period_s,
        },
        "netconvert_options": [{"option": list(o), "why": why} for o, why in NETCONVERT_OPTIONS],
        "commands": commands,
        "counts": counts,
        "projection": net_projection(tmp / net),
        "files": {"net": net, "trips": trips, "routes": routes, "sumocfg": sumocfg},
        "routes_sha256": routes_digest(tmp / routes),
    }
    (tmp / MANIFEST_NAME).write_text(strict_json(manifest))


def ensure_network(config: BuildConfig | None = None, progress: bool = False) -> NetworkBuild:
    """The built network for `config` (default: the embedded map in networks/uofm/), building it
    only if it is missing or stale."""
    return build_network(config or BuildConfig(), force=False, progress=progress)


def run_headless(
    build: NetworkBuild,
    end_s: float | None = None,
    seed: int | None = None,
    extra_args: Sequence[str] = (),
) -> dict[str, Any]:
    """Run `sumo -c <build>.sumocfg` without GUI; returns vehicles loaded/inserted/arrived/
    running/teleported, collisions, simulated and wall seconds and their ratio."""
    with tempfile.TemporaryDirectory(prefix="memphis_sumo-run-") as tmpdir:
        stats_file = Path(tmpdir) / "statistics.xml"
        argv = [
            str(locate.binary("sumo")),
            "--configuration-file", str(build.sumocfg_file.resolve()),
            "--statistic-output", str(stats_file),
            "--duration-log.statistics",
            "--no-step-log",
        ]  # fmt: skip
        if end_s is not None:
            argv += ["--end", _num(end_s)]
        if seed is not None:
            argv += ["--seed", str(seed)]
        argv += list(extra_args)
        t0 = time.perf_counter()
        proc = subprocess.run(
            argv, env=subprocess_env(), capture_output=True, text=True, check=False
        )
        wall_s = time.perf_counter() - t0
        errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("Error")]
        if proc.returncode != 0 or not stats_file.is_file():
            detail = errors[0] if errors else (proc.stderr.strip().splitlines() or ["?"])[-1]
            raise RuntimeError(
                f"sumo failed on {build.sumocfg_file} (exit {proc.returncode}): {detail}"
            )
        stats = parse_statistics(stats_file)
    warnings = [ln for ln in proc.stderr.splitlines() if ln.startswith("Warning")]
    stats.update(
        argv=argv,
        wall_s=wall_s,
        errors=len(errors),
        warnings=len(warnings),
        real_time_factor=stats["sim_time_s"] / wall_s if wall_s > 0 else math.inf,
    )
    return stats


def parse_statistics(path: Path) -> dict[str, Any]:
    """The numbers of SUMO's --statistic-output file that a run summary needs."""
    root = ET.parse(path).getroot()

    def attrs(tag: str) -> dict[str, str]:
        elem = root.find(tag)
        return dict(elem.attrib) if elem is not None else {}

    veh, tel, safety = attrs("vehicles"), attrs("teleports"), attrs("safety")
    perf, trips = attrs("performance"), attrs("vehicleTripStatistics")
    return {
        "loaded": int(veh.get("loaded", 0)),
        "inserted": int(veh.get("inserted", 0)),
        "running": int(veh.get("running", 0)),
        "waiting": int(veh.get("waiting", 0)),
        "arrived": int(trips.get("count", 0)),
        "teleported": int(tel.get("total", 0)),
        "teleports_jam": int(tel.get("jam", 0)),
        "collisions": int(safety.get("collisions", 0)),
        "emergency_stops": int(safety.get("emergencyStops", 0)),
        "sim_time_s": float(perf.get("duration", 0.0)),
        "sumo_real_time_factor": float(perf.get("realTimeFactor", 0.0)),
        "mean_speed_mps": float(trips.get("speed", 0.0)),
        "mean_route_length_m": float(trips.get("routeLength", 0.0)),
        "mean_time_loss_s": float(trips.get("timeLoss", 0.0)),
    }
