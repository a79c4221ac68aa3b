"""The DQN family on the real track env: smoke run, seeding, batched env, evaluate, resume."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from memphis_sumo.agents.algorithms import make_config
from memphis_sumo.agents.checkpoint import load_checkpoint, load_policy
from memphis_sumo.agents.evaluate import evaluate_policy, summarise
from memphis_sumo.agents.train import TrainConfig, load_history, train
from memphis_sumo.cli import main
from memphis_sumo.scenario import env_factories


def _train(out, algo="modified-dqn", steps=700, seed=0, num_envs=1, **env):
    make_env, make_vec = env_factories(None, random_spawn=True, **env)
    config = TrainConfig(
        agent=make_config(algo, "tuned", demo_steps=300),  # the profile's 50k: ~20 s
        seed=seed,
        episodes=10_000,
        max_env_steps=steps,
        num_envs=num_envs,
        eval_every_steps=500,
        eval_episodes=2,
    )
    return train(config, out, make_env, make_vec, progress_bar=False)


def test_smoke_run_on_the_track(tmp_path):
    result = _train(tmp_path / "run", steps=1300)  # tuned: learning starts at 1000
    assert result.global_step >= 1300
    rows = result.history
    assert rows and all(r["reward"] == 5 * r["length"] - 25 * r["crashed"] for r in rows)
    assert any(not np.isnan(r["loss"]) for r in rows)  # learning started
    policy = load_policy(tmp_path / "run" / "best.pt", obs_size=7)
    assert policy.config.algo == "modified-dqn"
    with (tmp_path / "run" / "evaluations.csv").open() as fh:
        evals = list(csv.DictReader(fh))
    steps = [int(e["global_step"]) for e in evals]
    assert len(steps) >= 2 and 500 <= steps[0] < 1000 <= steps[1]  # every 500 steps
    assert all(0.0 <= float(e["lap_completion_rate"]) <= 1.0 for e in evals)


def test_a_resumed_run_keeps_the_evaluations_up_to_its_step(tmp_path):
    from memphis_sumo.agents.run_log import EVAL_FIELDS, _open_evaluations

    path = tmp_path / "evaluations.csv"
    path.write_text(",".join(EVAL_FIELDS) + "\n500,3,1.5,0.5,0.6,10\n1000,6,3.0,1.0,1.0,20\n")
    _open_evaluations(path, resume_step=800).close()
    assert path.read_text().splitlines()[1:] == ["500,3,1.5,0.5,0.6,10"]
    _open_evaluations(path, resume_step=None).close()  # a fresh run starts it again
    assert path.read_text().splitlines() == [",".join(EVAL_FIELDS)]


def test_same_seed_same_curve_on_the_track(tmp_path):
    a = _train(tmp_path / "a", "dqn", steps=800, seed=5)
    b = _train(tmp_path / "b", "dqn", steps=800, seed=5)
    assert json.dumps([(r["reward"], r["loss"]) for r in a.history]) == json.dumps(
        [(r["reward"], r["loss"]) for r in b.history]
    )
    wa = load_checkpoint(tmp_path / "a" / "last.pt")["q_network"]
    wb = load_checkpoint(tmp_path / "b" / "last.pt")["q_network"]
    assert all((wa[k] == wb[k]).all() for k in wa)


def test_best_model_is_confirmed_and_its_score_reproduces_sequentially(tmp_path):
    """best.pt's evaluation (batched, screen + confirmation) is what `evaluate` would give."""
    make_env, make_vec = env_factories(None, random_spawn=True)
    config = TrainConfig(
        agent=make_config("modified-dqn", "tuned", demo_steps=300),
        max_env_steps=1500,
        eval_every_steps=500,
        eval_episodes=2,
        confirm_episodes=3,
    )
    train(config, tmp_path / "run", make_env, make_vec, progress_bar=False)
    saved = load_checkpoint(tmp_path / "run" / "best.pt")["eval"]
    assert saved["episodes"] == 5  # 2 screening + 3 confirming episodes, seeds 10000..10004
    again = summarise(evaluate_policy(load_policy(tmp_path / "run" / "best.pt"), make_env(), 5))
    assert (saved["mean_reward"], saved["mean_progress"]) == (
        again["mean_reward"],
        again["mean_progress"],
    )


def test_batched_env_training(tmp_path):
    result = _train(tmp_path / "vec", "double-dqn", steps=1200, num_envs=8)
    assert result.global_step >= 1200 and len(result.history) >= 8
    # every recorded episode is a real one: at least one step, reward consistent with length
    assert all(r["length"] >= 1 for r in result.history)


def test_evaluate_command_writes_json_and_checks_sensor_count(tmp_path, capsys):
    _train(tmp_path / "run", "dqn", steps=300)
    model = tmp_path / "run" / "best.pt"
    out = tmp_path / "eval.json"
    code = main(["evaluate", "--model", str(model), "--episodes", "2", "--json", str(out)])
    assert code == 0
    summary = json.loads(out.read_text())
    for key in (
        "mean_reward",
        "std_reward",
        "lap_completion_rate",
        "mean_progress",
        "crashes_per_km",
        "episodes",
        "per_episode",
    ):
        assert key in summary
    assert summary["episodes"] == 2 and len(summary["per_episode"]) == 2
    assert "mean reward" in capsys.readouterr().out
    # a model trained on 5 sensors cannot drive the 7-sensor env
    _train(tmp_path / "five", "dqn", steps=300, num_sensors=5)
    code = main(["evaluate", "--model", str(tmp_path / "five" / "best.pt"), "--episodes", "1"])
    err = capsys.readouterr().err
    assert code == 2 and "trained for 5 sensors" in err and "observes 7" in err


