"""`memphis-sumo fetch-osm` against a small Overpass stand-in on 127.0.0.1 started by the test:
good OSM, HTTP 500, a slow answer, an HTML page, an Overpass error remark, the wrong area."""

from __future__ import annotations

import os
import threading
import time
import urllib.parse
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

from memphis_sumo import paths
from memphis_sumo.cli import main
from memphis_sumo.sumo.fetch import BBox, overpass_query
from memphis_sumo.sumo.osm import inspect_osm

# inside the embedded map's bounds, so serving osm/uofm.osm.xml "covers" it
BBOX = "35.110,-89.950,35.125,-89.930"
OVERPASS_OSM = (
    '<?xml version="1.0" encoding="UTF-8"?>\n<osm version="0.6" generator="Overpass API">\n'
    '<note>test</note>\n<node id="1" lat="35.115" lon="-89.94"/>'
    '<node id="2" lat="35.116" lon="-89.935"/><way id="1"><nd ref="1"/><nd ref="2"/>'
    '<tag k="highway" v="residential"/></way>\n</osm>\n'
)
REMARK = (
    '<?xml version="1.0"?><osm version="0.6"><remark> runtime error: Query timed out in '
    '"query" at line 2 after 2 seconds. </remark></osm>'
)
ELSEWHERE = OVERPASS_OSM.replace('lat="35.11', 'lat="52.11')


class Handler(BaseHTTPRequestHandler):
    queries: list[str] = []

    def log_message(self, *args) -> None:  # keep test output quiet
        pass

    def _send(self, code: int, body: str, ctype: str = "application/osm3s+xml") -> None:
        data = body.encode()
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(data)))
        self.end_headers()
        try:
            self.wfile.write(data)
        except (BrokenPipeError, ConnectionResetError):  # the client gave up (timeout test)
            pass

    def _stream(self, piece: bytes, pause_s: float, limit_s: float) -> None:
        """An answer without Content-Length that keeps coming (at most `limit_s` seconds and
        64 MB, so a client without bounds sees its end instead of hanging or filling memory)."""
        self.send_response(200)
        self.send_header("Content-Type", "application/osm3s+xml")
        self.end_headers()
        self.wfile.write(b'<?xml version="1.0"?><osm version="0.6">\n')
        stop, sent = time.monotonic() + limit_s, 0
        try:
            while time.monotonic() < stop and sent < 64 << 20:
                sent += len(piece)
                self.wfile.write(piece)
                self.wfile.flush()
                time.sleep(pause_s)
        except (BrokenPipeError, ConnectionResetError):
            pass

    def do_POST(self) -> None:
        length = int(self.headers.get("Content-Length", 0))
        form = urllib.parse.parse_qs(self.rfile.read(length).decode())
        Handler.queries.append(form.get("data", [""])[0])
        if self.path == "/embedded":
            self._send(200, paths.DEFAULT_OSM.read_text())
        elif self.path == "/overpass":
            self._send(200, OVERPASS_OSM)
        elif self.path == "/500":
            self._send(500, "<html>Internal Server Error</html>", "text/html")
        elif self.path == "/slow":
            time.sleep(3)
            self._send(200, OVERPASS_OSM)
        elif self.path == "/html":
            self._send(200, "<!DOCTYPE html><html><body>rate limited</body></html>", "text/html")
        elif self.path == "/remark":
            self._send(200, REMARK)
        elif self.path == "/elsewhere":
            self._send(200, ELSEWHERE)
        elif self.path == "/endless":
            self._stream(b"<!-- " + b"x" * 65536 + b" -->\n", pause_s=0.0, limit_s=20)
        elif self.path == "/trickle":
            self._stream(b"<", pause_s=0.2, limit_s=10)
        else:
            self._send(404, "not found", "text/plain")


@pytest.fixture(scope="module")
def server() -> Iterator[str]:
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    httpd.daemon_threads = True
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}"
    httpd.shutdown()
    httpd.server_close()


def _one_line_error(capsys, code: int, *needles: str) -> None:
    captured = capsys.readouterr()
    assert code == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in captured.err, captured.err
    for needle in needles:
        assert needle in lines[0], lines[0]


def test_query_asks_for_highways_in_the_bbox() -> None:
    q = overpass_query(BBox(35.11, -89.95, 35.125, -89.93), timeout_s=25)
    assert "[out:xml][timeout:25]" in q
    assert 'way["highway"](35.1100000,-89.9500000,35.1250000,-89.9300000)' in q
    assert "out body;" in q and ">;" in q and "out skel qt;" in q


