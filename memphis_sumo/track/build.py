"""The rasterise stage: net + circuit -> track directory (mask.png, track.json, preview.png).

Outputs are written atomically and cached: `manifest.json` records a key over the net's
sha256, the circuit definition and the raster settings, and an up-to-date directory is reused.
`ensure_track()` is what the env calls by default: embedded network, campus_loop, circuit mode.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from memphis_sumo import paths
from memphis_sumo.errors import UserError
from memphis_sumo.track.circuit import Circuit, build_circuit, custom_circuit_name
from memphis_sumo.track.geo import GeoReference, GeoTransform
from memphis_sumo.track.raster import DEFAULT_MAX_PIXELS, check_resolution

log = logging.getLogger(__name__)

TRACK_FORMAT = 2  # 2: small holes filled, lanes mode, the track check (1 is rasterised again)
DEFAULT_M_PER_PX = 0.5  # [m/px] a 3.2 m lane is ~6 px wide, the 2.9 km campus loop ~1500 px
DEFAULT_MARGIN_M = 10.0  # [m] off-road border around the drivable area
MASK_FILE = "mask.png"
TRACK_FILE = "track.json"
PREVIEW_FILE = "preview.png"
MANIFEST_FILE = "manifest.json"
MAX_M_PER_PX = 5.0  # [m/px] coarser than this a 3.2 m lane is under a pixel: no track left
OUTPUT_KIND = "track"


def pixel_cap(max_pixels: int) -> int:
    """`max_pixels`, lowered to PIL's decompression-bomb limit: a mask over it would be written
    and then refused (or warned about) by every `Image.open` that loads it."""
    from PIL import Image

    limit = Image.MAX_IMAGE_PIXELS
    return int(min(max_pixels, limit)) if limit else int(max_pixels)


@dataclass(frozen=True)
class RasteriseConfig:
    """What to rasterise: which net, which circuit, which mode, at what resolution.

    The circuit is `circuit` looked up in `circuits_file` ([[circuit]] tables with `via`
    lat/lon pairs, `via_xy` SUMO x/y pairs or `edges`), unless `via`, `via_xy` or `edges` are
    given here, which then define circuit `circuit` directly. `circuit=None` (network mode
    only) rasterises without a circuit.
    """

    net: Path | None = None  # None: the embedded map, built by `ensure_network()`
    circuit: str | None = "campus_loop"
    via: tuple[tuple[float, float], ...] | None = None  # (lat, lon) degrees
    via_xy: tuple[tuple[float, float], ...] | None = None  # SUMO (x, y) metres
    edges: tuple[str, ...] | None = None
    circuits_file: Path | None = None  # None: osm/uofm_streets.toml
    mode: Literal["circuit", "network", "lanes"] = "circuit"  # lanes: memphis_sumo.track.lanes
    m_per_px: float = DEFAULT_M_PER_PX
    margin_m: float = DEFAULT_MARGIN_M
    max_pixels: int = DEFAULT_MAX_PIXELS
    out: Path | None = None  # None: <net dir>/tracks/<circuit>-<mode>-<res>m/

    def validate(self) -> None:
        if not (math.isfinite(self.m_per_px) and 0 < self.m_per_px <= MAX_M_PER_PX):
            raise ValueError(
                f"m_per_px: expected a resolution > 0 and <= {MAX_M_PER_PX:g} m/px, "
                f"got {self.m_per_px!r}"
            )
        if not (math.isfinite(self.margin_m) and self.margin_m >= 0):
            raise ValueError(f"margin_m: expected >= 0 m, got {self.margin_m!r}")
        if self.max_pixels < 1:
            raise ValueError(f"max_pixels: expected >= 1, got {self.max_pixels!r}")
        if self.mode not in ("circuit", "network", "lanes"):
            raise ValueError(f"mode: expected 'circuit', 'network' or 'lanes', got {self.mode!r}")
        if sum(v is not None for v in (self.via, self.via_xy, self.edges)) > 1:
            raise ValueError("give at most one of via, via_xy and edges")
        if self.circuit is None and (self.via or self.via_xy or self.edges):
            raise ValueError("via/via_xy/edges need a circuit name")
        if self.circuit is None and self.mode != "network":
            raise ValueError(
                f"{self.mode} mode needs a circuit (circuit=None only in network mode)"
            )


@dataclass(frozen=True, eq=False)
class Track:
    """A loaded track: the drivable mask, its geo-transform and the circuit on it."""

    mask: np.ndarray = field(repr=False)  # (H, W) bool, True = drivable, row 0 north
    transform: GeoTransform
    circuit: Circuit | None
    name: str
    approximate: bool  # the embedded, hand-digitised map
    mode: str = "circuit"
    georef: GeoReference | None = None
    directory: Path | None = None

    def circuit_px(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The circuit centreline in pixels `(cols, rows, s_px)` for the progress kernel."""
        if self.circuit is None:
            raise UserError(f"track {self.name!r} has no circuit")
        cols, rows = self.transform.xy_to_px(
            self.circuit.centreline_m[:, 0], self.circuit.centreline_m[:, 1]
        )
        return cols, rows, self.circuit.s_m / self.transform.m_per_px


