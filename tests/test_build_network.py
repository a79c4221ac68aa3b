"""The OSM -> SUMO build with real SUMO tools: outputs, manifest, caching, determinism, the
headless run, and a real OSM file shipped with SUMO."""

from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import pytest

from memphis_sumo import paths
from memphis_sumo.cli import main
from memphis_sumo.errors import UserError
from memphis_sumo.sumo import locate
from memphis_sumo.sumo.build import (
    BuildConfig,
    NetworkBuild,
    build_network,
    file_sha256,
    routes_digest,
    run_headless,
)

# Short traffic for the builds a test makes itself (the embedded 1 h build is the fixture's).
SHORT = {"duration_s": 300.0, "vehicles_per_hour": 1200.0}


def test_embedded_build_files_and_manifest(uofm_network: NetworkBuild) -> None:
    build = uofm_network
    assert build.directory == paths.DEFAULT_NETWORK_DIR
    for f in (build.net_file, build.routes_file, build.sumocfg_file, build.manifest_file):
        assert f.is_file() and f.stat().st_size > 0
    assert build.net_file.name == "uofm.net.xml" and build.routes_file.name == "uofm.rou.xml"
    m = build.manifest
    assert m["input"]["sha256"] == file_sha256(paths.DEFAULT_OSM)
    assert m["sumo"]["version"] == locate.sumo_version() and "1." in m["sumo"]["version"]
    stages = [c["stage"] for c in m["commands"] if "failed" not in c]
    assert stages == ["netconvert", "randomTrips", "duarouter"]
    netconvert = m["commands"][0]["argv"]
    for opt in ("--junctions.join", "--tls.guess", "--output.street-names", "--type-files"):
        assert opt in netconvert
    assert any(a.endswith("osmNetconvert.typ.xml") for a in netconvert)
    randomtrips = next(c["argv"] for c in m["commands"] if c["stage"] == "randomTrips")
    assert "--validate" in randomtrips and randomtrips[randomtrips.index("--seed") + 1] == "42"
    assert randomtrips[randomtrips.index("--period") + 1] == "2.4"
    counts = m["counts"]
    assert counts["edges"] > 20 and counts["junctions"] > 10 and counts["lanes"] >= counts["edges"]
    assert counts["traffic_lights"] >= 1
    assert counts["trips_requested"] == 1500
    assert 1000 <= counts["trips_valid"] <= counts["trips_requested"]
    # the counts are the net's, not made up
    root = ET.parse(build.net_file).getroot()
    edges = [e for e in root.iter("edge") if e.get("function") != "internal"]
    assert len(edges) == counts["edges"]
    assert any(e.get("name") == "Central Avenue" for e in edges), "street names kept"
    assert len(ET.parse(build.routes_file).getroot().findall("vehicle")) == counts["trips_valid"]


def test_speeds_follow_mph_tags(uofm_network: NetworkBuild) -> None:
    root = ET.parse(uofm_network.net_file).getroot()
    speeds = {
        e.get("name"): float(e.find("lane").get("speed"))
        for e in root.iter("edge")
        if e.get("function") != "internal" and e.get("name")
    }
    assert speeds["Poplar Avenue"] == pytest.approx(40 * 0.44704, abs=0.01)
    assert speeds["Walker Avenue"] == pytest.approx(25 * 0.44704, abs=0.01)


def test_sumocfg_runs_the_build(uofm_network: NetworkBuild) -> None:
    root = ET.parse(uofm_network.sumocfg_file).getroot()
    assert root.find("input/net-file").get("value") == uofm_network.net_file.name
    assert root.find("input/route-files").get("value") == uofm_network.routes_file.name
    assert float(root.find("time/begin").get("value")) == 0
    assert float(root.find("time/end").get("value")) == 3600


def test_ensure_network_reuses_the_build(uofm_network: NetworkBuild) -> None:
    from memphis_sumo.sumo.build import ensure_network

    before = uofm_network.manifest_file.stat().st_mtime_ns
    again = ensure_network()
    assert again.manifest["cache_key"] == uofm_network.manifest["cache_key"]
    assert again.manifest_file.stat().st_mtime_ns == before


def test_load_rejects_a_directory_that_is_not_a_build(tmp_path: Path) -> None:
    with pytest.raises(UserError, match="not a network build"):
        NetworkBuild.load(tmp_path)


