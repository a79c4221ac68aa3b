"""Download a real OSM extract for a bounding box from an Overpass-compatible API.

Standard library only (urllib). The answer is checked before anything is written: it must be OSM
XML (not an HTML error page or an Overpass error remark) with data inside the bbox. The file is
written atomically and never overwrites an existing one unless asked to.
"""

from __future__ import annotations

import logging
import math
import time
import urllib.error
import urllib.parse
import urllib.request
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from memphis_sumo.atomic import atomic_write_bytes
from memphis_sumo.errors import UserError

log = logging.getLogger(__name__)

DEFAULT_URL = "https://overpass-api.de/api/interpreter"
DEFAULT_TIMEOUT_S = 180.0
USER_AGENT = "memphis-sumo-fetch-osm/0.1 (Python urllib)"
CHUNK_BYTES = 1 << 16


@dataclass(frozen=True)
class BBox:
    """A WGS84 bounding box in degrees, in Overpass order (south, west, north, east)."""

    south: float
    west: float
    north: float
    east: float

    def validate(self) -> None:
        """Raise ValueError describing the first problem."""
        values = (self.south, self.west, self.north, self.east)
        if not all(math.isfinite(v) for v in values):
            raise ValueError("coordinates must be finite numbers")
        for name in ("south", "north"):
            v = getattr(self, name)
            if not -90.0 <= v <= 90.0:
                raise ValueError(f"{name}={v:g} is outside [-90, 90]")
        for name in ("west", "east"):
            v = getattr(self, name)
            if not -180.0 <= v <= 180.0:
                raise ValueError(f"{name}={v:g} is outside [-180, 180]")
        if self.south >= self.north:
            raise ValueError(f"south={self.south:g} must be less than north={self.north:g}")
        if self.west >= self.east:
            raise ValueError(f"west={self.west:g} must be less than east={self.east:g}")

    def overpass(self) -> str:
        return f"{self.south:.7f},{self.west:.7f},{self.north:.7f},{self.east:.7f}"

    def contains(self, lat: float, lon: float) -> bool:
        return self.south <= lat <= self.north and self.west <= lon <= self.east


def parse_bbox(text: str) -> BBox:
    """'S,W,N,E' in degrees -> BBox; UserError naming the value otherwise."""
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) != 4:
        raise UserError(f"--bbox {text!r}: expected S,W,N,E (four numbers in degrees)")
    try:
        bbox = BBox(*(float(p) for p in parts))
    except ValueError:
        raise UserError(f"--bbox {text!r}: expected S,W,N,E (four numbers in degrees)") from None
    try:
        bbox.validate()
    except ValueError as exc:
        raise UserError(f"--bbox {text!r}: {exc}") from None
    return bbox


def overpass_query(bbox: BBox, timeout_s: float = DEFAULT_TIMEOUT_S) -> str:
    """Overpass QL for every highway way in the bbox with its nodes, as OSM XML."""
    return (
        f"[out:xml][timeout:{max(1, math.ceil(timeout_s))}];\n"
        f'(way["highway"]({bbox.overpass()}););\n'
        "out body;\n"
        ">;\n"
        "out skel qt;\n"
    )


@dataclass(frozen=True)
class FetchResult:
    """What fetch_osm wrote."""

    path: Path
    url: str
    bytes: int
    nodes: int
    ways: int
    nodes_inside: int
    seconds: float


def _download(url: str, body: bytes, timeout_s: float, progress: bool) -> bytes:
    from tqdm import tqdm

    request = urllib.request.Request(
        url,
        data=body,
        headers={
            "User-Agent": USER_AGENT,
            "Content-Type": "application/x-www-form-urlencoded",
        },
        method="POST",
    )
    deadline = time.monotonic() + timeout_s
    timed_out = f"{url}: no complete answer within {timeout_s:g} s (timed out; try --timeout)"
    try:
        with urllib.request.urlopen(request, timeout=timeout_s) as response:
            total = response.headers.get("Content-Length")
            chunks = []
            with tqdm(
                total=int(total) if total and total.isdigit() else None,
                unit="B",
                unit_scale=True,
                desc="download",
                disable=None if progress else True,
                leave=False,
            ) as bar:
                while True:
                    if time.monotonic() > deadline:
                        raise UserError(timed_out)
                    chunk = response.read(CHUNK_BYTES)
                    if not chunk:
                        break
                    chunks.append(chunk)
                    bar.update(len(chunk))
            return b"".join(chunks)
    except urllib.error.HTTPError as exc:
        raise UserError(f"{url}: HTTP error {exc.code} {exc.reason}".rstrip()) from None
    except urllib.error.URLError as exc:
        if isinstance(exc.reason, TimeoutError):
            raise UserError(timed_out) from None
        raise UserError(f"{url}: cannot reach the server ({exc.reason})") from None
    except TimeoutError:
        raise UserError(timed_out) from None
    except (ConnectionError, OSError) as exc:
        raise UserError(f"{url}: connection failed ({exc})") from None