# --- configuration resolution --------------------------------------------------------------


def _net_file(config: RasteriseConfig) -> tuple[Path, bool]:
    """The net to use and whether it is the embedded (approximate) map."""
    if config.net is None:
        from memphis_sumo.sumo.build import ensure_network

        return ensure_network().net_file, True
    net = Path(config.net)
    return net, _built_from_embedded_map(net)


def _built_from_embedded_map(net_file: Path) -> bool:
    """True when the net's build manifest says its input was the embedded OSM extract (any
    traffic options), so every track made from it is labelled approximate."""
    from memphis_sumo.sumo.build import file_sha256

    manifest = net_file.parent / "build.json"
    try:
        input_sha = json.loads(manifest.read_text())["input"]["sha256"]
    except (OSError, ValueError, KeyError, TypeError):
        return False
    return paths.DEFAULT_OSM.is_file() and input_sha == file_sha256(paths.DEFAULT_OSM)


def circuit_definition(config: RasteriseConfig) -> dict[str, Any] | None:
    """{'name', and one of 'via' / 'via_xy' / 'edges'} for the configured circuit, or None."""
    if config.circuit is None:
        return None
    if config.via is not None:
        return {"name": config.circuit, "via": [list(p) for p in config.via]}
    if config.via_xy is not None:
        return {"name": config.circuit, "via_xy": [list(p) for p in config.via_xy]}
    if config.edges is not None:
        return {"name": config.circuit, "edges": list(config.edges)}
    from memphis_sumo.config import load_toml

    table_file = Path(config.circuits_file or paths.STREET_TABLE)
    tables = load_toml(table_file).get("circuit", [])
    names = [t.get("name") for t in tables if isinstance(t, dict)]
    for table in tables:
        if isinstance(table, dict) and table.get("name") == config.circuit:
            keys = [k for k in ("via", "via_xy", "edges") if k in table]
            if len(keys) != 1:
                raise UserError(
                    f"{table_file}: circuit {config.circuit!r}: expected exactly one of "
                    "via, via_xy, edges"
                )
            return {"name": config.circuit, keys[0]: table[keys[0]]}
    raise UserError(
        f"circuit {config.circuit!r}: not defined in {table_file} "
        f"(defined: {', '.join(map(str, names)) or 'none'}); give --via or --edges"
    )


def _parse_pairs(value: Any, what: str) -> list[tuple[float, float]]:
    try:
        pairs = [(float(p[0]), float(p[1])) for p in value]
        if any(len(p) != 2 for p in value):
            raise ValueError
    except (TypeError, ValueError, IndexError):
        raise UserError(f"circuit {what}: expected a list of [a, b] number pairs") from None
    if not all(math.isfinite(v) for p in pairs for v in p):
        raise UserError(f"circuit {what}: numbers must be finite")
    return pairs


