"""Traffic envs in worker processes (one SUMO each): a killed worker is restarted, its episode
ends, and training goes on."""

from __future__ import annotations

import dataclasses
import os
import signal

import numpy as np
import pytest

from memphis_sumo import paths
from memphis_sumo.cli import main
from memphis_sumo.envs.actions import STRAIGHT
from memphis_sumo.scenario import factories, load_scenario, make_traffic_vector_env

LIGHT = paths.SCENARIOS_DIR / "light_traffic.toml"


@pytest.fixture(scope="module")
def scenario():
    s = load_scenario(LIGHT)
    return dataclasses.replace(s, traffic=dataclasses.replace(s.traffic, warmup_s=30.0))


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def test_a_killed_worker_is_restarted_and_its_episode_ends(scenario):
    vec = make_traffic_vector_env(scenario, 2, seed=20, local_first=False)
    try:
        obs, _ = vec.reset(seed=[1, 2])
        straight = np.array([STRAIGHT, STRAIGHT])
        for _ in range(3):
            obs, *_ = vec.step(straight)
        killed, other = vec.worker_pids()
        os.kill(killed, signal.SIGKILL)
        before = obs.copy()
        obs, rewards, terminated, truncated, infos = vec.step(straight)
        assert truncated[0] and not terminated[0] and rewards[0] == 0.0
        assert infos["worker_restarted"][0] and not infos["_worker_restarted"][1]
        assert np.array_equal(obs[0], before[0])  # the episode ends where it was
        assert vec.restarts == 1 and vec.worker_pids()[1] == other
        assert vec.worker_pids()[0] != killed
        # next-step autoreset: the restarted worker's fresh episode, the other env unaffected
        obs, rewards, terminated, truncated, infos = vec.step(straight)
        assert rewards[0] == 0.0 and not (terminated[0] or truncated[0])
        assert infos["steps"][0] == 0 and not infos["sumo_error"].any()
        obs, rewards, terminated, truncated, infos = vec.step(straight)
        assert infos["steps"][0] == 1 and (infos["sumo_running"] > 0).all()
        assert vec.restarts == 1
        pids = vec.worker_pids()
    finally:
        vec.close()
    assert all(_gone(pid) for pid in pids)


