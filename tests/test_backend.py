"""The SUMO Backend over libsumo and traci, on a small generated grid with real SUMO."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from memphis_sumo.errors import UserError
from memphis_sumo.sumo import locate
from memphis_sumo.sumo.backend import (
    VAR_ANGLE,
    VAR_LENGTH,
    VAR_POSITION,
    VAR_WIDTH,
    Backend,
    SumoError,
    check_backend_name,
    live_sumo_pids,
    sumo_args,
)

ROUTES = """<routes>
  <vType id="car" length="5" width="1.8" maxSpeed="10"/>
  <flow id="north" type="car" begin="0" end="600" period="2" from="A0A1" to="A2A3"
        departLane="best" departSpeed="max"/>
</routes>
"""


@pytest.fixture(scope="module")
def grid(tmp_path_factory) -> tuple[Path, Path]:
    """A 4x4 single-lane grid (netgenerate) with a flow driving north along x = 0."""
    d = tmp_path_factory.mktemp("grid")
    net = d / "grid.net.xml"
    subprocess.run(
        [
            str(locate.binary("netgenerate")), "--grid", "--grid.number", "4",
            "--grid.length", "100", "--default.lanenumber", "1", "--no-turnarounds", "true",
            "-o", str(net),
        ],
        check=True, capture_output=True,
        env={**os.environ, "SUMO_HOME": str(locate.sumo_home())},
    )  # fmt: skip
    routes = d / "grid.rou.xml"
    routes.write_text(ROUTES)
    return net, routes


def start(backend: Backend, grid: tuple[Path, Path]) -> None:
    net, routes = grid
    backend.start(sumo_args(str(net), str(routes), step_length_s=0.2, seed=3))


@pytest.mark.parametrize("name", ["libsumo", "traci"])
def test_ego_moves_and_context_reads_traffic(grid, name):
    be = Backend(name)
    start(be, grid)
    try:
        for _ in range(100):  # 20 s: the flow has filled edge A0A1 .. A2A3
            be.step()
        assert be.time_s() == pytest.approx(20.0)
        assert be.running_count() >= 5
        # ego beside the northbound lane (x = 1.6 on A0A1), 60 m up, pointing north
        be.add_ego("ego", 1.6, 60.0, 0.0, length_m=4.5, width_m=1.8)
        be.subscribe_context("ego", 50.0)
        be.step()
        be.subscribe_vehicle("ego")
        assert be.is_present("ego")
        ctx = be.context("ego")
        others = {v: d for v, d in ctx.items() if v != "ego"}
        assert others, "vehicles within 50 m of the ego are reported"
        for data in others.values():
            assert set(data) >= {VAR_POSITION, VAR_ANGLE, VAR_LENGTH, VAR_WIDTH}
            assert data[VAR_LENGTH] == pytest.approx(5.0)
            x, y = data[VAR_POSITION]
            assert ((x - 1.6) ** 2 + (y - 60.0) ** 2) ** 0.5 <= 50.0 + 5.0
        # our kinematics move the ego; SUMO reports the pose we pushed
        be.move("ego", 1.6, 64.0, 0.0)
        be.step()
        api = be._api
        assert api.vehicle.getPosition("ego") == pytest.approx((1.6, 64.0))
        assert api.vehicle.getAngle("ego") == pytest.approx(0.0)
        assert api.vehicle.getTypeID("ego") == "ego_type"
    finally:
        be.close()
    assert not be.is_running


def test_traci_close_leaves_no_sumo_process(grid):
    be = Backend("traci")
    start(be, grid)
    pid = be.pid
    assert pid is not None and pid in live_sumo_pids(str(grid[0]))
    be.step()
    be.close()
    assert pid not in live_sumo_pids(str(grid[0]))
    be.close()  # idempotent


def test_traci_crashed_sumo_is_a_sumo_error_and_restart_works(grid):
    be = Backend("traci")
    start(be, grid)
    try:
        be.step()
        os.kill(be.pid, signal.SIGKILL)
        time.sleep(0.2)
        with pytest.raises(SumoError, match="sumo exited|Connection"):
            for _ in range(5):
                be.step()
        be.close()
        assert not live_sumo_pids(str(grid[0]))
        start(be, grid)  # the same Backend starts a fresh sumo under a new label
        be.step()
        assert be.time_s() == pytest.approx(0.2)
    finally:
        be.close()


def test_libsumo_unknown_vehicle_is_a_sumo_error(grid):
    be = Backend("libsumo")
    start(be, grid)
    try:
        with pytest.raises(SumoError, match="nobody"):
            be.move("nobody", 0.0, 0.0, 0.0)
        be.step()  # the simulation is still usable after a failed call
    finally:
        be.close()


def test_libsumo_one_simulation_per_process(grid):
    first = Backend("libsumo")
    strict = Backend("libsumo", fallback_to_traci=False)
    second = Backend("libsumo")
    start(first, grid)
    try:
        with pytest.raises(SumoError, match="one simulation per process"):
            start(strict, grid)
        start(second, grid)  # falls back to a traci connection of its own
        assert second.name == "traci" and second.pid is not None
        first.step()
        second.step()
        assert first.time_s() == second.time_s() == pytest.approx(0.2)
    finally:
        first.close()
        second.close()
    start(strict, grid)  # libsumo is free again once the first closed
    assert strict.name == "libsumo"
    strict.close()


def test_bad_backend_name_and_gui_without_traci():
    with pytest.raises(UserError, match="expected 'libsumo' or 'traci', got 'sumo-web'"):
        check_backend_name("sumo-web")
    with pytest.raises(UserError, match="expected 'libsumo' or 'traci'"):
        Backend("libtraci")
    with pytest.raises(UserError, match="gui"):
        Backend("libsumo", gui=True)
    assert Backend("traci", gui=True).gui


def test_sumo_args_pass_step_length_seed_and_routes(grid):
    net, routes = grid
    args = sumo_args(str(net), str(routes), step_length_s=0.2, seed=7)
    assert args[args.index("--step-length") + 1] == "0.2"
    assert args[args.index("--seed") + 1] == "7"
    assert args[args.index("-r") + 1] == str(routes)
    assert "-r" not in sumo_args(str(net), None, step_length_s=1.0, seed=0)