def check_answer(data: bytes, bbox: BBox, url: str) -> tuple[int, int, int]:
    """UserError unless `data` is OSM XML with nodes inside `bbox`; returns (nodes, ways,
    nodes inside the bbox)."""
    head = data[:80].decode("utf-8", "replace").strip().replace("\n", " ")
    try:
        root = ET.fromstring(data)
    except ET.ParseError:
        raise UserError(f"{url}: the answer is not OSM XML (it starts with {head!r})") from None
    if root.tag != "osm":
        raise UserError(
            f"{url}: the answer is not OSM XML (root element <{root.tag}>; it starts with {head!r})"
        )
    for remark in root.iter("remark"):  # Overpass reports runtime errors (timeouts) this way
        text = " ".join((remark.text or "").split())
        if "error" in text.lower():
            raise UserError(f"{url}: Overpass reported an error: {text[:200]}")
    nodes = inside = 0
    for node in root.iter("node"):
        nodes += 1
        try:
            if bbox.contains(float(node.get("lat", "nan")), float(node.get("lon", "nan"))):
                inside += 1
        except ValueError:
            continue
    ways = len(root.findall("way"))
    if inside == 0:
        raise UserError(
            f"{url}: the answer does not cover bbox {bbox.overpass()} "
            f"({nodes} nodes, none inside; no roads there?)"
        )
    return nodes, ways, inside


def _with_bounds(data: bytes, bbox: BBox) -> bytes:
    """Add a <bounds> of the requested bbox after the <osm> start tag if the answer has none."""
    if b"<bounds" in data[:4096]:
        return data
    start = data.find(b"<osm")
    end = data.find(b">", start)
    if start < 0 or end < 0 or data[end - 1 : end] == b"/":
        return data
    bounds = (
        f'\n  <bounds minlat="{bbox.south:.7f}" minlon="{bbox.west:.7f}" '
        f'maxlat="{bbox.north:.7f}" maxlon="{bbox.east:.7f}"/>'
    ).encode()
    return data[: end + 1] + bounds + data[end + 1 :]


def fetch_osm(
    bbox: BBox,
    out: Path,
    url: str = DEFAULT_URL,
    force: bool = False,
    timeout_s: float = DEFAULT_TIMEOUT_S,
    progress: bool = True,
) -> FetchResult:
    """Download the highways in `bbox` from the Overpass API at `url` into `out` (OSM XML)."""
    try:
        bbox.validate()
    except ValueError as exc:
        raise UserError(f"bbox {bbox.overpass()}: {exc}") from None
    if not (timeout_s > 0 and math.isfinite(timeout_s)):
        raise UserError(f"--timeout {timeout_s:g}: expected a number of seconds > 0")
    scheme = urllib.parse.urlparse(url).scheme
    if scheme not in ("http", "https"):
        raise UserError(f"--url {url!r}: expected an http:// or https:// Overpass API URL")
    out = Path(out)
    if out.is_dir():
        raise UserError(f"{out}: is a directory; expected a file path for the OSM XML")
    if out.exists() and not force:
        raise UserError(f"{out}: already exists; use --force to overwrite it")
    query = overpass_query(bbox, timeout_s)
    log.info("POST %s\n%s", url, query)
    t0 = time.perf_counter()
    data = _download(url, urllib.parse.urlencode({"data": query}).encode(), timeout_s, progress)
    nodes, ways, inside = check_answer(data, bbox, url)
    data = _with_bounds(data, bbox)
    atomic_write_bytes(out, data)
    return FetchResult(
        path=out,
        url=url,
        bytes=len(data),
        nodes=nodes,
        ways=ways,
        nodes_inside=inside,
        seconds=time.perf_counter() - t0,
    )