def test_fetch_good_answer_then_build_it(server: str, tmp_path: Path, capsys) -> None:
    out = tmp_path / "real.osm"
    code = main(["fetch-osm", "--bbox", BBOX, "--out", str(out), "--url", f"{server}/embedded"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert out.read_bytes() == paths.DEFAULT_OSM.read_bytes()  # it had <bounds>: unchanged
    assert "OpenStreetMap contributors" in captured.out and str(out) in captured.out
    assert "(35.1100000,-89.9500000,35.1250000,-89.9300000)" in Handler.queries[-1]
    # the fetched file is a buildable input
    net = tmp_path / "net"
    assert main(["build-network", "--osm", str(out), "--out", str(net), "--no-run",
                 "--duration", "300"]) == 0  # fmt: skip
    assert (net / "real.net.xml").is_file()


def test_overpass_answer_gets_bounds(server: str, tmp_path: Path, capsys) -> None:
    out = tmp_path / "o.osm"
    assert (
        main(["fetch-osm", "--bbox", BBOX, "--out", str(out), "--url", f"{server}/overpass"]) == 0
    )
    summary = inspect_osm(out)
    assert summary.bounds == pytest.approx((35.11, -89.95, 35.125, -89.93))
    assert summary.drivable_ways == 1


def test_never_overwrites_without_force(server: str, tmp_path: Path, capsys) -> None:
    out = tmp_path / "x.osm"
    out.write_text("precious")
    code = main(["fetch-osm", "--bbox", BBOX, "--out", str(out), "--url", f"{server}/overpass"])
    _one_line_error(capsys, code, str(out), "already exists", "--force")
    assert out.read_text() == "precious"
    argv = ["fetch-osm", "--bbox", BBOX, "--out", str(out), "--url", f"{server}/overpass"]
    assert main([*argv, "--force"]) == 0
    assert out.read_text().startswith("<?xml")


@pytest.mark.parametrize(
    ("path", "extra", "needles"),
    [
        ("/500", [], ["HTTP error 500"]),
        ("/slow", ["--timeout", "0.5"], ["timed out", "0.5 s"]),
        ("/html", [], ["not OSM XML", "<!DOCTYPE html>"]),
        ("/remark", [], ["Overpass reported an error", "Query timed out"]),
        ("/elsewhere", [], ["does not cover bbox"]),
        ("/missing", [], ["HTTP error 404"]),
    ],
)
def test_bad_answers(server: str, tmp_path: Path, capsys, path, extra, needles) -> None:
    out = tmp_path / "sub" / "out.osm"
    url = f"{server}{path}"
    code = main(["fetch-osm", "--bbox", BBOX, "--out", str(out), "--url", url, *extra])
    _one_line_error(capsys, code, url, *needles)
    assert not out.exists() and not out.parent.exists()


def test_download_size_is_capped(server: str, tmp_path: Path, capsys) -> None:
    out = tmp_path / "big.osm"
    url = f"{server}/endless"
    started = time.monotonic()
    code = main(["fetch-osm", "--bbox", BBOX, "--out", str(out), "--url", url, "--max-mb", "2"])
    _one_line_error(capsys, code, url, "larger than the limit of 2 MB", "--max-mb")
    assert time.monotonic() - started < 10
    assert not out.exists()


def test_timeout_is_total_not_per_read(server: str, tmp_path: Path, capsys) -> None:
    """One byte every 0.2 s never trips a per-read timeout of 1.5 s; the total one must."""
    out = tmp_path / "slow.osm"
    url = f"{server}/trickle"
    started = time.monotonic()
    code = main(["fetch-osm", "--bbox", BBOX, "--out", str(out), "--url", url, "--timeout", "1.5"])
    elapsed = time.monotonic() - started
    _one_line_error(capsys, code, url, "timed out", "1.5 s")
    assert elapsed < 4, elapsed
    assert not out.exists()


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf"])
def test_bad_max_mb(tmp_path: Path, capsys, value: str) -> None:
    out = tmp_path / "x.osm"
    code = main(["fetch-osm", "--bbox", BBOX, "--out", str(out), "--max-mb", value])
    _one_line_error(capsys, code, "--max-mb", "expected a number of megabytes > 0")


def test_out_must_be_a_regular_file(tmp_path: Path, capsys) -> None:
    fifo = tmp_path / "pipe.osm"
    os.mkfifo(fifo)
    code = main(["fetch-osm", "--bbox", BBOX, "--out", str(fifo), "--force"])
    _one_line_error(capsys, code, str(fifo), "not a regular file")
    under_file = tmp_path / "file.txt"
    under_file.write_text("keep")
    code = main(["fetch-osm", "--bbox", BBOX, "--out", str(under_file / "x.osm")])
    _one_line_error(capsys, code, "is not a directory")
    assert under_file.read_text() == "keep"


def test_unreachable_server(tmp_path: Path, capsys) -> None:
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "o.osm"
    url = f"http://127.0.0.1:{port}/api"
    code = main(["fetch-osm", "--bbox", BBOX, "--out", str(out), "--url", url, "--timeout", "5"])
    _one_line_error(capsys, code, url, "cannot reach")
    assert not out.exists()


@pytest.mark.parametrize(
    ("bbox", "needle"),
    [
        ("35.2,-89.95,35.1,-89.93", "south=35.2 must be less than north=35.1"),
        ("35.1,-89.93,35.2,-89.95", "west=-89.93 must be less than east=-89.95"),
        ("-91,-89.95,35.1,-89.93", "south=-91 is outside [-90, 90]"),
        ("35.1,-89.95,95,-89.93", "north=95 is outside [-90, 90]"),
        ("35.1,-181,35.2,-89.93", "west=-181 is outside [-180, 180]"),
        ("35.1,-89.95,35.2,180.5", "east=180.5 is outside [-180, 180]"),
        ("35.1,-89.95,35.2", "expected S,W,N,E"),
        ("a,b,c,d", "expected S,W,N,E"),
    ],
)
def test_bad_bbox(tmp_path: Path, capsys, bbox: str, needle: str) -> None:
    out = tmp_path / "o.osm"
    # --bbox=VALUE: argparse would read a value starting with '-' as an option
    code = main(["fetch-osm", f"--bbox={bbox}", "--out", str(out), "--url", "http://127.0.0.1:9/"])
    _one_line_error(capsys, code, "--bbox", bbox, needle)
    assert not out.exists()


def test_bad_url_scheme(tmp_path: Path, capsys) -> None:
    code = main(["fetch-osm", "--bbox", BBOX, "--out", str(tmp_path / "o"), "--url", "file:///etc"])
    _one_line_error(capsys, code, "file:///etc", "http://")
