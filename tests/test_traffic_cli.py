"""`memphis-sumo traffic`: episodes amid SUMO traffic, its JSON and video, and its bad input."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from memphis_sumo import paths
from memphis_sumo.cli import main
from memphis_sumo.sumo.backend import live_sumo_pids

RUSH = paths.SCENARIOS_DIR / "rush_hour.toml"
LIGHT = paths.SCENARIOS_DIR / "light_traffic.toml"


@pytest.fixture(scope="module")
def quick_light(tmp_path_factory) -> Path:
    """The light-traffic scenario with a 30 s warm-up and a 300-step limit, sharing its build."""
    d = tmp_path_factory.mktemp("scen")
    text = LIGHT.read_text()
    text = text.replace('out = "../networks/', f'out = "{paths.NETWORKS_DIR}/')
    text = text.replace("warmup_s = 180.0", "warmup_s = 30.0").replace(
        "max_steps = 3000", "max_steps = 300"
    )
    path = d / "quick_light.toml"
    path.write_text(text)
    return path


def model_file(tmp_path: Path, obs_size: int) -> Path:
    """An (untrained) modified-DQN checkpoint for `obs_size` sensors, in the agents' format."""
    from memphis_sumo.agents.algorithms import AgentConfig
    from memphis_sumo.agents.checkpoint import model_payload, save_checkpoint
    from memphis_sumo.agents.networks import QNetwork

    config = AgentConfig(algo="modified-dqn")
    net = QNetwork(obs_size, 3, config.hidden_sizes)
    path = tmp_path / f"model{obs_size}.pt"
    save_checkpoint(path, model_payload(config, net, obs_size))
    return path


def test_rush_hour_priority_runs_with_over_100_vehicles(tmp_path, capsys):
    out = tmp_path / "rush.json"
    assert main(["traffic", "--scenario", str(RUSH), "--policy", "priority", "--episodes", "1",
                 "--json", str(out)]) == 0  # fmt: skip
    summary = json.loads(out.read_text())
    for key in ("episodes", "mean_reward", "mean_progress", "lap_completion_rate",
                "collisions_road", "collisions_vehicle", "mean_vehicles_nearby",
                "max_vehicles_running"):  # fmt: skip
        assert key in summary
    assert summary["episodes"] == 1
    assert summary["max_vehicles_running"] > 100
    assert summary["sumo_errors"] == 0
    ep = summary["per_episode"][0]
    assert summary["collisions_road"] + summary["collisions_vehicle"] == int(
        ep["collision"] is not None
    )
    assert "max" in capsys.readouterr().out


def test_model_on_traci_with_video(tmp_path, quick_light, capsys):
    video = tmp_path / "run.gif"
    out = tmp_path / "s.json"
    argv = ["traffic", "--scenario", str(quick_light), "--model", str(model_file(tmp_path, 7)),
            "--backend", "traci", "--episodes", "2", "--json", str(out), "--video", str(video)]  # fmt: skip
    assert main(argv) == 0
    summary = json.loads(out.read_text())
    assert summary["episodes"] == 2 and summary["backend"] == "traci"
    assert all(ep["steps"] <= 300 for ep in summary["per_episode"])
    import imageio.v3 as iio

    frames = iio.imread(video, index=None)
    assert frames.ndim == 4 and frames.shape[0] >= 2 and frames.shape[-1] == 3


def run_error(argv: list[str], capsys) -> str:
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    return err


def test_bad_backend_name(capsys):
    err = run_error(["traffic", "--scenario", str(LIGHT), "--policy", "priority",
                     "--backend", "sumo"], capsys)  # fmt: skip
    assert "--backend: expected 'libsumo' or 'traci', got 'sumo'" in err


def test_gui_needs_traci(capsys):
    err = run_error(["traffic", "--scenario", str(LIGHT), "--policy", "priority", "--gui",
                     "--backend", "libsumo"], capsys)  # fmt: skip
    assert "--gui" in err


def test_model_for_another_observation_size(tmp_path, quick_light, capsys):
    model = model_file(tmp_path, 5)
    err = run_error(["traffic", "--scenario", str(quick_light), "--model", str(model)], capsys)
    assert str(model) in err and "5 sensors" in err and "observes 7" in err


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("[traffic]\nwarmup = 1.0\n", "unknown key 'warmup'"),
        ("[traffic]\nwarmup_s = true\n", "[traffic].warmup_s: expected a number"),
        ('[network]\nnet_file = "gone.net.xml"\n', "gone.net.xml not found"),
        ("[traffic]\nenabled = false\n", "has no SUMO traffic"),
    ],
)
def test_bad_scenario_files(tmp_path, capsys, text, expected):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    err = run_error(["traffic", "--scenario", str(path), "--policy", "priority"], capsys)
    assert str(path) in err and expected in err


