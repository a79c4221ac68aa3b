"""Speed control on the track (`TrackEnvConfig.speed_control`): nine actions, steer + 3 x speed
change, in the same kernel for both envs, or (`speed_by = "route"`) three, the env keeping the
route's curve-speed profile; the scripted driver slows for bends; a slower car turns round in
less room, so loops the paper's car cannot take become drivable."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from memphis_sumo.agents.priority import priority_actions, priority_bonus
from memphis_sumo.envs.actions import ACCELERATE, BRAKE, KEEP, LEFT, STRAIGHT
from memphis_sumo.envs.observation import ObsLayout, speed_feature
from memphis_sumo.envs.planner import Planner
from memphis_sumo.envs.pure_pursuit import drive_episodes, speed_profile
from memphis_sumo.envs.track_env import MemphisTrackEnv, TrackEnvConfig
from memphis_sumo.envs.vector_env import MemphisTrackVectorEnv
from memphis_sumo.errors import UserError
from memphis_sumo.scenario.factories import make_env
from memphis_sumo.sim import batch
from memphis_sumo.track.synthetic import ring_track

SPEED = {"steering": "rate", "observe_steer": True, "speed_control": True}
SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"


def _action(steer: int, change: int) -> int:
    return steer + 3 * change


def test_brake_and_accelerate_move_the_speed_within_its_bounds_in_both_envs():
    env = MemphisTrackEnv(**SPEED)
    vec = MemphisTrackVectorEnv(2, **SPEED)
    assert env.action_space.n == 9 and vec.single_action_space.n == 9
    assert env.observation_space.shape == (9,) and env.metadata["obs_layout"] == ObsLayout(
        7, 3, 0, 1
    )
    pose = env.world.spawn_poses_m(1, np.random.default_rng(0), False)[0]
    obs, info = env.reset(options={"pose_m": pose})
    vec.reset(options={"poses_m": np.array([pose, pose])})
    assert obs[-1] == pytest.approx(speed_feature(8.0, 8.0))  # it spawns at speed_mps
    c = env.config
    speeds, driven = [], []
    plan = [_action(STRAIGHT, BRAKE)] * 5 + [_action(STRAIGHT, KEEP)] * 2
    plan += [_action(STRAIGHT, ACCELERATE)] * 14
    for action in plan:
        before = info["distance_m"]
        obs, _, terminated, _, info = env.step(action)
        vec_obs, *_ = vec.step(np.array([action, action]))
        assert not terminated
        np.testing.assert_array_equal(vec_obs[0], obs)
        speeds.append(obs[-1] * c.max_speed_mps)
        driven.append(info["distance_m"] - before)
    # 4.5 m/s2 x 0.2 s a step down to the floor, held, then 2.6 m/s2 x 0.2 s up to the top
    np.testing.assert_allclose(speeds[:5], [7.1, 6.2, 5.3, 4.4, 3.5], atol=1e-5)
    np.testing.assert_allclose(speeds[5:7], [3.5, 3.5], atol=1e-5)
    assert speeds[7] == pytest.approx(3.5 + 0.52, abs=1e-5) and speeds[-1] == pytest.approx(8.0)
    np.testing.assert_allclose(driven, np.array(speeds) * c.dt_s, atol=1e-4)  # moves at it
    for _ in range(30):
        obs, *_ = env.step(_action(STRAIGHT, BRAKE))
        if obs[-1] * c.max_speed_mps <= c.min_speed_mps + 1e-9:
            break
    assert obs[-1] * c.max_speed_mps == pytest.approx(c.min_speed_mps)  # no slower


def test_a_slower_car_turns_in_a_tighter_circle():
    """The yaw rate is the car's at any speed, so the turning radius (metres per radian) shrinks
    with the speed: what lets a car that slows down turn round in a narrow street."""
    radius, speed = {}, {}
    for change in (KEEP, BRAKE):
        env = MemphisTrackEnv(**SPEED)
        pose = env.world.spawn_poses_m(1, np.random.default_rng(0), False)[0]
        _, start = env.reset(options={"pose_m": pose})
        for _ in range(3):
            obs, _, _, _, start = env.step(_action(STRAIGHT, change))
        obs, _, _, _, end = env.step(_action(LEFT, KEEP))
        turn = end["heading_rad"] - start["heading_rad"]
        assert turn == pytest.approx(np.radians(90.0) * 0.2 / 3)  # one level of three
        radius[change] = (end["distance_m"] - start["distance_m"]) / turn
        speed[change] = obs[-1] * env.config.max_speed_mps
    assert speed[BRAKE] < 0.7 * speed[KEEP]
    assert radius[BRAKE] / radius[KEEP] == pytest.approx(speed[BRAKE] / speed[KEEP])


def test_the_papers_car_keeps_three_actions_and_no_speed_column():
    env = MemphisTrackEnv()
    assert env.action_space.n == 3 and env.observation_space.shape == (7,)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"0 \(LEFT\), 1 \(RIGHT\) or 2"):
        env.step(_action(STRAIGHT, BRAKE))
    vec = MemphisTrackVectorEnv(2)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="expected values 0"):
        vec.step(np.array([2, 5]))
    fast = MemphisTrackEnv(**SPEED)
    fast.reset(seed=0)
    with pytest.raises(ValueError, match=r"0\.\.8"):
        fast.step(9)


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"min_speed_mps": 0.0}, "min_speed_mps: expected > 0"),
        ({"max_speed_mps": 1.0}, "max_speed_mps: expected >= min_speed_mps"),
        ({"speed_mps": 9.0}, r"speed_mps: expected within \[min_speed_mps, max_speed_mps\]"),
        ({"decel_mps2": -1.0}, "decel_mps2: expected > 0"),
        ({"speed_by": "driver"}, "speed_by: expected 'agent' or 'route'"),
    ],
)
def test_bad_speed_settings_are_named(fields, message):
    with pytest.raises(UserError, match=message):
        MemphisTrackEnv(**SPEED, **fields)


def test_speed_by_route_needs_a_car_whose_speed_can_change():
    with pytest.raises(UserError, match="speed_by: 'route' needs speed_control = true"):
        MemphisTrackEnv(speed_by="route")


def test_the_traffic_env_takes_its_speed_control_from_its_own_action_set():
    with pytest.raises(UserError, match="action_set = 'steer\\+speed'"):
        make_env(SCENARIOS / "light_traffic.toml", speed_control=True)


def test_the_priority_factor_goes_to_every_action_that_steers_as_the_rule():
    layout = ObsLayout(7, 3, 0, 1)
    obs = np.array([[1.0, 1.0, 1.0, 0.5, 0.1, 0.1, 0.1, 0.5, 0.6]], dtype=np.float32)
    rule = int(priority_actions(obs, layout=layout)[0])
    assert rule == LEFT  # the left rays read more free space
    bonus = priority_bonus(obs, 2.0, layout=layout, n_actions=9)[0]
    assert bonus.tolist() == [2.0 if a % 3 == rule else 0.0 for a in range(9)]
    assert priority_bonus(obs, 2.0, layout=layout)[0].tolist() == [2.0, 0.0, 0.0]


def test_layouts_stored_before_the_speed_column_read_without_it():
    assert ObsLayout.from_dict({"rays": 7, "steer_levels": 3, "route": 2}, 10, "x") == ObsLayout(
        7, 3, 2, 0
    )
    assert ObsLayout.from_dict(ObsLayout(7, 3, 2, 1).to_dict(), 11, "x").speed == 1
    with pytest.raises(ValueError, match="'speed': 0 or 1"):
        ObsLayout.from_dict({"rays": 7, "steer_levels": 3, "route": 0, "speed": 2}, 11, "x")


def test_the_speed_profile_slows_for_each_corner_in_braking_distance():
    circuit = ring_track().circuit  # a rectangle: four right-angle corners
    s, v = speed_profile(circuit, np.radians(90.0), 8.0, 2.0, 4.5)
    corners = circuit.s_m[1:-1]
    assert np.interp(corners - 0.5, s, v).max() < 3.0  # a right angle needs a slow car here
    midway = 0.5 * (circuit.s_m[1:] + circuit.s_m[:-1])
    np.testing.assert_allclose(np.interp(midway, s, v), 8.0)  # and the straights none
    assert v.min() >= 2.0 and v[0] == v[-1]
    assert np.all(v[:-1] ** 2 <= v[1:] ** 2 + 2 * 4.5 * np.diff(s) + 1e-9)  # braking reaches each


def test_the_scripted_driver_brakes_for_corners_and_laps_the_campus_loop():
    env = MemphisTrackEnv(random_spawn=True, **SPEED)
    driver = Planner.for_env(env)
    speeds = []
    _, info = env.reset(seed=1000)
    driver.reset()
    while True:
        obs, _, terminated, truncated, info = env.step(driver.act_info(info))
        speeds.append(obs[-1] * env.config.max_speed_mps)
        if terminated or truncated:
            break
    assert info["lap_completed"] and not info["collision"]
    assert min(speeds) < 6.0 and np.median(speeds) == pytest.approx(8.0)  # slows, not always
    infos = drive_episodes(env, driver, 3, seed=1001)
    assert all(i["lap_completed"] and not i["collision"] for i in infos)


ROUTE = {**SPEED, "speed_by": "route"}


def test_speed_by_route_brakes_for_the_corners_itself_and_the_agent_only_steers():
    env = MemphisTrackEnv(random_spawn=True, **ROUTE)
    vec = MemphisTrackVectorEnv(2, random_spawn=True, **ROUTE)
    assert env.action_space.n == 3 and vec.single_action_space.n == 3
    assert env.metadata["obs_layout"] == ObsLayout(7, 3, 0, 1)  # the speed is observed
    s_m, target = env.world.route_speed
    assert target.max() == pytest.approx(8.0) and target.min() < 4.0  # slow for the corners
    driver = Planner.for_env(env)
    assert not driver.speed_control  # it steers; the world keeps the speed
    _, info = env.reset(seed=1000)
    driver.reset()
    before, asked, after = [], [], []
    while True:
        action = driver.act_info(info)
        assert 0 <= action < 3
        before.append(env.world.state[0, batch.SPEED] * env.config.speed_mps)
        asked.append(np.interp(env.world.state[0, batch.S] * env.world.m_per_px, s_m, target))
        obs, _, terminated, truncated, info = env.step(action)
        after.append(obs[-1] * env.config.max_speed_mps)
        if terminated or truncated:
            break
    assert info["lap_completed"] and not info["collision"]
    before, asked, after = np.array(before), np.array(asked), np.array(after)
    assert after.min() < 4.0 and np.median(after) == pytest.approx(8.0)
    # below the profile it accelerates (2.6 m/s2 x 0.2 s), over it by the slack it brakes (4.5)
    low, high = before < asked - 1e-6, before > asked + 0.5 + 1e-6
    assert low.any() and high.any()
    np.testing.assert_allclose(after[low], np.minimum(before[low] + 0.52, 8.0), atol=1e-4)
    np.testing.assert_allclose(after[high], np.maximum(before[high] - 0.9, 2.0), atol=1e-4)
    # the same speed rule in the batched env: the same actions give the same observations
    pose = env.world.spawn_poses_m(1, np.random.default_rng(3), True)[0]
    obs, _ = env.reset(options={"pose_m": pose})
    vec.reset(options={"poses_m": np.array([pose, pose])})
    for action in [STRAIGHT] * 20:
        obs, *_ = env.step(action)
        vec_obs, *_ = vec.step(np.array([action, action]))
        np.testing.assert_array_equal(vec_obs[0], obs)


A10KW = SCENARIOS / "pending" / "a10kw.toml"


def _a10kw_with_speed_control(tmp_path: Path) -> Path:
    """scenarios/pending/a10kw.toml with `speed_control = true` added to its [env] table."""
    braking = tmp_path / "a10kw.toml"
    text = A10KW.read_text()
    assert text.count("random_spawn = true") == 1
    braking.write_text(
        text.replace("random_spawn = true", "random_spawn = true\nspeed_control = true")
    )
    return braking


def test_speed_control_lets_the_sampler_take_loops_that_turn_round_in_a_narrow_street(tmp_path):
    """A10KW's every loop turns round where two one-way halves meet 6 m apart: too tight for
    the paper's car (8.8 m), not for one that slows down."""
    from memphis_sumo.scenario.files import load_scenario

    assert TrackEnvConfig(speed_control=True).u_bend_gap_m() < 6.0 < TrackEnvConfig().u_bend_gap_m()
    with pytest.raises(UserError, match="U-bends narrower than 8.8 m"):
        load_scenario(A10KW).track_config()
    braking = _a10kw_with_speed_control(tmp_path)
    assert len(load_scenario(braking).track_config().edges) > 10


@pytest.mark.slow
def test_the_scripted_driver_laps_the_a10kw_loop_with_speed_control_from_20_spawns(tmp_path):
    from memphis_sumo.experiments.feasibility import lap_counts

    [result] = lap_counts(_a10kw_with_speed_control(tmp_path), episodes=20)
    assert result.laps == 20, result
