"""MemphisTraffic-v0 with real SUMO (libsumo and traci) on the light-traffic scenario's network."""

from __future__ import annotations

import dataclasses
import math
import os
import signal
import time

import gymnasium
import numpy as np
import pytest

from memphis_sumo import paths
from memphis_sumo.envs.actions import LEFT, STRAIGHT
from memphis_sumo.envs.traffic_env import EGO_ID, FASTER, SLOWER, MemphisTrafficEnv
from memphis_sumo.scenario import load_scenario, make_env, make_traffic_vector_env
from memphis_sumo.sim import batch
from memphis_sumo.sumo.backend import live_sumo_pids

LIGHT = paths.SCENARIOS_DIR / "light_traffic.toml"


@pytest.fixture(scope="module")
def scenario():
    """Light traffic with a short warm-up, so each SUMO start costs well under a second."""
    s = load_scenario(LIGHT)
    return dataclasses.replace(s, traffic=dataclasses.replace(s.traffic, warmup_s=60.0))


def make(scenario, **traffic_changes):
    if traffic_changes:
        scenario = dataclasses.replace(
            scenario, traffic=dataclasses.replace(scenario.traffic, **traffic_changes)
        )
    return make_env(scenario)


_DIST: dict[int, np.ndarray] = {}


def _distance_px(track) -> np.ndarray:
    """Distance (px) of each pixel to the nearest non-drivable one (cached per track)."""
    from memphis_sumo.sim.distance import distance_field

    if id(track.mask) not in _DIST:
        _DIST[id(track.mask)] = distance_field(track.mask)
    return _DIST[id(track.mask)]


def place_behind(env, gap_m: float, oncoming: bool = False) -> str:
    """Put our car `gap_m` behind the centre of a SUMO vehicle on the circuit, same heading
    (or, `oncoming`, `gap_m` ahead of its front bumper, facing it).

    Picks a vehicle whose centre and our new centre both lie well inside the drivable mask,
    so the only thing to hit is the vehicle. Returns its id.
    """
    api = env.backend._api
    tf = env.track.transform
    dist = _distance_px(env.track)
    for vid in api.vehicle.getIDList():
        if vid == EGO_ID:
            continue
        fx, fy = api.vehicle.getPosition(vid)
        h = math.radians(90.0 - api.vehicle.getAngle(vid))
        half = 0.5 * api.vehicle.getLength(vid)
        points = [(fx - half * math.cos(h), fy - half * math.sin(h))]
        back = -gap_m if oncoming else half + gap_m
        points.append((fx - back * math.cos(h), fy - back * math.sin(h)))
        px = [tf.xy_to_px(x, y) for x, y in points]
        if all(
            0 <= int(r) < dist.shape[0]
            and 0 <= int(c) < dist.shape[1]
            and dist[int(r), int(c)] >= 3
            for c, r in px
        ):
            cx, cy = px[1]
            env.world.state[0, batch.X], env.world.state[0, batch.Y] = float(cx), float(cy)
            env.world.state[0, batch.H] = h + math.pi if oncoming else h
            return vid
    pytest.skip("no SUMO vehicle on the circuit right now")


@pytest.fixture
def env(scenario):
    e = make(scenario)
    yield e
    e.close()


def test_same_spaces_and_reward_as_the_track_env(env, scenario):
    track_env = gymnasium.make("MemphisTrack-v0", config=env.config)
    try:
        assert env.observation_space == track_env.observation_space
        assert env.action_space == track_env.action_space == gymnasium.spaces.Discrete(3)
    finally:
        track_env.close()
    obs, info = env.reset(seed=0)
    assert obs.shape == (7,) and obs.dtype == np.float32
    assert env.observation_space.contains(obs)
    # warm-up: traffic was simulated before the ego entered
    assert env.backend.time_s() == pytest.approx(60.0 + 0.2, abs=1e-6)
    assert info["sumo_running"] > 5
    for key in ("progress", "collision_type", "collision_vehicle", "vehicles_nearby",
                "sumo_running", "sumo_teleported", "sumo_error"):  # fmt: skip
        assert key in info
    obs, reward, terminated, truncated, info = env.step(STRAIGHT)
    if not terminated:
        assert reward == 5.0
    assert info["progress"] > 0


def test_ego_pose_is_pushed_into_sumo(env):
    env.reset(seed=1)
    for action in (STRAIGHT, LEFT, STRAIGHT):
        _, _, terminated, truncated, info = env.step(action)
        assert not (terminated or truncated)
    api = env.backend._api
    x_m, y_m, h = info["x_m"], info["y_m"], info["heading_rad"]
    half = 0.5 * env.config.car_length_m
    fx, fy = api.vehicle.getPosition(EGO_ID)  # SUMO position = front bumper centre
    assert fx == pytest.approx(x_m + half * math.cos(h), abs=1e-6)
    assert fy == pytest.approx(y_m + half * math.sin(h), abs=1e-6)
    assert api.vehicle.getAngle(EGO_ID) == pytest.approx((90.0 - math.degrees(h)) % 360.0)
    assert api.vehicle.getSpeed(EGO_ID) == pytest.approx(env.config.speed_mps, rel=0.05)
    # the running count kept from SUMO's per-step departed/arrived numbers is exact
    for _ in range(100):
        _, _, terminated, truncated, info = env.step(STRAIGHT)
        if terminated or truncated:
            break
    assert info["sumo_running"] == env.backend.running_count()