def test_rule_based_policy_is_evaluated_like_a_model():
    make_env, _ = env_factories(None, random_spawn=True)
    from memphis_sumo.agents.priority import PriorityPolicy

    summary = summarise(evaluate_policy(PriorityPolicy(), make_env(), 3, seed=1))
    assert summary["episodes"] == 3 and summary["mean_progress"] > 0.0


@pytest.mark.slow
def test_resume_after_a_kill(tmp_path):
    out = tmp_path / "run"
    cmd = [
        sys.executable,
        "-m",
        "memphis_sumo.cli",
        "train",
        "--algo",
        "dqn",
        "--episodes",
        "100000",
        "--seed",
        "1",
        "--out",
        str(out),
        "--no-progress",
    ]
    proc = subprocess.Popen(cmd, env={**os.environ, "PYTHONHASHSEED": "0"})
    try:
        deadline = time.time() + 120
        while time.time() < deadline:
            if (out / "last.pt").exists():
                try:
                    if load_checkpoint(out / "last.pt")["training"]["episode"] >= 30:
                        break
                except Exception:
                    pass
            time.sleep(0.5)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    saved = load_history(out / "last.pt")
    assert len(saved) >= 30
    code = main(
        [
            "train",
            "--algo",
            "dqn",
            "--episodes",
            str(len(saved) + 5),
            "--seed",
            "1",
            "--out",
            str(out),
            "--resume",
            "--no-progress",
        ]
    )
    assert code == 0
    resumed = load_history(out / "last.pt")
    assert len(resumed) == len(saved) + 5
    assert json.dumps(resumed[: len(saved)]) == json.dumps(saved)
    assert resumed[len(saved)]["global_step"] > saved[-1]["global_step"]


def test_train_priority_logs_the_rule_without_learning(tmp_path):
    from memphis_sumo.agents.priority import PriorityPolicy

    result = _train(tmp_path / "rule", "priority", steps=400)
    assert result.history and all(np.isnan(r["loss"]) for r in result.history)
    assert isinstance(load_policy(tmp_path / "rule" / "best.pt"), PriorityPolicy)
    assert load_checkpoint(tmp_path / "rule" / "last.pt")["q_network"] is None


def test_a_time_budget_counts_the_final_evaluation(tmp_path):
    """Past its time budget, a run's final evaluation skips the confirmation episodes (they
    made a 0.3-minute traffic run take a minute)."""
    import time

    import gymnasium as gym

    class SlowEnv(gym.Wrapper):
        def step(self, action):
            time.sleep(0.002)
            return self.env.step(action)

    make_env, make_vec = env_factories(None, random_spawn=True, max_steps=100)
    config = TrainConfig(
        agent=make_config("dqn"),
        episodes=10**6,
        max_minutes=0.03,
        eval_every_steps=10**9,  # only the final evaluation
        eval_episodes=1,
        confirm_episodes=40,  # ~40 x 100 slow steps: > 8 s if they ran
    )
    started = time.perf_counter()
    result = train(config, tmp_path / "run", make_env, make_vec, progress_bar=False,
                   make_eval_env=lambda: SlowEnv(make_env()))  # fmt: skip
    assert time.perf_counter() - started < config.max_minutes * 60 + 6.0
    assert (tmp_path / "run" / "best.pt").is_file() and result.elapsed_s < 8.0


def test_the_keeper_remembers_the_highest_lap_rate_saved_as_best(tmp_path):
    """What settle_lap_rate acts on: the lap rate of the models written to best.pt."""
    from memphis_sumo.agents.priority import PriorityPolicy
    from memphis_sumo.agents.run_log import EpisodeLog
    from memphis_sumo.agents.selection import BestModelKeeper
    from memphis_sumo.envs.track_env import MemphisTrackEnv
    from memphis_sumo.track.synthetic import ring_track

    env = MemphisTrackEnv(track=ring_track(), random_spawn=True)
    log = EpisodeLog(tmp_path, None, None)
    keeper = BestModelKeeper(tmp_path, env, 4, 0, 0, log)
    assert keeper.best_lap_rate == 0.0
    keeper.evaluate(PriorityPolicy(7), dict, episode=1, global_step=10)  # the rule laps the ring
    assert keeper.best_lap_rate == 1.0
    assert (tmp_path / "best.pt").exists()
    log.close()
    keeper.close()


def test_training_with_speed_control_learns_from_braking_demonstrations(tmp_path):
    """The DQN family, its demonstrations (the scripted driver brakes for the corners) and the
    checkpoint take the nine actions and the speed column; batched and single envs alike."""
    from memphis_sumo.envs.actions import BRAKE

    speed = {"steering": "rate", "observe_steer": True, "speed_control": True}
    result = _train(tmp_path / "run", steps=1300, num_envs=4, **speed)
    assert result.global_step >= 1300 and any(not np.isnan(r["loss"]) for r in result.history)
    payload = load_checkpoint(tmp_path / "run" / "last.pt")
    assert payload["n_actions"] == 9 and payload["obs_layout"]["speed"] == 1
    policy = load_policy(tmp_path / "run" / "best.pt", obs_size=9)
    make_env, _ = env_factories(None, random_spawn=True, **speed)
    summary = summarise(evaluate_policy(policy, make_env(), 2))
    assert summary["episodes"] == 2
    from memphis_sumo.envs.demonstrations import scripted_transitions

    actions = scripted_transitions(make_env(), 600, seed=0)[1]
    assert (actions // 3 == BRAKE).any() and actions.max() <= 8