def test_training_goes_on_when_a_worker_is_killed(tmp_path, scenario, monkeypatch):
    """`train --scenario ... --num-envs 2` with worker 0 killed on the 8th step."""
    made = []
    real = factories.make_traffic_vector_env

    def killing(*args, **kwargs):
        vec = real(*args, **kwargs)
        step, calls = vec.step, [0]

        def step_and_kill(actions):
            calls[0] += 1
            if calls[0] == 8:
                os.kill(vec.worker_pids()[0], signal.SIGKILL)
            return step(actions)

        vec.step = step_and_kill
        made.append(vec)
        return vec

    monkeypatch.setattr(factories, "make_traffic_vector_env", killing)
    text = LIGHT.read_text().replace('out = "../networks/', f'out = "{paths.NETWORKS_DIR}/')
    path = tmp_path / "quick.toml"
    path.write_text(text.replace("warmup_s = 180.0", "warmup_s = 30.0"))
    out = tmp_path / "run"
    argv = ["train", "--algo", "dqn", "--profile", "tuned", "--scenario", str(path),
            "--num-envs", "2", "--episodes", "10", "--max-episode-steps", "40",
            "--eval-every", "100000", "--eval-episodes", "0", "--confirm-episodes", "0",
            "--out", str(out), "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    assert len(made) == 1 and made[0].restarts == 1
    rows = (out / "episodes.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 10


def _steering_lanes():
    """light_traffic_lanes with a short warm-up, the agent steering too ('steer+speed'), so
    random actions end many short episodes."""
    lanes = load_scenario(paths.SCENARIOS_DIR / "light_traffic_lanes.toml")
    traffic = dataclasses.replace(lanes.traffic, warmup_s=30.0, action_set="steer+speed")
    return dataclasses.replace(lanes, traffic=traffic)


def _assert_same_step(got, want, ignore: tuple[str, ...] = ()) -> None:
    """Two vector envs' step results agree: arrays, and every info key, value and dtype."""
    for x, y in zip(got[:4], want[:4], strict=True):
        assert np.array_equal(x, y)
    assert got[4].keys() == want[4].keys()
    for key, value in want[4].items():
        if key not in ignore:
            assert np.array_equal(got[4][key], value), key
            assert got[4][key].dtype == value.dtype, key


def test_a_worker_steps_exactly_as_the_env_in_process():
    """One worker against the same env in this process (gymnasium's SyncVectorEnv, next-step
    autoreset), same seeds and random actions through many short episodes: the worker's unasked
    resets and the batched infos change nothing, nor does a reset called right after an
    episode ended (its queued reset is superseded)."""
    import gymnasium as gym

    lanes = _steering_lanes()
    worker = make_traffic_vector_env(lanes, 1, seed=5, local_first=False, random_spawn=True)
    local = gym.vector.SyncVectorEnv([lambda: factories.make_env(lanes, seed=5, random_spawn=True)])
    rng = np.random.default_rng(0)
    try:
        for seed in (3, 7):
            a, _ = worker.reset(seed=seed)
            b, _ = local.reset(seed=seed)
            assert np.array_equal(a, b)
            episodes = 0
            for _ in range(120):
                actions = rng.integers(0, 9, size=1)
                got, want = worker.step(actions), local.step(actions)
                _assert_same_step(got, want)
                episodes += int(got[2][0] or got[3][0])
                if seed == 3 and episodes == 3:
                    break  # the reset below comes right after an episode ended
            assert episodes >= 3
    finally:
        worker.close()
        local.close()


def test_env_0_in_this_process_steps_as_a_worker_would_and_outlives_a_killed_one(scenario):
    """`local_first` (the default): env 0 steps in this process, env 1 in a worker; both step
    exactly as two envs in this process (gymnasium's SyncVectorEnv) through episode ends, and
    a killed worker is restarted without touching env 0."""
    import gymnasium as gym

    lanes = _steering_lanes()
    vec = make_traffic_vector_env(lanes, 2, seed=5, random_spawn=True)
    sync = gym.vector.SyncVectorEnv(
        [lambda i=i: factories.make_env(lanes, seed=5 + i, random_spawn=True) for i in range(2)]
    )
    rng = np.random.default_rng(1)
    try:
        assert len(vec.worker_pids()) == 1  # env 0 has no process of its own
        a, _ = vec.reset(seed=[3, 4])
        b, _ = sync.reset(seed=[3, 4])
        assert np.array_equal(a, b)
        episodes = 0
        for _ in range(100):
            actions = rng.integers(0, 9, size=2)
            got, want = vec.step(actions), sync.step(actions)
            # this process's libsumo is env 0's: the other envs here use traci
            _assert_same_step(got, want, ignore=("backend",))
            episodes += int((got[2] | got[3]).sum())
        assert episodes >= 3
        [worker] = vec.worker_pids()
        os.kill(worker, signal.SIGKILL)
        obs, rewards, terminated, truncated, infos = vec.step(np.array([STRAIGHT, STRAIGHT]))
        assert truncated[1] and infos["worker_restarted"][1] and not infos["_worker_restarted"][0]
        assert vec.restarts == 1 and vec.worker_pids() != [worker]
        assert not truncated[0] or infos["steps"][0] > 0  # env 0 stepped on as before
    finally:
        vec.close()
        sync.close()
    assert _gone(worker)


@pytest.mark.parametrize("delay_s", [0.0, 0.05])
def test_a_worker_gets_its_command_whether_it_comes_while_polling_or_after(delay_s):
    """`_receive` polls for 10 ms, then blocks: a message sent at once and one sent after the
    polling gave up both arrive, whole and in order."""
    import multiprocessing as mp
    import threading

    from memphis_sumo.envs.traffic_vector import _receive

    parent, child = mp.Pipe()
    sender = threading.Timer(delay_s, lambda: (parent.send(("step", 1)), parent.send(("step", 2))))
    sender.start()
    try:
        assert _receive(child, 0.01) == ("step", 1)
        assert _receive(child, 0.0) == ("step", 2)
    finally:
        sender.join()
        parent.close()
        child.close()
