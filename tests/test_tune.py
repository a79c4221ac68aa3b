"""Sweeps as Ray Tune trials: a local Ray, a failing trial, a cluster on loopback, a resume, bad files.

Trials are real (tiny) training runs through `agents.train.train`; Ray is kept small (2 CPUs or
fewer, no dashboard, a small object store).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from memphis_sumo.cli import main

REPO = Path(__file__).resolve().parent.parent
PYTHON = sys.executable
RAY = str(Path(PYTHON).with_name("ray"))

TINY = """
[sweep]
name = "{name}"
profile = "tuned"
seeds = {seeds}
max_episode_steps = 200

[train]
max_env_steps = {steps}
eval_every_steps = 300
eval_episodes = 2
confirm_episodes = 0

[agent]
learning_starts = 200
train_frequency = 4
demo_steps = 200  # the tuned profile's 50k scripted steps would take ~20 s a trial
{agent}

[env]
{env}
"""


def sweep_file(tmp_path: Path, name: str, seeds="[0]", agent="", env="", steps=600) -> Path:
    path = tmp_path / f"{name}.toml"
    path.write_text(TINY.format(name=name, seeds=seeds, agent=agent, env=env, steps=steps))
    return path


def env_with_repo() -> dict[str, str]:
    """This process's env with the worktree first on PYTHONPATH (for Ray's worker processes)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH")) if p)
    env.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    return env


def results(out: Path) -> dict:
    return json.loads((out / "report" / "results.json").read_text())


def test_sweep_of_two_trials_on_a_local_ray(tmp_path, capsys):
    config = sweep_file(tmp_path, "lr", agent="learning_rate = { grid = [5e-4, 2e-3] }")
    out = tmp_path / "out"
    assert main(["sweep", "--config", str(config), "--out", str(out), "--num-cpus", "2"]) == 0
    assert "best config: agent.learning_rate=" in capsys.readouterr().out
    record = results(out)
    trials = record["trials"]
    assert sorted(t["params"]["agent.learning_rate"] for t in trials) == [5e-4, 2e-3]
    for t in trials:
        assert t["status"] == "TERMINATED" and t["error"] is None
        assert t["evaluations"] >= 2  # periodic evaluations, each reported to Tune
        assert t["best_score"] == max(score for _, score in t["curve"])
        run = Path(t["run_dir"])  # the trial's own run directory, as `train` writes it
        assert {"last.pt", "best.pt", "episodes.csv", "config.json"} <= {
            p.name for p in run.iterdir()
        }
        saved = json.loads((run / "config.json").read_text())
        assert saved["agent"]["learning_rate"] == t["params"]["agent.learning_rate"]
        assert saved["max_env_steps"] == 600 and saved["env_options"]["max_steps"] == 200
    assert record["best"]["params"]["agent.learning_rate"] in (5e-4, 2e-3)
    report = (out / "report" / "report.md").read_text()
    assert "| agent.learning_rate |" in report and "Best config:" in report
    assert (out / "report" / "scores.png").read_bytes()[:4] == b"\x89PNG"