def make_circuit(net, definition: dict[str, Any]) -> Circuit:
    """Build the Circuit a definition from `circuit_definition` describes."""
    name = str(definition["name"])
    if "via" in definition:
        via = _parse_pairs(definition["via"], "via")
        for lat, lon in via:
            if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                raise UserError(f"via point {lat},{lon}: expected lat,lon in degrees")
        return build_circuit(net, name, via_lonlat=via)
    if "via_xy" in definition:
        return build_circuit(net, name, via_xy=_parse_pairs(definition["via_xy"], "via_xy"))
    return build_circuit(net, name, edges=[str(e) for e in definition["edges"]])


def default_out(config: RasteriseConfig, net_file: Path) -> Path:
    if config.out is not None:
        return Path(config.out)
    stem = config.circuit or "network"
    return net_file.parent / "tracks" / f"{stem}-{config.mode}-{config.m_per_px:g}m"


def track_cache_key(
    net_sha256: str, definition: dict[str, Any] | None, config: RasteriseConfig
) -> str:
    payload = {
        "format": TRACK_FORMAT,
        "net_sha256": net_sha256,
        "circuit": definition,
        "mode": config.mode,
        "m_per_px": config.m_per_px,
        "margin_m": config.margin_m,
    }
    if config.mode == "lanes":  # lanes tracks drawn before these changes are made again
        from memphis_sumo.track.lanes import CENTRELINE_VERSION, TURN_MARGIN_M

        payload["turn_margin_m"] = TURN_MARGIN_M
        payload["centreline"] = CENTRELINE_VERSION
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def _cached(out: Path, key: str) -> bool:
    try:
        manifest = json.loads((out / MANIFEST_FILE).read_text())
    except (OSError, ValueError):
        return False
    files = (MASK_FILE, TRACK_FILE, PREVIEW_FILE)
    return manifest.get("key") == key and all((out / f).is_file() for f in files)


# --- the stage ----------------------------------------------------------------------------


def rasterise(
    config: RasteriseConfig | None = None, force: bool = False, progress: bool = False
) -> Path:
    """Rasterise the configured net/circuit into its track directory (cached); returns it."""
    from PIL import Image
    from tqdm import tqdm

    from memphis_sumo.atomic import atomic_directory
    from memphis_sumo.outputs import check_output_dir
    from memphis_sumo.track.netdata import read_net
    from memphis_sumo.track.preview import render_preview
    from memphis_sumo.track.raster import drivable_parts, rasterise_parts

    config = config or RasteriseConfig()
    check_resolution(config.m_per_px)
    try:
        config.validate()
    except ValueError as exc:
        raise UserError(f"rasterise: {exc}") from None
    started = time.perf_counter()
    with tqdm(
        total=5, desc="rasterise", unit="stage", disable=None if progress else True, leave=False
    ) as bar:  # disable=None: a bar only on a terminal, so errors stay one line
        net_file, approximate = _net_file(config)
        if config.circuit == RasteriseConfig.circuit:  # the default name: say what it is
            custom = custom_circuit_name(net_file, config.via, config.via_xy, config.edges)
            config = dataclasses.replace(config, circuit=custom or config.circuit)
        definition = circuit_definition(config)
        net = read_net(net_file)
        bar.update()
        out = default_out(config, net_file)
        key = track_cache_key(net.sha256, definition, config)
        if not force and _cached(out, key):  # reading a cached track needs no write access
            log.debug("track %s is up to date", out)
            return out
        check_output_dir(out, OUTPUT_KIND, inputs=[net_file, config.circuits_file])

        circuit = make_circuit(net, definition) if definition is not None else None
        bar.update()
        if config.mode == "lanes":  # the ego's own side only (memphis_sumo.track.lanes)
            from memphis_sumo.track.lanes import lane_track_parts

            circuit, lanes, outlines = lane_track_parts(net, circuit)
        else:
            edges = circuit.edges if config.mode == "circuit" else None
            lanes, outlines = drivable_parts(net, edges)
        mask, transform = rasterise_parts(
            lanes, outlines, config.m_per_px, config.margin_m, pixel_cap(config.max_pixels)
        )
        if not mask.any():
            raise UserError(
                f"rasterise: no pixel of {net_file} is drivable at {config.m_per_px:g} m/px; "
                "choose a finer resolution"
            )
        bar.update()
        name = circuit.name if circuit is not None else net_file.name.split(".")[0]
        title = f"{name} ({config.mode} mode) on {net_file.name}"
        preview = render_preview(mask, transform, circuit, net, title, approximate)
        bar.update()
        doc = _track_document(config, net, net_file, circuit, transform, name, approximate)
        manifest = {
            "key": key,
            "format": TRACK_FORMAT,
            "net_file": str(net_file),
            "net_sha256": net.sha256,
            "circuit": definition,
            "mode": config.mode,
            "m_per_px": config.m_per_px,
            "margin_m": config.margin_m,
            "seconds": round(time.perf_counter() - started, 3),
        }
        with atomic_directory(out, OUTPUT_KIND) as tmp:
            Image.fromarray(mask).save(tmp / MASK_FILE)  # 1-bit PNG
            (tmp / TRACK_FILE).write_text(json.dumps(doc, indent=1) + "\n")
            preview.save(tmp / PREVIEW_FILE)
            (tmp / MANIFEST_FILE).write_text(json.dumps(manifest, indent=2) + "\n")
        bar.update()
    log.info("rasterised %s in %.2f s", out, time.perf_counter() - started)
    return out


