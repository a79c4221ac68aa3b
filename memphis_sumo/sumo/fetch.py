"""Download a real OSM extract for a bounding box from an Overpass-compatible API.

Standard library only (urllib). The answer is checked before anything is written: it must be OSM
XML (not an HTML error page or an Overpass error remark) with data inside the bbox. The file is
written atomically and never overwrites an existing one unless asked to. The download is bounded
in total time (`timeout_s`, not per read) and in size (`max_mb`).
"""

from __future__ import annotations

import http.client
import logging
import math
import threading
import time
import urllib.error
import urllib.parse
import urllib.request
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from memphis_sumo.atomic import atomic_write_bytes
from memphis_sumo.errors import UserError
from memphis_sumo.outputs import check_output_file

log = logging.getLogger(__name__)

DEFAULT_URL = "https://overpass-api.de/api/interpreter"
DEFAULT_TIMEOUT_S = 180.0
USER_AGENT = "memphis-sumo-fetch-osm/0.1 (Python urllib)"
CHUNK_BYTES = 1 << 16
# The answer is held in memory and parsed as a whole (several times its size), so it is capped.
DEFAULT_MAX_MB = 512.0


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


def _download(url: str, body: bytes, timeout_s: float, progress: bool, max_bytes: int) -> bytes:
    """POST `body` and read the answer, bounded in total time and size.

    The transfer runs in a daemon thread the caller waits for at most `timeout_s`: urllib's
    timeout is per socket operation, so a server trickling one byte at a time would otherwise
    never time out. The reader also stops past `max_bytes` (an endless answer)."""
    result: dict[str, object] = {}
    cancel = threading.Event()
    deadline = time.monotonic() + timeout_s
    worker = threading.Thread(
        target=_transfer,
        args=(url, body, timeout_s, progress, max_bytes, deadline, cancel, result),
        name="fetch-osm-download",
        daemon=True,
    )
    worker.start()
    worker.join(timeout_s + 0.5)  # the reader checks the deadline itself; this is the backstop
    if worker.is_alive():
        cancel.set()
        raise UserError(
            f"{url}: no complete answer within {timeout_s:g} s (timed out; try --timeout)"
        )
    if "error" in result:
        raise result["error"]  # type: ignore[misc]
    return result["data"]  # type: ignore[return-value]


def _transfer(
    url: str,
    body: bytes,
    timeout_s: float,
    progress: bool,
    max_bytes: int,
    deadline: float,
    cancel: threading.Event,
    result: dict[str, object],
) -> None:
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
    timed_out = f"{url}: no complete answer within {timeout_s:g} s (timed out; try --timeout)"
    too_big = (
        f"{url}: the answer is larger than the limit of {max_bytes / 1e6:g} MB "
        "(a smaller --bbox, or a larger --max-mb)"
    )
    try:
        with urllib.request.urlopen(request, timeout=timeout_s) as response:
            total = response.headers.get("Content-Length")
            if total and total.isdigit() and int(total) > max_bytes:
                raise UserError(too_big)
            chunks, size = [], 0
            with tqdm(
                total=int(total) if total and total.isdigit() else None,
                unit="B",
                unit_scale=True,
                desc="download",
                disable=None if progress else True,
                leave=False,
            ) as bar:
                while True:
                    if cancel.is_set() or time.monotonic() > deadline:
                        raise UserError(timed_out)
                    chunk = response.read1(CHUNK_BYTES)  # what has arrived, not a full chunk
                    if not chunk:
                        break
                    size += len(chunk)
                    if size > max_bytes:
                        raise UserError(too_big)
                    chunks.append(chunk)
                    bar.update(len(chunk))
            result["data"] = b"".join(chunks)
    except UserError as exc:
        result["error"] = exc
    except urllib.error.HTTPError as exc:
        result["error"] = UserError(f"{url}: HTTP error {exc.code} {exc.reason}".rstrip())
    except urllib.error.URLError as exc:
        if isinstance(exc.reason, TimeoutError):
            result["error"] = UserError(timed_out)
        else:
            result["error"] = UserError(f"{url}: cannot reach the server ({exc.reason})")
    except TimeoutError:
        result["error"] = UserError(timed_out)
    except (ConnectionError, OSError, http.client.HTTPException) as exc:
        result["error"] = UserError(f"{url}: connection failed ({exc})")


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
    max_mb: float = DEFAULT_MAX_MB,
) -> FetchResult:
    """Download the highways in `bbox` from the Overpass API at `url` into `out` (OSM XML),
    within `timeout_s` seconds in total and `max_mb` megabytes."""
    try:
        bbox.validate()
    except ValueError as exc:
        raise UserError(f"bbox {bbox.overpass()}: {exc}") from None
    if not (timeout_s > 0 and math.isfinite(timeout_s)):
        raise UserError(f"--timeout {timeout_s:g}: expected a number of seconds > 0")
    if not (max_mb > 0 and math.isfinite(max_mb)):
        raise UserError(f"--max-mb {max_mb:g}: expected a number of megabytes > 0")
    scheme = urllib.parse.urlparse(url).scheme
    if scheme not in ("http", "https"):
        raise UserError(f"--url {url!r}: expected an http:// or https:// Overpass API URL")
    out = Path(out)
    check_output_file(out, "--out")
    if out.exists() and not force:
        raise UserError(f"{out}: already exists; use --force to overwrite it")
    query = overpass_query(bbox, timeout_s)
    log.info("POST %s\n%s", url, query)
    t0 = time.perf_counter()
    body = urllib.parse.urlencode({"data": query}).encode()
    data = _download(url, body, timeout_s, progress, int(max_mb * 1e6))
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
