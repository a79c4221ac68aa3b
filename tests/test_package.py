"""The package imports without SUMO, and the CLI lists every stage."""

from __future__ import annotations

import subprocess
import sys

import pytest

from memphis_sumo import cli


def test_import_works_without_sumo() -> None:
    # Block every SUMO module: importing the package and building the CLI parser must not need them.
    code = (
        "import sys\n"
        "for m in ('sumo', 'libsumo', 'traci', 'sumolib'): sys.modules[m] = None\n"
        "import memphis_sumo, memphis_sumo.cli\n"
        "memphis_sumo.cli.build_parser()\n"
        "import gymnasium; print(gymnasium.spec('MemphisTrack-v0').id)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "MemphisTrack-v0"


def test_help_lists_every_command(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for name in cli.COMMANDS:
        assert name.replace("_", "-") in text


def test_sumo_home_set_by_libsumo_is_not_a_user_choice(tmp_path, monkeypatch) -> None:
    # `import libsumo` sets SUMO_HOME to its data-only `sumo_data` wheel when it was unset.
    from memphis_sumo.sumo import locate

    (tmp_path / "sumo_data").mkdir()
    monkeypatch.setenv("SUMO_HOME", str(tmp_path / "sumo_data"))
    locate.sumo_home.cache_clear()
    try:
        assert locate.tool("randomTrips.py").is_file()
        monkeypatch.setenv("SUMO_HOME", str(tmp_path))  # a user's SUMO_HOME is respected
        locate.sumo_home.cache_clear()
        with pytest.raises(locate.SumoNotFoundError, match="has no tools/ directory"):
            locate.sumo_home()
    finally:
        locate.sumo_home.cache_clear()
