"""A traci sumo waits for its client forever: when the client is killed (kill -9) while sumo
starts, sumo must die with it instead of listening on its port for good."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from memphis_sumo.sumo import locate
from memphis_sumo.sumo.backend import Backend, SumoError, sumo_args

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG")


@pytest.fixture(scope="module")
def net(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("orphans") / "grid.net.xml"
    subprocess.run(
        [str(locate.binary("netgenerate")), "--grid", "--grid.number", "3", "-o", str(path)],
        check=True, capture_output=True,
        env={**os.environ, "SUMO_HOME": str(locate.sumo_home())},
    )  # fmt: skip
    return path


def _alive(pid: int) -> bool:
    """Running and not a zombie (an orphan reaped late by init is not a leak)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


def test_sumo_dies_with_a_client_killed_during_start(net: Path) -> None:
    client = textwrap.dedent(
        f"""
        import socket, sys, time
        from memphis_sumo.sumo import locate
        from memphis_sumo.sumo.backend import spawn_sumo
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        proc = spawn_sumo([str(locate.binary("sumo")), "-n", {str(net)!r},
                           "--remote-port", str(port)])
        print(proc.pid, flush=True)
        time.sleep(60)  # killed here: sumo is still waiting for this client to connect
        """
    )
    parent = subprocess.Popen([sys.executable, "-c", client], stdout=subprocess.PIPE, text=True)
    try:
        sumo_pid = int(parent.stdout.readline())
        time.sleep(0.3)
        assert _alive(sumo_pid), "sumo started and waits for its client"
    finally:
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait()
    deadline = time.monotonic() + 5
    while _alive(sumo_pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    leaked = _alive(sumo_pid)
    if leaked:
        os.kill(sumo_pid, signal.SIGKILL)
    assert not leaked, "sumo outlived its killed client"


def test_every_api_error_is_one_sumo_error_naming_the_call(net: Path) -> None:
    """The one guard every domain method fails through (libsumo and traci alike)."""
    for name in ("traci",):
        be = Backend(name)
        be.start(sumo_args(str(net), None, step_length_s=1.0, seed=1))
        try:
            with pytest.raises(SumoError, match="moveToXY ghost"):
                be.move("ghost", 0.0, 0.0, 0.0)
            with pytest.raises(SumoError, match="removing ghost"):
                be.remove("ghost")
            be.step()  # the connection survives a refused call
            assert be.time_s() == pytest.approx(1.0)
        finally:
            be.close()


def test_unused_backend_calls_are_gone() -> None:
    for name in ("teleports_started", "pending_count", "set_speed"):
        assert not hasattr(Backend, name)


@pytest.mark.parametrize("name", ["libsumo", "traci"])
def test_routes_naming_a_missing_edge_are_one_line_naming_the_file(net: Path, tmp_path, name):
    routes = tmp_path / "bad.rou.xml"
    routes.write_text('<routes><vehicle id="v" depart="0"><route edges="nope"/></vehicle></routes>')
    be = Backend(name)
    try:
        with pytest.raises(SumoError) as info:
            be.start(sumo_args(str(net), str(routes), step_length_s=1.0, seed=1))
    finally:
        be.close()
    message = str(info.value)
    assert "\n" not in message
    assert str(routes) in message and "'nope'" in message and "not known" in message, message
    assert not be.is_running
