"""The rasterise stage and command: outputs, caching, load_track_dir, bad input (exit 2)."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from memphis_sumo.cli import main
from memphis_sumo.errors import UserError
from memphis_sumo.sumo.locate import sumo_home
from memphis_sumo.track.build import (
    RasteriseConfig,
    ensure_track,
    load_track_dir,
    rasterise,
)
from memphis_sumo.track.preview import APPROXIMATE_CAPTION

A10KW = sumo_home() / "tools" / "game" / "A10KW" / "osm.net.xml"


def test_default_track(uofm_network):
    track = ensure_track()
    assert track.name == "campus_loop" and track.approximate and track.mode == "circuit"
    assert track.directory == uofm_network.directory / "tracks" / "campus_loop-circuit-0.5m"
    assert track.mask.shape == (track.transform.height_px, track.transform.width_px)
    assert track.transform.m_per_px == 0.5 and track.mask.dtype == bool
    assert 2500 < track.circuit.length_m < 3400
    # the circuit's pixels (as B2's kernels see them) are on the mask
    cols, rows, s_px = track.circuit_px()
    assert track.mask[rows.astype(int), cols.astype(int)].all()
    assert np.isclose(s_px[-1] * 0.5, track.circuit.length_m)
    doc = json.loads((track.directory / "track.json").read_text())
    assert doc["size_px"] == [track.transform.width_px, track.transform.height_px]
    assert doc["circuit"]["length_m"] == pytest.approx(track.circuit.length_m)
    assert len(doc["circuit"]["centreline_px"]) == len(doc["circuit"]["centreline_m"])
    assert "utm" in doc["georef"]["proj_parameter"]
    from PIL import Image

    with Image.open(track.directory / "preview.png") as im:
        assert im.width > 400 and im.height > 400
    assert "hand-digitised" in APPROXIMATE_CAPTION


def test_any_build_of_the_embedded_map_is_labelled_approximate(tmp_path):
    # a scenario's own build (other traffic options, other directory) is still the embedded map
    from memphis_sumo.sumo.build import BuildConfig, build_network

    build = build_network(
        BuildConfig(out=tmp_path / "net", vehicles_per_hour=100.0), progress=False
    )
    out = tmp_path / "track"
    track = load_track_dir(rasterise(RasteriseConfig(net=build.net_file, m_per_px=1.0, out=out)))
    assert track.approximate


def test_network_mode_on_shipped_net_cached(tmp_path):
    out = tmp_path / "a10kw"
    config = RasteriseConfig(net=A10KW, circuit=None, mode="network", m_per_px=1.0, out=out)
    assert rasterise(config) == out
    track = load_track_dir(out)
    assert track.circuit is None and not track.approximate and track.mode == "network"
    assert 0.005 < track.mask.mean() < 0.3
    stamp = (out / "mask.png").stat().st_mtime_ns
    rasterise(config)  # up to date: reused
    assert (out / "mask.png").stat().st_mtime_ns == stamp
    rasterise(config, force=True)
    assert (out / "mask.png").stat().st_mtime_ns != stamp
    # a different resolution is a different key
    rasterise(RasteriseConfig(net=A10KW, circuit=None, mode="network", m_per_px=2.0, out=out))
    assert load_track_dir(out).transform.m_per_px == 2.0


def test_circuit_mode_on_shipped_net(tmp_path):
    """Any SUMO net: a loop through two far-apart edges of A10KW, as x/y via points."""
    from memphis_sumo.track.circuit import _dijkstra, _successors
    from memphis_sumo.track.netdata import read_net

    net = read_net(A10KW)
    succ = _successors(net)
    roads = sorted((e for e in net.road_edges() if e.length_m > 80), key=lambda e: e.id)
    start = goal = None
    for start in roads:  # the first edge with a loop of a few hundred metres through it
        there, _ = _dijkstra(net, succ, start.id)
        far = [e for e in roads if 300 < there.get(e.id, 0) < 3000][:10]
        goal = next((e for e in far if start.id in _dijkstra(net, succ, e.id)[0]), None)
        if goal is not None:
            break
    assert goal is not None
    via = tuple(tuple(e.lanes[0].shape_m[:2].mean(axis=0)) for e in (start, goal))
    out = tmp_path / "t"
    config = RasteriseConfig(net=A10KW, circuit="a10kw_loop", via_xy=via, m_per_px=0.5, out=out)
    track = load_track_dir(rasterise(config))
    assert track.circuit.edges[0] in (start.id, goal.id) or start.id in track.circuit.edges
    assert goal.id in track.circuit.edges and track.circuit.length_m > 200
    s = np.arange(0, track.circuit.length_m, 1.0)
    pose = track.circuit.pose_at(s)
    col, row = track.transform.xy_to_px(pose[:, 0], pose[:, 1])
    assert track.mask[row.astype(int), col.astype(int)].mean() > 0.99
    with pytest.raises(UserError, match="at least 2 edges"):
        rasterise(RasteriseConfig(net=A10KW, circuit="x", edges=(start.id,), out=tmp_path / "u"))
    assert not (tmp_path / "u").exists()


def run_cli(capsys, *argv: str) -> tuple[int, str]:
    code = main(["rasterise", *argv])
    err = capsys.readouterr().err
    lines = [line for line in err.replace("\r", "\n").splitlines() if "error" in line]
    return code, "\n".join(lines)


def test_cli_default(capsys, uofm_network):
    assert main(["rasterise"]) == 0
    out = capsys.readouterr().out
    assert "campus_loop-circuit-0.5m" in out and "circuit: campus_loop" in out and "time:" in out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--net", "{tmp}/missing.net.xml"], "net file not found"),
        (["--net", "{tmp}/routes.xml"], "not a SUMO net"),
        (["--resolution", "0"], "--resolution 0: expected metres per pixel > 0"),
        (["--resolution", "-2"], "--resolution -2: expected"),
        (["--resolution", "0.001"], "resolution 0.001 m/px: the raster would be"),
        (["--via", "35.2,-89.9;35.1224,-89.9332"], "via point lat,lon 35.20000,-89.90000: off"),
        (["--via", "35.1224"], "--via"),
        (["--edges", "nope,nada"], "edge 'nope'"),
        (["--circuit", "nowhere"], "circuit 'nowhere': not defined"),
    ],
)
def test_cli_bad_input(capsys, tmp_path, uofm_network, argv, message):
    (tmp_path / "routes.xml").write_text("<routes/>\n")
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    out = tmp_path / "out"
    code, err = run_cli(capsys, *argv, "--out", str(out))
    assert code == 2
    assert len(err.splitlines()) == 1 and message in err, err
    assert not out.exists()
    assert sorted(os.listdir(tmp_path)) == ["routes.xml"]


def test_load_track_bad_files(tmp_path):
    with pytest.raises(UserError, match="track.json: not found"):
        load_track_dir(tmp_path)
    out = tmp_path / "t"
    rasterise(RasteriseConfig(net=A10KW, circuit=None, mode="network", m_per_px=2.0, out=out))
    (out / "track.json").write_text("{not json")
    with pytest.raises(UserError, match="not a valid track file"):
        load_track_dir(out)
    rasterise(
        RasteriseConfig(net=A10KW, circuit=None, mode="network", m_per_px=2.0, out=out),
        force=True,
    )
    (out / "mask.png").write_bytes(b"garbage")
    with pytest.raises(UserError, match="mask.png: not a readable PNG"):
        load_track_dir(out)
