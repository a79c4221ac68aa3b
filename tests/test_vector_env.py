"""MemphisTrackVectorEnv: gymnasium vector semantics (NEXT_STEP autoreset) on the same kernels."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import memphis_sumo  # noqa: F401
from memphis_sumo.envs.actions import LEFT, STRAIGHT
from memphis_sumo.envs.track_env import MemphisTrackEnv
from memphis_sumo.envs.vector_env import MemphisTrackVectorEnv
from memphis_sumo.track.synthetic import ring_track


@pytest.fixture(scope="module")
def ring():
    return ring_track()


def test_make_vec_and_spaces(ring):
    envs = gymnasium.make_vec(
        "MemphisTrack-v0", num_envs=4, vectorization_mode="vector_entry_point", track=ring
    )
    assert isinstance(envs.unwrapped, MemphisTrackVectorEnv)
    assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert envs.single_observation_space.shape == (7,)
    assert envs.observation_space.shape == (4, 7)
    assert envs.action_space.shape == (4,)
    obs, info = envs.reset(seed=0)
    assert envs.observation_space.contains(obs)
    obs, rew, term, trunc, info = envs.step(envs.action_space.sample())
    assert obs.shape == (4, 7) and rew.shape == (4,) and term.dtype == bool
    assert info["progress"].shape == (4,) and info["_progress"].all()
    envs.close()


def test_matches_the_single_env(ring):
    """Car i of the vector env follows the single env exactly from the same pose and actions."""
    poses = ring.circuit.spawn_poses(3, np.random.default_rng(5), True)
    venv = MemphisTrackVectorEnv(3, track=ring)
    vobs, _ = venv.reset(seed=0, options={"poses_m": poses})
    env = MemphisTrackEnv(track=ring)
    actions = np.random.default_rng(1).integers(0, 3, size=(60, 3))
    singles = []
    for i in range(3):
        obs, _ = env.reset(options={"pose_m": poses[i]})
        traj = [(obs, 0.0, False)]
        for k in range(60):
            obs, r, term, _, _ = env.step(int(actions[k, i]))
            traj.append((obs, r, term))
            if term:
                break
        singles.append(traj)
    done = np.zeros(3, bool)
    for k in range(60):
        for i in range(3):
            if not done[i]:
                np.testing.assert_allclose(vobs[i], singles[i][k][0], atol=0)
        vobs, rew, term, trunc, _ = venv.step(actions[k])
        for i in range(3):
            if not done[i]:
                assert rew[i] == singles[i][k + 1][1] and term[i] == singles[i][k + 1][2]
        done |= term
        if done.all():
            break
    assert done.any()  # random steering crashes someone: the crash path was compared too


def test_next_step_autoreset(ring):
    venv = MemphisTrackVectorEnv(2, track=ring, max_episode_steps=1000)
    venv.reset(seed=0)
    ended_at = None
    for k in range(300):
        obs, rew, term, trunc, info = venv.step(np.array([LEFT, STRAIGHT]))
        if term[0]:
            ended_at = k
            assert rew[0] == -20.0 and info["collision"][0]
            break
    assert ended_at is not None and not term[1]
    # the next step ignores car 0's action, respawns it: reward 0, not done, fresh first state
    obs, rew, term, trunc, info = venv.step(np.array([LEFT, STRAIGHT]))
    assert rew[0] == 0.0 and not term[0] and not trunc[0]
    assert info["steps"][0] == 0 and info["progress"][0] == pytest.approx(1.6 / 612.0)
    assert info["x_m"][0] == pytest.approx(101.6) and info["heading_rad"][0] == 0.0
    assert rew[1] == 5.0 and info["steps"][1] == ended_at + 2


def test_autoreset_spawns_where_place_would(ring):
    """Autoreset places cars straight from the pool's arc lengths; `world.place` at the same
    poses (the reset path, with a full progress search) gives the same state."""
    venv = MemphisTrackVectorEnv(64, track=ring, random_spawn=True)
    venv.reset(seed=3)
    idx = np.arange(64, dtype=np.int64)
    venv._spawns.clear()
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    venv._spawns.respawn(idx, rng_a, True)
    respawned = venv.world.state.copy(), venv.world.istate.copy()
    venv._spawns.clear()
    venv.world.place(idx, venv._spawns.take(64, rng_b, True))
    np.testing.assert_allclose(respawned[0], venv.world.state, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(respawned[1], venv.world.istate)
    assert np.ptp(respawned[0][:, 0]) > 10  # spread round the ring, not one pose


def test_truncation_and_lap(ring):
    venv = MemphisTrackVectorEnv(2, track=ring, max_episode_steps=3)
    venv.reset(seed=0)
    for _k in range(3):
        _, _, term, trunc, _ = venv.step(np.array([STRAIGHT, STRAIGHT]))
    assert trunc.all() and not term.any()
    _, rew, term, trunc, info = venv.step(np.array([STRAIGHT, STRAIGHT]))
    assert (rew == 0).all() and not trunc.any() and (info["steps"] == 0).all()


def test_rgb_frames(ring):
    venv = MemphisTrackVectorEnv(2, track=ring, render_mode="rgb_array", render_size_px=200)
    venv.reset(seed=0)
    frames = venv.render()
    assert len(frames) == 2 and frames[0].shape == (127, 200, 3) and frames[0].dtype == np.uint8


def test_batched_and_single_env_report_the_same_info(ring):
    from memphis_sumo.envs.episode import INFO_KEYS

    single = MemphisTrackEnv(track=ring, random_spawn=True)
    vec = MemphisTrackVectorEnv(2, track=ring, random_spawn=True)
    _, info = single.reset(seed=3)
    _, infos = vec.reset(seed=3)
    assert set(INFO_KEYS) <= set(info)
    assert {k for k in infos if not k.startswith("_")} == set(INFO_KEYS)
    for _ in range(300):  # drive both into the wall: the crash shows in both the same way
        _, _, term, _, info = single.step(0)
        _, _, terms, _, infos = vec.step(np.zeros(2, dtype=np.int64))
        if term:
            break
    assert info["collision_type"] == "road" and info["collision_code"] == 1
    assert infos["collision_type"][terms].tolist() == ["road"] * int(terms.sum())
