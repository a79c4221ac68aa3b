"""Never lose a user's file: every command that replaces a directory replaces only its own
output (recognised by its owner marker or manifest), and every output location is checked
before any work starts (one line, exit 2)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from memphis_sumo.atomic import (
    OWNER_MARKER,
    atomic_directory,
    atomic_write_bytes,
    atomic_write_json,
    owned_by_us,
)
from memphis_sumo.cli import main
from memphis_sumo.errors import UserError
from memphis_sumo.outputs import check_output_dir, check_output_file, check_run_dir

UNWRITABLE = Path("/sys/memphis-sumo-test")  # EPERM even for root, unlike chmod'ed dirs


def _one_line(capsys, code: int, *needles: str) -> str:
    captured = capsys.readouterr()
    assert code == 2, captured.err
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in captured.err, captured.err
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


@pytest.fixture
def mine(tmp_path: Path) -> Path:
    """A user's directory with a file the tool did not make."""
    d = tmp_path / "mine"
    d.mkdir()
    (d / "thesis.tex").write_text("keep")
    return d


# --- one test per command that replaces a directory -------------------------------------------


def test_build_network_keeps_a_foreign_directory(capsys, mine: Path) -> None:
    code = main(["build-network", "--out", str(mine), "--no-run"])
    _one_line(capsys, code, str(mine), "not a network build written by memphis-sumo")
    assert (mine / "thesis.tex").read_text() == "keep"


def test_rasterise_keeps_a_foreign_directory(capsys, mine: Path) -> None:
    code = main(["rasterise", "--out", str(mine)])
    _one_line(capsys, code, str(mine), "not a track written by memphis-sumo")
    assert sorted(p.name for p in mine.iterdir()) == ["thesis.tex"]


def test_rasterise_keeps_a_file(capsys, tmp_path: Path) -> None:
    target = tmp_path / "notes.txt"
    target.write_text("keep")
    code = main(["rasterise", "--out", str(target)])
    _one_line(capsys, code, str(target), "exists and is not a directory")
    assert target.read_text() == "keep"


def test_rasterise_never_deletes_the_net_it_reads(capsys, tmp_path: Path, uofm_network) -> None:
    """`--net D/uofm.net.xml --out D`: D is a network build (ours, but not a track) that holds
    the input; replacing it deleted the network."""
    d = tmp_path / "D"
    shutil.copytree(uofm_network.directory, d, ignore=shutil.ignore_patterns("tracks"))
    net = d / uofm_network.net_file.name
    before = sorted(p.name for p in d.iterdir())
    code = main(["rasterise", "--net", str(net), "--out", str(d)])
    _one_line(capsys, code, str(d), "not a track written by memphis-sumo")
    assert sorted(p.name for p in d.iterdir()) == before


def test_input_inside_own_output_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "track"
    with atomic_directory(out, "track") as tmp:
        (tmp / "input.net.xml").write_text("<net/>")
    with pytest.raises(UserError, match="holds the input"):
        check_output_dir(out, "track", inputs=[out / "input.net.xml"])


def test_demo_keeps_a_foreign_directory(capsys, mine: Path) -> None:
    code = main(["demo", "--out", str(mine), "--train-minutes", "0.01"])
    _one_line(capsys, code, str(mine), "not a report written by memphis-sumo")
    assert sorted(p.name for p in mine.iterdir()) == ["thesis.tex"]


def test_own_outputs_are_replaced(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with atomic_directory(out, "track") as tmp:
        (tmp / "a").write_text("1")
    marker = json.loads((out / OWNER_MARKER).read_text())
    assert marker == {"tool": "memphis-sumo", "kind": "track"}
    with atomic_directory(out, "track") as tmp:
        (tmp / "a").write_text("2")
    assert (out / "a").read_text() == "2"
    # another kind of our own output is not ours to replace
    with (
        pytest.raises(UserError, match="not a network build"),
        atomic_directory(out, "network build"),
    ):
        pass
    assert (out / "a").read_text() == "2"


def test_outputs_from_before_the_marker_are_recognised(tmp_path: Path) -> None:
    build = tmp_path / "net"
    build.mkdir()
    (build / "build.json").write_text("{}")
    (build / "x.net.xml").write_text("<net/>")
    assert owned_by_us(build, "network build") and not owned_by_us(build, "track")
    with atomic_directory(build, "network build") as tmp:
        (tmp / "build.json").write_text("{}")
    assert sorted(p.name for p in build.iterdir()) == [OWNER_MARKER, "build.json"]


def test_the_current_directory_is_never_replaced(tmp_path: Path, monkeypatch) -> None:
    d = tmp_path / "here"
    d.mkdir()
    monkeypatch.chdir(d)
    with pytest.raises(UserError, match="current directory"), atomic_directory(Path(".")):
        pass
    with pytest.raises(UserError, match="current directory"):
        check_output_dir(Path(".."), "report")
    assert d.is_dir() and sorted(p.name for p in tmp_path.iterdir()) == ["here"]


# --- leftovers ----------------------------------------------------------------------------------


def test_leftovers_of_dead_writers_are_removed(tmp_path: Path) -> None:
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                              capture_output=True, text=True, check=True)  # fmt: skip
        dead_pid = int(dead.stdout)
        stale_dir = tmp_path / f".out.tmp-{dead_pid}-abc"
        stale_old = tmp_path / f".out.old-{dead_pid}"
        live_dir = tmp_path / f".out.tmp-{sleeper.pid}-xyz"
        stale_file = tmp_path / f".f.bin.tmp-{dead_pid}-q"
        other = tmp_path / f".other.tmp-{dead_pid}-abc"
        for d in (stale_dir, stale_old, live_dir, other):
            d.mkdir()
        stale_file.write_bytes(b"half")
        with atomic_directory(tmp_path / "out"):
            pass
        atomic_write_bytes(tmp_path / "f.bin", b"x")
        names = sorted(p.name for p in tmp_path.iterdir())
        assert names == sorted(["out", "f.bin", live_dir.name, other.name])
    finally:
        sleeper.kill()
        sleeper.wait()