def test_nearby_vehicles_become_pixel_rectangles(env):
    env.reset(seed=2)
    vid = place_behind(env, 20.0)
    _, _, _, _, info = env.step(STRAIGHT)
    assert vid in env._obstacle_ids
    api = env.backend._api
    tf = env.track.transform
    obstacles = env._obstacles()
    assert obstacles.shape == (len(env._obstacle_ids), 5) and EGO_ID not in env._obstacle_ids
    assert info["vehicles_nearby"] == len(env._obstacle_ids)
    for row, vid in zip(obstacles, env._obstacle_ids, strict=True):
        fx, fy = api.vehicle.getPosition(vid)
        length, width = api.vehicle.getLength(vid), api.vehicle.getWidth(vid)
        h = math.radians(90.0 - api.vehicle.getAngle(vid))
        cx, cy = tf.xy_to_px(fx - 0.5 * length * math.cos(h), fy - 0.5 * length * math.sin(h))
        assert row[0] == pytest.approx(float(cx), abs=1e-6)
        assert row[1] == pytest.approx(float(cy), abs=1e-6)
        assert math.cos(row[2] - h) == pytest.approx(1.0)
        assert row[3] == pytest.approx(0.5 * length / tf.m_per_px)
        assert row[4] == pytest.approx(0.5 * width / tf.m_per_px)


def test_driving_into_a_vehicle_is_a_vehicle_collision(env):
    env.reset(seed=3)
    vid = place_behind(env, 1.0)  # overlapping its rear half: the next step hits it
    obs, reward, terminated, truncated, info = env.step(STRAIGHT)
    assert terminated and not truncated
    assert reward == -20.0
    assert info["collision_type"] == "vehicle"
    assert info["collision_vehicle"] == vid
    assert info["collision_oncoming"] is False


def test_head_on_collision_is_flagged_oncoming(env):
    env.reset(seed=3)
    vid = place_behind(env, 1.0, oncoming=True)
    _, reward, terminated, _, info = env.step(STRAIGHT)
    assert terminated and reward == -20.0
    assert info["collision_vehicle"] == vid
    assert info["collision_oncoming"] is True


def test_ray_sees_a_vehicle_ahead(env):
    env.reset(seed=4)
    tf = env.track.transform
    vid = place_behind(env, 14.0)  # ~12 m from its rear: the middle ray reads it, not the road
    obs, *_ = env.step(STRAIGHT)
    middle_px = obs[3] * env.config.max_range_px
    assert vid in env._obstacle_ids
    assert middle_px * tf.m_per_px < 16.0  # about 12 m, minus this step's relative motion


@pytest.mark.parametrize("backend", ["libsumo", "traci"])
def test_sumo_error_ends_episode_and_reset_recovers(scenario, backend):
    env = make(scenario, backend=backend)
    try:
        env.reset(seed=5)
        if backend == "traci":
            pid = env.backend.pid
            os.kill(pid, signal.SIGKILL)  # a crashed sumo
            time.sleep(0.2)
        else:
            env.backend.remove(EGO_ID)  # a vanished vehicle
        obs, reward, terminated, truncated, info = env.step(STRAIGHT)
        assert truncated and not terminated
        assert info["sumo_error"] and info["sumo_error_message"]
        assert env.observation_space.contains(obs)
        obs, info = env.reset()
        assert not info["sumo_error"] and info["sumo_running"] > 0
        _, _, _, _, info = env.step(STRAIGHT)
        assert not info["sumo_error"]
        if backend == "traci":
            assert env.backend.pid != pid
    finally:
        env.close()


def test_close_and_reset_leave_no_sumo_process(scenario):
    env = make(scenario, backend="traci")
    net = str(env.net_file)
    env.reset(seed=6)
    first = env.backend.pid
    env.reset(seed=7)  # a seeded reset restarts SUMO: the old process must be gone
    second = env.backend.pid
    assert first != second
    live = live_sumo_pids(net)
    assert second in live and first not in live
    env.close()
    assert second not in live_sumo_pids(net)


def test_same_seed_same_episode_on_both_backends(scenario):
    runs = []
    for backend in ("libsumo", "traci"):
        env = make(scenario, backend=backend)
        try:
            obs, info = env.reset(seed=11)
            trace = [obs]
            for i in range(60):
                obs, reward, terminated, truncated, info = env.step([LEFT, STRAIGHT][i % 2])
                trace.append(obs)
                if terminated or truncated:
                    break
            runs.append((np.array(trace), info["sumo_running"], info["vehicles_nearby"]))
        finally:
            env.close()
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert runs[0][1:] == runs[1][1:]