def test_cache_force_and_option_changes(tmp_path: Path) -> None:
    config = BuildConfig(out=tmp_path / "net", seed=3, **SHORT)
    first = build_network(config, progress=False)
    marker = first.directory / "marker"
    marker.write_text("kept while the build is reused")
    assert build_network(config, progress=False).manifest == first.manifest
    assert marker.exists(), "an up-to-date build is not rebuilt"
    other = build_network(replace(config, vehicles_per_hour=600.0), progress=False)
    assert not marker.exists(), "changed options rebuild (atomically replacing the directory)"
    assert other.manifest["counts"]["trips_requested"] == 50
    marker.write_text("x")
    build_network(replace(config, vehicles_per_hour=600.0), force=True, progress=False)
    assert not marker.exists(), "--force rebuilds"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "no temp dirs left"


def test_same_seed_same_routes(tmp_path: Path) -> None:
    a = build_network(BuildConfig(out=tmp_path / "a", seed=11, **SHORT), progress=False)
    b = build_network(BuildConfig(out=tmp_path / "b", seed=11, **SHORT), progress=False)
    c = build_network(BuildConfig(out=tmp_path / "c", seed=12, **SHORT), progress=False)
    assert routes_digest(a.routes_file) == routes_digest(b.routes_file)
    assert a.manifest["routes_sha256"] == routes_digest(a.routes_file)
    assert routes_digest(a.routes_file) != routes_digest(c.routes_file)


def test_headless_run_reports_what_happened(tmp_path: Path) -> None:
    build = build_network(BuildConfig(out=tmp_path / "net", seed=5, **SHORT), progress=False)
    stats = run_headless(build)
    assert stats["sim_time_s"] == pytest.approx(300.0)
    assert stats["loaded"] == build.manifest["counts"]["trips_valid"]
    assert stats["inserted"] + stats["waiting"] == stats["loaded"]
    assert stats["arrived"] + stats["running"] <= stats["inserted"]
    assert stats["arrived"] > 0 and stats["errors"] == 0
    assert stats["real_time_factor"] > 1


def _summary_numbers(out: str) -> dict[str, int]:
    match = re.search(
        r"(\d+) inserted, (\d+) arrived, (\d+) still running, (\d+) waiting to enter, "
        r"(\d+) teleported, (\d+) collisions",
        out,
    )
    assert match, out
    keys = ("inserted", "arrived", "running", "waiting", "teleported", "collisions")
    return dict(zip(keys, map(int, match.groups()), strict=True))


def test_cli_embedded_map_one_hour(uofm_network: NetworkBuild, capsys) -> None:
    assert main(["build-network"]) == 0
    captured = capsys.readouterr()
    assert "up to date, reused" in captured.out  # the fixture built it
    numbers = _summary_numbers(captured.out)
    assert numbers["inserted"] >= 1000
    assert numbers["teleported"] <= numbers["inserted"] // 100
    assert "3600 s simulated" in captured.out and " 0 errors" in captured.out
    assert str(uofm_network.sumocfg_file) in captured.out


def test_cli_builds_real_osm_from_sumo(tmp_path: Path, capsys) -> None:
    osm = locate.sumo_home() / "tools" / "game" / "racing" / "spreewaldring.osm"
    assert osm.is_file(), "the eclipse-sumo wheel ships this OSM file"
    out = tmp_path / "spree"
    argv = ["build-network", "--osm", str(osm), "--out", str(out), "--duration", "600"]
    assert main(argv) == 0
    captured = capsys.readouterr()
    build = NetworkBuild.load(out)
    assert build.net_file.name == "spreewaldring.net.xml"
    assert build.manifest["input"]["sha256"] == file_sha256(osm)
    assert build.manifest["counts"]["edges"] >= 1 and build.manifest["counts"]["trips_valid"] > 0
    assert _summary_numbers(captured.out)["inserted"] > 0


def test_cli_no_run_and_period(tmp_path: Path, capsys) -> None:
    out = tmp_path / "p"
    argv = ["build-network", "--out", str(out), "--period", "4", "--duration", "400", "--no-run"]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert "headless run" not in captured.out
    manifest = json.loads((out / "build.json").read_text())
    assert manifest["config"]["vehicles_per_hour"] == 900.0
    assert manifest["counts"]["trips_requested"] == 100