def test_bad_video_suffix_and_missing_model(tmp_path, capsys):
    err = run_error(["traffic", "--scenario", str(LIGHT), "--policy", "priority",
                     "--video", str(tmp_path / "x.avi")], capsys)  # fmt: skip
    assert ".gif or .mp4" in err
    err = run_error(
        ["traffic", "--scenario", str(LIGHT), "--model", str(tmp_path / "no.pt")], capsys
    )
    assert "checkpoint not found" in err


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_video_writer_formats(tmp_path, suffix):
    import imageio.v3 as iio
    import numpy as np

    from memphis_sumo.report.video import write_video

    frames = [np.full((41, 39, 3), 25 * i, dtype=np.uint8) for i in range(6)]
    path = tmp_path / f"clip{suffix}"
    write_video(frames, path)
    back = iio.imread(path, index=None)
    assert back.shape[0] == 6 and back.shape[-1] == 3
    assert back[0].mean() < back[-1].mean()  # frames kept in order
    assert not list(tmp_path.glob(".*"))  # no temp file left


@pytest.mark.slow
def test_train_in_traffic_with_the_agents_loop(tmp_path, quick_light, capsys):
    out = tmp_path / "run"
    argv = ["train", "--algo", "modified-dqn", "--profile", "tuned", "--scenario",
            str(quick_light), "--episodes", "4", "--eval-every", "2", "--eval-episodes", "1",
            "--out", str(out), "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    assert (out / "last.pt").is_file() and (out / "best.pt").is_file()
    rows = (out / "episodes.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 4
    # the model trained in traffic drives in traffic
    assert main(["traffic", "--scenario", str(quick_light), "--model", str(out / "best.pt"),
                 "--episodes", "1"]) == 0  # fmt: skip
    assert "1 episodes" in capsys.readouterr().out


@pytest.mark.skipif(shutil.which("xvfb-run") is None, reason="needs xvfb-run (apt install xvfb)")
def test_traffic_with_sumo_gui_under_xvfb(quick_light, tmp_path):
    """`--gui` starts the wheel's sumo-gui through traci (here on a virtual X display), runs
    the episode and leaves no sumo-gui behind."""
    out = tmp_path / "gui.json"
    cmd = [
        "xvfb-run", "-a", sys.executable, "-c", "import sys; from memphis_sumo.cli import main; sys.exit(main())",
        "traffic", "--scenario", str(quick_light), "--policy", "priority",
        "--backend", "traci", "--gui", "--episodes", "1", "--json", str(out),
    ]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert json.loads(out.read_text())["episodes"] == 1
    assert live_sumo_pids("sumo-gui") == []


def test_sumo_that_cannot_start_is_one_line_exit_1(quick_light, capsys, monkeypatch):
    """sumo-gui without a display exits at once: a tool failure, not bad input (exit 1)."""
    monkeypatch.delenv("DISPLAY", raising=False)
    argv = ["traffic", "--scenario", str(quick_light), "--policy", "priority"]
    rc = main([*argv, "--backend", "traci", "--gui", "--episodes", "1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1
    assert err[-1].startswith("memphis-sumo traffic: error: SUMO cannot start this scenario")
    assert "Traceback" not in "\n".join(err)


def test_evaluate_scenario_with_traffic_reports_the_traffic_metrics(tmp_path, quick_light):
    out = tmp_path / "eval.json"
    argv = ["evaluate", "--model", str(model_file(tmp_path, 7)), "--scenario", str(quick_light),
            "--episodes", "2", "--json", str(out)]  # fmt: skip
    assert main(argv) == 0
    summary = json.loads(out.read_text())
    assert summary["episodes"] == 2 and summary["seed"] == 20_000
    for key in ("lap_completion_rate", "collisions_vehicle_per_km", "collisions_road_per_km",
                "red_light_violations", "mean_speed_mps", "min_ttc_s", "crashes_per_km",
                "lap_time_vs_sumo_driver", "max_vehicles_running"):  # fmt: skip
        assert key in summary
    crashes = [ep["collision"] is not None for ep in summary["per_episode"]]
    assert summary["crashes"] == sum(crashes)
    assert [ep["seed"] for ep in summary["per_episode"]] == [20_000, 20_001]
    driver = summary["sumo_driver"]  # SUMO's own driver, one lap per episode seed
    assert driver["laps"] == 2 and driver["collisions"] == 0
    assert driver["lap_completion_rate"] == 1.0 and driver["mean_lap_time_s"] > 100
    assert summary["mean_speed_mps"] == pytest.approx(8.0)  # the track env's constant speed


def test_routes_naming_missing_edges_are_one_line(tmp_path, capsys, uofm_network):
    from memphis_sumo.cli import main

    routes = tmp_path / "broken.rou.xml"
    routes.write_text('<routes><vehicle id="x" depart="0"><route edges="nope"/></vehicle></routes>')
    scenario = tmp_path / "broken.toml"
    scenario.write_text(
        f'[network]\nnet_file = "{uofm_network.net_file}"\nroutes_file = "{routes}"\n'
        '[track]\ncircuit = "campus_loop"\n[traffic]\nwarmup_s = 0.0\n'
    )
    code = main(["traffic", "--scenario", str(scenario), "--policy", "priority", "--episodes", "1"])
    lines = capsys.readouterr().err.strip().splitlines()
    err = [line for line in lines if "%|" not in line]  # the progress bar is not an error
    assert code == 1 and len(err) == 1, err
    assert "SUMO cannot start this scenario" in err[0] and "broken.rou.xml" in err[0]