def _track_document(config, net, net_file, circuit, transform, name, approximate) -> dict:
    doc: dict[str, Any] = {
        "format": TRACK_FORMAT,
        "name": name,
        "mode": config.mode,
        "approximate": approximate,
        "m_per_px": transform.m_per_px,
        "size_px": [transform.width_px, transform.height_px],
        "transform": transform.to_dict(),
        "georef": net.georef.to_dict(),
        "net": {"file": str(net_file), "sha256": net.sha256},
        "circuit": None,
    }
    if circuit is not None:
        cols, rows = transform.xy_to_px(circuit.centreline_m[:, 0], circuit.centreline_m[:, 1])
        doc["circuit"] = {
            **circuit.to_dict(),
            "length_px": circuit.length_m / transform.m_per_px,
            "s_m": circuit.s_m.round(4).tolist(),
            "centreline_px": np.stack([cols, rows], axis=1).round(3).tolist(),
        }
    return doc


def load_track_dir(directory: Path) -> Track:
    """Load a track directory written by `rasterise`; missing or bad files are a UserError."""
    from PIL import Image, UnidentifiedImageError

    directory = Path(directory)
    track_file, mask_file = directory / TRACK_FILE, directory / MASK_FILE
    for f in (track_file, mask_file):
        if not f.is_file():
            raise UserError(f"{f}: not found (run `memphis-sumo rasterise` first)")
    try:
        doc = json.loads(track_file.read_text())
        transform = GeoTransform.from_dict(doc["transform"])
        circuit = Circuit.from_dict(doc["circuit"]) if doc.get("circuit") else None
        georef = GeoReference.from_dict(doc["georef"]) if doc.get("georef") else None
        name, approximate, mode = str(doc["name"]), bool(doc["approximate"]), str(doc["mode"])
    except (ValueError, KeyError, TypeError) as exc:
        raise UserError(f"{track_file}: not a valid track file ({exc!r})") from None
    try:
        with Image.open(mask_file) as im:
            mask = np.array(im.convert("L")) > 0
    except (UnidentifiedImageError, OSError, Image.DecompressionBombError) as exc:
        raise UserError(f"{mask_file}: not a readable PNG ({exc})") from None
    if mask.shape != (transform.height_px, transform.width_px):
        raise UserError(
            f"{mask_file}: size {mask.shape[1]} x {mask.shape[0]} does not match {track_file} "
            f"({transform.width_px} x {transform.height_px})"
        )
    return Track(
        mask=mask,
        transform=transform,
        circuit=circuit,
        name=name,
        approximate=approximate,
        mode=mode,
        georef=georef,
        directory=directory,
    )


def ensure_track(config: RasteriseConfig | None = None) -> Track:
    """The track for `config` (default: embedded map, campus_loop, circuit mode, 0.5 m/px),
    building the network and rasterising only if missing or stale."""
    return load_track_dir(rasterise(config or RasteriseConfig()))