def test_a_failing_trial_is_reported_and_the_other_finishes(tmp_path, capsys):
    from memphis_sumo.track.build import rasterise

    missing = tmp_path / "no-such-track"
    grid = f'track_dir = {{ grid = ["{rasterise()}", "{missing}"] }}'
    config = sweep_file(tmp_path, "fail", env=grid)
    out = tmp_path / "out"
    assert main(["sweep", "--config", str(config), "--out", str(out), "--num-cpus", "2"]) == 1
    printed = capsys.readouterr().out
    assert "failed: UserError:" in printed and "1 of 2 trials failed" in printed
    by_dir = {t["params"]["env.track_dir"]: t for t in results(out)["trials"]}
    bad, good = by_dir[str(missing)], by_dir[str(rasterise())]
    assert bad["status"] == "ERROR" and "no-such-track" in bad["error"]
    assert "\n" not in bad["error"]
    assert good["status"] == "TERMINATED" and good["evaluations"] >= 2
    assert "Failed trials:" in (out / "report" / "report.md").read_text()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_sweep_on_a_two_node_cluster_on_loopback(tmp_path):
    """`ray start --head` on 127.0.0.1 plus one more node joining it; the sweep joins with
    --address and its two trials share the cluster's 2 CPUs. The test stops both nodes (their
    own `ray start --block` processes, by pid: `ray stop` would stop every Ray on the machine)."""
    port = free_port()
    env = env_with_repo()
    common = ["--block", "--node-ip-address", "127.0.0.1", "--num-cpus", "1"]
    common += ["--object-store-memory", str(80 * 2**20), "--disable-usage-stats"]
    head_cmd = [RAY, "start", "--head", "--port", str(port), "--include-dashboard=false"]
    temp_dir = tempfile.mkdtemp(prefix="ray-", dir="/tmp")  # Ray's socket paths: <= 107 bytes
    head_cmd += ["--temp-dir", temp_dir]
    nodes: list[subprocess.Popen] = []
    try:
        nodes.append(subprocess.Popen(head_cmd + common, env=env, cwd=tmp_path))
        address = f"127.0.0.1:{port}"
        wait_for_cpus(address, 1, env, nodes)
        nodes.append(
            subprocess.Popen([RAY, "start", "--address", address, *common], env=env, cwd=tmp_path)
        )
        wait_for_cpus(address, 2, env, nodes)
        config = sweep_file(tmp_path, "cluster", seeds="[0, 1]")
        out = tmp_path / "out"
        cmd = [PYTHON, "-m", "memphis_sumo.cli", "sweep", "--config", str(config)]
        cmd += ["--out", str(out), "--address", address]
        done = subprocess.run(cmd, env=env, cwd=tmp_path, capture_output=True, text=True)
        assert done.returncode == 0, done.stderr[-2000:]
        assert "trials on 2 CPUs" in done.stdout
        trials = results(out)["trials"]
        assert sorted(t["seed"] for t in trials) == [0, 1]
        assert all(t["status"] == "TERMINATED" and t["evaluations"] >= 2 for t in trials)
    finally:
        for node in reversed(nodes):
            node.terminate()
            node.wait(timeout=60)
        shutil.rmtree(temp_dir, ignore_errors=True)


def wait_for_cpus(
    address: str, cpus: int, env: dict[str, str], nodes: list, timeout_s: float = 90
) -> None:
    """Poll the cluster (in a subprocess: this one keeps no Ray connection) until it has `cpus`."""
    probe = (
        "import ray, sys; ray.init(address=sys.argv[1], logging_level='ERROR'); "
        "print(int(ray.cluster_resources().get('CPU', 0)))"
    )
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert all(node.poll() is None for node in nodes), "a `ray start` node exited"
        done = subprocess.run(
            [PYTHON, "-c", probe, address], env=env, capture_output=True, text=True, timeout=60
        )
        if done.returncode == 0 and int(done.stdout.split()[-1]) >= cpus:
            return
        time.sleep(2)
    raise AssertionError(f"the cluster at {address} never had {cpus} CPUs")


