"""A hostile but fair user: every command gets a table of bad values for each of its numeric and
path options. Each must fail before any work with exit status 2 and one line on stderr that
names the option (or file and field) and the value: no traceback, nothing written."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from memphis_sumo.cli import main

BBOX = "35.110,-89.950,35.125,-89.930"
SCENARIO_FIELD = {  # scenario files with one bad field each: (table, key, value)
    "warmup-nan": ("traffic", "warmup_s", "nan"),
    "warmup-inf": ("traffic", "warmup_s", "inf"),
    "speed-inf": ("env", "speed_mps", "inf"),
    "reward-nan": ("env", "reward_step", "nan"),
    "range-inf": ("env", "max_range_px", "inf"),
    "vph-inf": ("network", "vehicles_per_hour", "inf"),
    "resolution-nan": ("track", "m_per_px", "nan"),
}

# (argv with {tmp} for the test's directory, the strings the error line must contain)
CASES: dict[str, tuple[list[str], tuple[str, ...]]] = {
    # build-network
    "build/osm-missing": (
        ["build-network", "--osm", "{tmp}/no.osm"],
        ("{tmp}/no.osm", "not found"),
    ),
    "build/osm-dir": (["build-network", "--osm", "{tmp}/dir"], ("{tmp}/dir", "directory")),
    "build/osm-fifo": (["build-network", "--osm", "{tmp}/fifo"], ("{tmp}/fifo", "FIFO")),
    "build/osm-dev-zero": (["build-network", "--osm", "/dev/zero"], ("/dev/zero", "device")),
    "build/osm-nan-coordinate": (["build-network", "--osm", "{tmp}/nan.osm"], ("lat=nan",)),
    "build/osm-outlier": (
        ["build-network", "--osm", "{tmp}/outlier.osm"],
        ("lat=89.9999999", "UTM zone"),
    ),
    "build/out-file": (["build-network", "--out", "{tmp}/file.txt"], ("--out", "not a directory")),
    "build/name": (["build-network", "--name", "a/b"], ("'a/b'",)),
    "build/vph-negative": (
        ["build-network", "--vehicles-per-hour", "-5"],
        ("--vehicles-per-hour",),
    ),
    "build/vph-inf": (
        ["build-network", "--vehicles-per-hour", "inf"],
        ("--vehicles-per-hour inf",),
    ),
    "build/vph-huge": (
        ["build-network", "--vehicles-per-hour", "1e9"],
        ("--vehicles-per-hour 1e+09",),
    ),
    "build/period-tiny": (["build-network", "--period", "1e-9"], ("--period 1e-09",)),
    "build/duration-nan": (["build-network", "--duration", "nan"], ("--duration nan",)),
    "build/trips-over-limit": (
        ["build-network", "--vehicles-per-hour", "3000", "--duration", "1e7"],
        ("trips, over the limit of 1000000",),
    ),
    "build/seed-negative": (["build-network", "--seed", "-1"], ("--seed -1",)),
    "build/seed-huge": (["build-network", "--seed", str(2**31)], ("--seed 2147483648",)),
    # fetch-osm
    "fetch/bbox-nan": (["fetch-osm", "--bbox", "nan,1,2,3", "--out", "{tmp}/x.osm"], ("--bbox",)),
    "fetch/bbox-order": (["fetch-osm", "--bbox", "3,1,2,4", "--out", "{tmp}/x.osm"], ("south=3",)),
    "fetch/timeout-nan": (
        ["fetch-osm", "--bbox", BBOX, "--out", "{tmp}/x.osm", "--timeout", "nan"],
        ("--timeout nan",),
    ),
    "fetch/timeout-inf": (
        ["fetch-osm", "--bbox", BBOX, "--out", "{tmp}/x.osm", "--timeout", "inf"],
        ("--timeout inf",),
    ),
    "fetch/max-mb-zero": (
        ["fetch-osm", "--bbox", BBOX, "--out", "{tmp}/x.osm", "--max-mb", "0"],
        ("--max-mb 0",),
    ),
    "fetch/url": (
        ["fetch-osm", "--bbox", BBOX, "--out", "{tmp}/x.osm", "--url", "ftp://x"],
        ("--url",),
    ),
    "fetch/out-dir": (
        ["fetch-osm", "--bbox", BBOX, "--out", "{tmp}/dir"],
        ("{tmp}/dir", "directory"),
    ),
    "fetch/out-dev-zero": (
        ["fetch-osm", "--bbox", BBOX, "--out", "/dev/zero", "--force"],
        ("/dev/zero", "not a regular file"),
    ),
    # rasterise
    "rasterise/resolution-nan": (["rasterise", "--resolution", "nan"], ("--resolution nan",)),
    "rasterise/resolution-inf": (["rasterise", "--resolution", "inf"], ("--resolution inf",)),
    "rasterise/resolution-huge": (
        ["rasterise", "--resolution", "1e6"],
        ("--resolution 1e+06", "<= 5"),
    ),
    "rasterise/margin-negative": (["rasterise", "--margin", "-1"], ("--margin -1",)),
    "rasterise/margin-inf": (["rasterise", "--margin", "inf"], ("--margin inf",)),
    "rasterise/via-nan": (["rasterise", "--via", "nan,1;2,3"], ("--via", "'nan,1'")),
    "rasterise/via-xy-short": (["rasterise", "--via-xy", "1,2"], ("--via-xy",)),
    "rasterise/edges-empty": (["rasterise", "--edges", ","], ("--edges",)),
    "rasterise/net-missing": (["rasterise", "--net", "{tmp}/no.net.xml"], ("{tmp}/no.net.xml",)),
    "rasterise/circuits-not-utf8": (
        ["rasterise", "--circuits-file", "{tmp}/latin1.toml"],
        ("{tmp}/latin1.toml", "UTF-8"),
    ),
    "rasterise/circuits-dir": (
        ["rasterise", "--circuits-file", "{tmp}/dir"],
        ("{tmp}/dir", "directory"),
    ),
    "rasterise/out-file": (["rasterise", "--out", "{tmp}/file.txt"], ("not a directory",)),
    # play
    "play/seed": (["play", "--seed", "-1", "--max-steps", "1"], ("--seed -1",)),
    "play/size": (["play", "--size", "0"], ("--size",)),
    "play/fps": (["play", "--fps", "100000"], ("--fps 100000",)),
    "play/max-steps": (["play", "--max-steps", "0"], ("--max-steps",)),
    "play/track-dir": (["play", "--track-dir", "{tmp}/none", "--max-steps", "1"], ("{tmp}/none",)),
    # train
    "train/max-minutes-nan": (
        ["train", "--algo", "dqn", "--max-minutes", "nan"],
        ("--max-minutes nan",),
    ),
    "train/max-minutes-inf": (
        ["train", "--algo", "dqn", "--max-minutes", "inf"],
        ("--max-minutes inf",),
    ),
    "train/max-minutes-zero": (
        ["train", "--algo", "dqn", "--max-minutes", "0"],
        ("--max-minutes 0",),
    ),
    "train/seed": (["train", "--algo", "dqn", "--seed", "-3"], ("--seed -3",)),
    "train/num-envs-huge": (
        ["train", "--algo", "dqn", "--num-envs", "10000000"],
        ("--num-envs 10000000", "[1, 1024]"),
    ),
    "train/num-envs-zero": (["train", "--algo", "dqn", "--num-envs", "0"], ("--num-envs",)),
    "train/threads": (["train", "--algo", "dqn", "--threads", "100000"], ("--threads 100000",)),
    "train/episodes": (["train", "--algo", "dqn", "--episodes", "0"], ("--episodes",)),
    "train/eval-every": (["train", "--algo", "dqn", "--eval-every", "0"], ("--eval-every",)),
    "train/eval-episodes": (
        ["train", "--algo", "dqn", "--eval-episodes", "-1"],
        ("--eval-episodes",),
    ),
    "train/confirm": (
        ["train", "--algo", "dqn", "--confirm-episodes", "-1"],
        ("--confirm-episodes",),
    ),
    "train/max-episode-steps": (
        ["train", "--algo", "dqn", "--max-episode-steps", "0"],
        ("--max-episode-steps 0",),
    ),
    "train/out-file": (
        ["train", "--algo", "dqn", "--out", "{tmp}/file.txt"],
        ("--out", "not a directory"),
    ),
    "train/scenario-missing": (
        ["train", "--algo", "dqn", "--scenario", "{tmp}/no.toml"],
        ("{tmp}/no.toml", "not found"),
    ),
    "train/scenario-not-utf8": (
        ["train", "--algo", "dqn", "--scenario", "{tmp}/latin1.toml"],
        ("{tmp}/latin1.toml", "UTF-8"),
    ),
    # evaluate
    "evaluate/episodes": (
        ["evaluate", "--model", "{tmp}/m.pt", "--episodes", "0"],
        ("--episodes",),
    ),
    "evaluate/seed": (["evaluate", "--model", "{tmp}/m.pt", "--seed", "-1"], ("--seed -1",)),
    "evaluate/seed-range": (
        ["evaluate", "--model", "{tmp}/m.pt", "--seed", str(2**31 - 5), "--episodes", "20"],
        ("--seed 2147483643",),
    ),
    "evaluate/max-episode-steps": (
        ["evaluate", "--model", "{tmp}/m.pt", "--max-episode-steps", "-4"],
        ("--max-episode-steps -4",),
    ),
    "evaluate/json-dir": (
        ["evaluate", "--model", "{tmp}/m.pt", "--json", "{tmp}/dir"],
        ("--json",),
    ),
    "evaluate/model-missing": (["evaluate", "--model", "{tmp}/m.pt"], ("{tmp}/m.pt",)),
    # traffic
    "traffic/episodes": (
        ["traffic", "--scenario", "{tmp}/s.toml", "--policy", "priority", "--episodes", "0"],
        ("--episodes",),
    ),
    "traffic/seed": (
        ["traffic", "--scenario", "{tmp}/s.toml", "--policy", "priority", "--seed", "-1"],
        ("--seed -1",),
    ),
    "traffic/backend": (
        ["traffic", "--scenario", "{tmp}/s.toml", "--policy", "priority", "--backend", "x"],
        ("--backend", "'x'"),
    ),
    "traffic/json-dir": (
        ["traffic", "--scenario", "{tmp}/s.toml", "--policy", "priority", "--json", "{tmp}/dir"],
        ("--json", "is a directory"),
    ),
    "traffic/video-suffix": (
        ["traffic", "--scenario", "{tmp}/s.toml", "--policy", "priority", "--video", "{tmp}/v.txt"],
        ("--video",),
    ),
    "traffic/video-fifo": (
        ["traffic", "--scenario", "{tmp}/s.toml", "--policy", "priority", "--video", "{tmp}/f.gif"],
        ("--video", "not a regular file"),
    ),
    "traffic/model-missing": (
        ["traffic", "--scenario", "{tmp}/s.toml", "--model", "{tmp}/m.pt"],
        ("{tmp}/m.pt",),
    ),
    "traffic/scenario-not-utf8": (
        ["traffic", "--scenario", "{tmp}/latin1.toml", "--policy", "priority"],
        ("{tmp}/latin1.toml", "UTF-8"),
    ),
    # demo and compare (their own range checks live with them; these are the outputs)
    "demo/out-file": (["demo", "--out", "{tmp}/file.txt"], ("--out", "not a directory")),
    "demo/train-minutes": (
        ["demo", "--out", "{tmp}/d", "--train-minutes", "nan"],
        ("--train-minutes",),
    ),
    "compare/out-file": (["compare", "--out", "{tmp}/file.txt"], ("--out", "not a directory")),
    "compare/seeds": (["compare", "--out", "{tmp}/c", "--seeds", "0"], ("--seeds",)),
    "demo/train-minutes-inf": (
        ["demo", "--out", "{tmp}/d", "--train-minutes", "inf"],
        ("--train-minutes inf", "finite"),
    ),
    "demo/seed-negative": (["demo", "--out", "{tmp}/d", "--seed", "-1"], ("--seed -1",)),
    "compare/minutes-nan": (
        ["compare", "--out", "{tmp}/c", "--minutes-per-run", "nan"],
        ("--minutes-per-run nan", "finite"),
    ),
    "compare/minutes-inf": (
        ["compare", "--out", "{tmp}/c", "--minutes-per-run", "inf"],
        ("--minutes-per-run inf", "finite"),
    ),
}
for _name, (_table, _key, _value) in SCENARIO_FIELD.items():
    CASES[f"traffic/scenario-{_name}"] = (
        ["traffic", "--scenario", f"{{tmp}}/{_name}.toml", "--policy", "priority"],
        (f"{{tmp}}/{_name}.toml", f"[{_table}]", _key, "finite"),
    )
    CASES[f"train/scenario-{_name}"] = (
        ["train", "--algo", "dqn", "--scenario", f"{{tmp}}/{_name}.toml"],
        (f"{{tmp}}/{_name}.toml", _key, "finite"),
    )


@pytest.fixture(scope="module")
def hostile_dir(tmp_path_factory) -> Path:
    """The bad inputs the table names."""
    from memphis_sumo import paths

    d = tmp_path_factory.mktemp("hostile")
    (d / "dir").mkdir()
    (d / "file.txt").write_text("keep")
    os.mkfifo(d / "fifo")
    os.mkfifo(d / "f.gif")
    (d / "latin1.toml").write_bytes('name = "caf\xe9"\n'.encode("latin-1"))
    (d / "s.toml").write_text('name = "s"\n[traffic]\nenabled = true\n')
    osm = paths.DEFAULT_OSM.read_text()
    (d / "nan.osm").write_text(osm.replace('visible="true" lat="35.', 'lat="nan" x="', 1))
    stray = '  <node id="999999" version="1" lat="89.9999999" lon="179.9999999"/>\n</osm>'
    (d / "outlier.osm").write_text(osm.replace("</osm>", stray))
    for name, (table, key, value) in SCENARIO_FIELD.items():
        traffic = "" if table == "traffic" else "[traffic]\nenabled = true\n"
        (d / f"{name}.toml").write_text(f'name = "{name}"\n{traffic}[{table}]\n{key} = {value}\n')
    return d


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_value_is_one_line_exit_2(case: str, hostile_dir: Path, capsys) -> None:
    template, needles = CASES[case]
    argv = [a.replace("{tmp}", str(hostile_dir)) for a in template]
    before = sorted(p.name for p in hostile_dir.iterdir())
    code = main(argv)
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err, captured.err
    lines = captured.err.strip().splitlines()
    assert code == 2 and len(lines) == 1, captured.err
    assert lines[0].startswith(f"memphis-sumo {argv[0]}: error: "), lines[0]
    for needle in needles:
        assert needle.replace("{tmp}", str(hostile_dir)) in lines[0], lines[0]
    assert sorted(p.name for p in hostile_dir.iterdir()) == before  # nothing written
    assert (hostile_dir / "file.txt").read_text() == "keep"