def test_build_lock_file_is_not_left_behind(uofm_network) -> None:
    import hashlib

    from memphis_sumo.sumo.build import ensure_network

    ensure_network()  # cached: takes and releases the lock
    digest = hashlib.sha256(str(uofm_network.directory.resolve()).encode()).hexdigest()[:16]
    assert not (Path(tempfile.gettempdir()) / f"memphis_sumo-build-{digest}.lock").exists()


# --- unwritable outputs, checked before any work ----------------------------------------------


@pytest.mark.parametrize(
    "make_path",
    [
        lambda tmp: UNWRITABLE / "out",  # a read-only place
        lambda tmp: tmp / "file.txt" / "out",  # under a file
    ],
    ids=["read-only", "under-a-file"],
)
def test_unwritable_output_directories(tmp_path: Path, make_path) -> None:
    (tmp_path / "file.txt").write_text("keep")
    path = make_path(tmp_path)
    for check in (lambda: check_output_dir(path, "report"), lambda: check_run_dir(path)):
        with pytest.raises(UserError, match="cannot write in|is not a directory"):
            check()
    with pytest.raises(UserError, match="cannot write in|is not a directory"):
        check_output_file(path / "x.json", "--json")
    assert (tmp_path / "file.txt").read_text() == "keep"


def test_output_files_that_cannot_be_files(tmp_path: Path) -> None:
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    for path, needle in (
        (tmp_path, "is a directory"),
        (Path(f"{tmp_path}{os.sep}"), "is a directory"),
        (fifo, "not a regular file"),
        (Path("/dev/zero"), "not a regular file"),
    ):
        with pytest.raises(UserError, match=needle):
            check_output_file(path, "--json")


@pytest.mark.parametrize(
    "argv",
    [
        ["build-network", "--out", str(UNWRITABLE / "net"), "--no-run"],
        ["rasterise", "--out", str(UNWRITABLE / "track")],
        ["fetch-osm", "--bbox", "35.11,-89.95,35.125,-89.93", "--out", str(UNWRITABLE / "x.osm")],
        ["train", "--algo", "priority", "--episodes", "1", "--out", str(UNWRITABLE / "run")],
        ["evaluate", "--model", "missing.pt", "--json", str(UNWRITABLE / "e.json")],
        [
            "traffic",
            "--scenario",
            "s.toml",
            "--policy",
            "priority",
            "--json",
            str(UNWRITABLE / "t.json"),
        ],  # fmt: skip
        [
            "traffic",
            "--scenario",
            "s.toml",
            "--policy",
            "priority",
            "--video",
            str(UNWRITABLE / "t.gif"),
        ],  # fmt: skip
        ["demo", "--out", str(UNWRITABLE / "demo")],
        ["compare", "--out", str(UNWRITABLE / "cmp")],
    ],
    ids=lambda argv: argv[0] + ("-video" if "--video" in argv else ""),
)
def test_every_command_checks_its_output_first(capsys, argv: list[str]) -> None:
    code = main(argv)
    _one_line(capsys, code, str(UNWRITABLE), "cannot write in")


def test_evaluate_json_naming_a_directory_fails_before_the_run(capsys, tmp_path: Path) -> None:
    code = main(["evaluate", "--model", str(tmp_path / "missing.pt"), "--json", str(tmp_path)])
    _one_line(capsys, code, "--json", "is a directory")


# --- strict JSON --------------------------------------------------------------------------------


def test_json_outputs_are_strict(tmp_path: Path) -> None:
    path = tmp_path / "s.json"
    atomic_write_json(
        path, {"a": float("nan"), "b": [float("inf"), 1.5], "c": {"d": -float("inf")}}
    )
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {"a": None, "b": [None, 1.5], "c": {"d": None}}


def test_a_link_is_never_replaced(tmp_path: Path, mine: Path) -> None:
    link = tmp_path / "link"
    link.symlink_to(mine)
    with pytest.raises(UserError, match="symbolic link"), atomic_directory(link):
        pass
    assert link.is_symlink() and (mine / "thesis.tex").read_text() == "keep"


def test_train_never_writes_into_a_directory_of_other_files(tmp_path, capsys):
    from memphis_sumo.cli import main

    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "config.json").write_text("my own config")
    code = main(["train", "--algo", "priority", "--episodes", "1", "--out", str(mine)])
    err = capsys.readouterr().err
    assert code == 2 and "did not write" in err and err.count("\n") == 1
    assert (mine / "config.json").read_text() == "my own config"