@pytest.mark.slow
def test_a_stopped_sweep_resumes_without_rerunning_finished_trials(tmp_path):
    """One CPU: trials run one after another; Ctrl-C once the second has started, then resume."""
    config = sweep_file(tmp_path, "resume", seeds="[0, 1]", steps=3000)  # ~15 s a trial
    out = tmp_path / "out"
    cmd = [PYTHON, "-m", "memphis_sumo.cli", "sweep", "--config", str(config)]
    cmd += ["--out", str(out), "--num-cpus", "1"]
    env = env_with_repo()
    runs = out / "tune" / "resume" / "runs"
    first = subprocess.Popen(
        cmd, env=env, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    try:
        deadline = time.monotonic() + 240
        while not (runs.is_dir() and len(list(runs.iterdir())) == 2):
            assert first.poll() is None and time.monotonic() < deadline, "no second trial"
            time.sleep(0.5)
        first.send_signal(signal.SIGINT)
        log, _ = first.communicate(timeout=120)
    finally:
        if first.poll() is None:
            first.kill()
    assert first.returncode == 130, log[-2000:]
    stopped = {t["seed"]: t for t in results(out)["trials"]}
    assert stopped[0]["status"] == "TERMINATED" and stopped[1]["status"] != "TERMINATED"
    finished_run = Path(stopped[0]["run_dir"])
    stamp = (finished_run / "last.pt").stat().st_mtime_ns

    again = subprocess.run(
        cmd + ["--resume"], env=env, cwd=tmp_path, capture_output=True, text=True
    )
    assert again.returncode == 0, again.stderr[-2000:]
    resumed = {t["seed"]: t for t in results(out)["trials"]}
    assert all(t["status"] == "TERMINATED" for t in resumed.values())
    assert resumed[1]["evaluations"] >= 1 and resumed[1]["global_step"] >= 3000
    assert (finished_run / "last.pt").stat().st_mtime_ns == stamp  # not trained again
    assert resumed[0]["best_score"] == stopped[0]["best_score"]


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("[sweep]\nseeds = 0\n", "[sweep].seeds: expected a count >= 1"),
        ("[sweep]\nscheduler = 'pbt'\n", "[sweep].scheduler: expected one of fifo, asha"),
        ("[agent]\nlearning_rat = 0.1\n", "[agent].learning_rat: unknown key"),
        ("[agent]\nlearning_rate = { loguniform = [0, 1] }\n", "expected 0 < low < high"),
        ("[agent]\nbatch_size = { uniform = [1, 2] }\n", "only float fields take a range"),
        ("[agent]\nbatch_size = { grid = [64, 'x'] }\n", "[agent].batch_size: expected an integer"),
        ("[agent]\ngamma = { grid = [0.9, 2.0] }\n", "gamma: expected a number in [0, 1]"),
        ("[agent]\ngamma = { random = [0.9] }\n", "a search table has one key"),
        ("[env]\nspeed_mps = { choice = [] }\n", "[env].speed_mps.choice: expected a non-empty"),
        ("[env]\nrandom_spawn = false\n", "[env].random_spawn: unknown key"),
        ("[train]\neval_episodes = 0\n", "[train].eval_episodes: expected >= 1"),
        ("[train]\nseed = 3\n", "[train].seed: unknown key"),
        ("[tune]\n", "[tune]: unknown key"),
        ("[sweep\n", "not valid TOML"),
    ],
)
def test_a_bad_sweep_file_is_one_line_and_exit_2(tmp_path, capsys, text, expected):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert main(["sweep", "--config", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(path) in err and expected in err, err
    assert not (tmp_path / "out").exists()


def test_the_example_sweep_file_is_valid_and_the_cli_does_not_import_ray():
    from memphis_sumo.tune.space import load_sweep

    spec = load_sweep(REPO / "sweeps" / "example.toml")
    assert set(spec.searched()) == {"agent.learning_rate", "env.yaw_rate_deg_s"}
    code = (
        "import sys, memphis_sumo, memphis_sumo.cli as cli, memphis_sumo.tune.space\n"
        "try:\n    cli.main(['sweep', '--help'])\nexcept SystemExit:\n    pass\n"
        "assert 'ray' not in sys.modules, 'ray imported'"
    )
    done = subprocess.run([PYTHON, "-c", code], env=env_with_repo(), capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "shared storage" in done.stdout


@pytest.mark.slow
def test_compare_on_ray_gives_the_sequential_runs_results(tmp_path):
    """Same seeds, an episode budget (a wall-time budget would make both non-deterministic):
    `--engine ray` trains and evaluates every run exactly as `--engine local` does."""
    from memphis_sumo.experiments.compare import CompareConfig, run_compare

    config = CompareConfig(
        seeds=1,
        algos=("dqn", "vanilla-nn"),
        episodes=4,
        minutes_per_run=30.0,
        max_episode_steps=100,
        eval_episodes=1,
    )
    said: dict[str, list[str]] = {"local": [], "ray": []}
    for engine in ("local", "ray"):
        out = tmp_path / engine
        run_compare(
            config, out, progress_bar=False, print_status=said[engine].append, engine=engine
        )
    assert any("engine ray: 2 runs as trials" in m for m in said["ray"])

    def per_run(engine: str) -> list[dict]:
        runs = json.loads((tmp_path / engine / "report" / "results.json").read_text())["runs"]
        return [{k: v for k, v in r.items() if k != "dir"} for r in runs]

    assert per_run("ray") == per_run("local")
    for name in ("dqn-0", "vanilla-nn-0"):
        local, ray = (tmp_path / e / "runs" / name for e in ("local", "ray"))
        assert (ray / "eval.json").read_text() == (local / "eval.json").read_text()
        rows = [
            [line.rsplit(",", 1)[0] for line in (d / "episodes.csv").read_text().splitlines()]
            for d in (local, ray)
        ]  # every column but elapsed_s (the last)
        assert rows[0] == rows[1] and len(rows[0]) == 5


def test_asha_acts_on_the_periodic_evaluations(tmp_path):
    """`scheduler = "asha"`: one Tune iteration per periodic evaluation, up to all of a trial's."""
    from ray.tune.schedulers import ASHAScheduler

    from memphis_sumo.tune.runner import _scheduler
    from memphis_sumo.tune.space import load_sweep

    path = sweep_file(tmp_path, "asha", steps=1200)
    path.write_text(path.read_text().replace("[sweep]\n", '[sweep]\nscheduler = "asha"\n'))
    spec = load_sweep(path)
    scheduler = _scheduler(spec)
    assert isinstance(scheduler, ASHAScheduler)
    assert spec.max_evaluations() == 1200 // 300 + 1  # periodic ones and the final one
    assert scheduler._time_attr == "training_iteration" and scheduler._max_t == 5
    assert _scheduler(load_sweep(sweep_file(tmp_path, "fifo"))) is None


def test_the_seeds_of_a_random_point_share_its_values(tmp_path):
    """Random fields are drawn once per sample (from sample_seed), then crossed with the seeds,
    so the best config's mean over seeds averages runs of one config."""
    from memphis_sumo.tune.space import load_sweep

    agent = "learning_rate = { loguniform = [1e-4, 1e-2] }\nbatch_size = { choice = [32, 64] }"
    path = sweep_file(tmp_path, "rand", seeds="[0, 1]", agent=agent)
    path.write_text(path.read_text().replace("[sweep]\n", "[sweep]\nnum_samples = 3\n"))
    spec = load_sweep(path)
    points = spec.points()
    assert len(points) == 3 and points == load_sweep(path).points()  # reproducible
    assert all(1e-4 <= p["agent.learning_rate"] <= 1e-2 for p in points)
    assert {p["agent.batch_size"] for p in points} <= {32, 64}
    assert len({p["agent.learning_rate"] for p in points}) == 3
    space = spec.param_space(None)
    assert space["points"] == points and "learning_rate" not in space["agent"]


def test_a_sweep_trial_takes_the_scenario_files_agent_table_under_its_own_values(tmp_path):
    from memphis_sumo import paths
    from memphis_sumo.tune.trainable import build_run

    scenario = tmp_path / "campus.toml"
    text = (paths.SCENARIOS_DIR / "campus_loop.toml").read_text()
    scenario.write_text(text + "\n[agent]\ndemo_steps = 100\nlearning_rate = 2e-4\n")
    trial = {
        "algo": "dqn", "profile": "tuned", "scenario": str(scenario), "max_episode_steps": None,
        "train": {"episodes": 1}, "seed": 0, "agent": {"learning_rate": 3e-4}, "env": {},
        "points": [{}], "point": 0,
    }  # fmt: skip
    agent = build_run(trial)[0].agent
    assert agent.demo_steps == 100 and agent.learning_rate == 3e-4 and agent.loss == "huber"