def test_speed_action_set(scenario):
    env = make(scenario, speed_actions=True)
    try:
        assert env.action_space == gymnasium.spaces.Discrete(5)
        env.reset(seed=8)
        base = env.config.speed_mps
        _, _, _, _, info = env.step(FASTER)
        assert info["speed_mps"] == pytest.approx(base + 1.0)
        d0 = info["distance_m"]
        _, _, _, _, info = env.step(STRAIGHT)
        assert info["distance_m"] - d0 == pytest.approx((base + 1.0) * env.config.dt_s)
        for _ in range(20):
            _, _, _, _, info = env.step(SLOWER)
        assert info["speed_mps"] == pytest.approx(env.traffic.min_speed_mps)
        with pytest.raises(ValueError, match="FASTER"):
            env.step(5)
    finally:
        env.close()


def test_gymnasium_make_with_a_scenario_file():
    env = gymnasium.make("MemphisTraffic-v0", scenario=str(LIGHT), max_steps=5)
    try:
        obs, info = env.reset(seed=0)
        steps = 0
        truncated = terminated = False
        while not (terminated or truncated):
            obs, reward, terminated, truncated, info = env.step(STRAIGHT)
            steps += 1
        assert steps <= 5 and info["backend"] == "libsumo"
    finally:
        env.close()


def test_two_traffic_envs_in_parallel_subprocesses(scenario):
    vec = make_traffic_vector_env(scenario, 2, seed=20, local_first=False)
    try:
        obs, infos = vec.reset(seed=[1, 2])
        assert obs.shape == (2, 7)
        for _ in range(10):
            obs, rewards, terms, truncs, infos = vec.step(np.array([STRAIGHT, STRAIGHT]))
        assert obs.shape == (2, 7)
        assert (infos["sumo_running"] > 0).all()
        assert not infos["sumo_error"].any()
    finally:
        vec.close()


def test_spawns_keep_clear_of_sumo_vehicles(env):
    clearance_px = env.traffic.spawn_clearance_m / env.track.transform.m_per_px
    for seed in range(30, 36):
        _, info = env.reset(seed=seed)
        assert info["collision_type"] is None
        x, y, _ = env.pose_px()
        for row in env._obstacles():
            reach = env.world.kernel_params[batch.P_HALF_LENGTH_PX] + row[3] + clearance_px
            assert math.hypot(row[0] - x, row[1] - y) >= reach


def test_ego_gone_between_episodes_is_reinserted(env):
    env.reset(seed=40)
    env.step(STRAIGHT)
    env.backend.remove(EGO_ID)  # e.g. SUMO removed it after the episode ended
    assert EGO_ID not in env.backend.vehicle_ids()
    restarts = env.sumo_restarts
    env.reset()
    _, _, _, _, info = env.step(STRAIGHT)
    assert not info["sumo_error"]
    assert EGO_ID in env.backend.vehicle_ids()
    assert env.sumo_restarts == restarts  # the traffic went on: no SUMO restart needed


def test_gymnasium_env_checker_passes(env):
    from gymnasium.utils.env_checker import check_env

    check_env(env, skip_render_check=True)


@pytest.mark.parametrize("backend", ["libsumo", "traci"])
def test_sumo_that_cannot_start_is_a_clear_error(scenario, tmp_path, backend):
    from memphis_sumo.sumo.backend import SumoError

    routes = tmp_path / "broken.rou.xml"
    routes.write_text('<routes><vehicle id="x" depart="0"><route edges="nope"/></vehicle></routes>')
    env = MemphisTrafficEnv(
        net_file=scenario.net_file(),
        routes_file=routes,
        traffic=dataclasses.replace(scenario.traffic, backend=backend),
        config=scenario.env_config(),
    )
    try:
        with pytest.raises(SumoError, match="SUMO cannot start this scenario"):
            env.reset(seed=0)
    finally:
        env.close()
    assert not live_sumo_pids(str(routes))


def test_warm_up_runs_once_per_seed_and_replays_exactly(env):
    from memphis_sumo.sumo.backend import sumo_args
    from memphis_sumo.sumo.warm_states import warm_state_file

    seed = 4242
    args = sumo_args(str(env.net_file), str(env.routes_file), step_length_s=env.config.dt_s,
                     seed=seed)  # fmt: skip
    state = warm_state_file(args, int(round(env.traffic.warmup_s / env.config.dt_s)))
    state.unlink(missing_ok=True)
    traces = []
    for _ in range(2):  # first: simulate the warm-up and save it; second: load the saved state
        obs, info = env.reset(seed=seed)
        trace = [obs]
        for i in range(40):
            obs, _, terminated, truncated, info = env.step([STRAIGHT, LEFT][i % 2])
            trace.append(obs)
            if terminated or truncated:
                break
        traces.append((np.array(trace), info["sumo_running"]))
        assert state.is_file()
    np.testing.assert_array_equal(traces[0][0], traces[1][0])
    assert traces[0][1] == traces[1][1]
