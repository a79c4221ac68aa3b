"""MemphisTrack-v0: spaces, the paper's reset, rewards, termination, determinism, check_env."""

from __future__ import annotations

import dataclasses
import math

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import memphis_sumo  # noqa: F401  (registers the envs)
from memphis_sumo.envs.actions import LEFT, RIGHT, STRAIGHT
from memphis_sumo.envs.track_env import MemphisTrackEnv, TrackEnvConfig
from memphis_sumo.errors import UserError
from memphis_sumo.track import ensure_track
from memphis_sumo.track.synthetic import ring_track


@pytest.fixture(scope="module")
def ring():
    return ring_track()


@pytest.fixture(scope="module")
def campus():
    return ensure_track()


def test_spaces_and_first_observation(ring):
    env = MemphisTrackEnv(track=ring)
    assert env.action_space == gymnasium.spaces.Discrete(3)
    assert env.observation_space.shape == (7,) and env.observation_space.dtype == np.float32
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    # fixed start: s = 0 on the ring's bottom edge heading east, after one do-nothing step
    assert info["x_m"] == pytest.approx(100.0 + 1.6) and info["y_m"] == pytest.approx(3.5)
    assert info["heading_rad"] == pytest.approx(0.0)
    assert info["distance_m"] == pytest.approx(1.6) and info["steps"] == 0
    # symmetric corridor: left and right sensors mirror each other; the middle one sees the
    # far wall: ring x_max 200 m, car front at 101.6 + 2.25 m, 0.5 m/px, /1000
    np.testing.assert_allclose(obs, obs[::-1], atol=1e-6)
    assert obs[3] == pytest.approx((200.0 - 103.85) / 0.5 / 1000.0, abs=1e-5)
    for key in (
        "lap_completed",
        "progress",
        "distance_m",
        "x_m",
        "y_m",
        "heading_rad",
        "collision",
        "collision_type",
        "collision_code",
        "reward_step",
        "reward_crash",
    ):
        assert key in info


def test_rewards_crash_and_termination(ring):
    env = MemphisTrackEnv(track=ring)
    env.reset(seed=0)
    obs, r, term, trunc, info = env.step(STRAIGHT)
    assert r == 5.0 and not term and not trunc and info["reward_step"] == 5.0
    total = 0.0
    for _ in range(200):  # turning left forever hits the inner wall of the ring
        obs, r, term, trunc, info = env.step(LEFT)
        total += r
        if term:
            break
    assert term and r == -20.0 and info["collision"] and info["collision_type"] == "road"
    assert (info["reward_step"], info["reward_crash"]) == (0.0, -20.0)
    assert info["collision_code"] == 1


def test_steering_direction(ring):
    env = MemphisTrackEnv(track=ring)
    _, i0 = env.reset(seed=0)
    _, _, _, _, i1 = env.step(LEFT)
    assert i1["heading_rad"] == pytest.approx(math.radians(90.0 * 0.2))
    assert i1["y_m"] > i0["y_m"]  # heading east, turning left goes north
    env.reset(seed=0)
    _, _, _, _, i2 = env.step(RIGHT)
    assert i2["heading_rad"] == pytest.approx(-math.radians(18.0))


def test_truncation(ring):
    env = MemphisTrackEnv(track=ring, max_steps=5)
    env.reset(seed=0)
    for k in range(5):
        _, _, term, trunc, _ = env.step(STRAIGHT)
        assert not term
        assert trunc == (k == 4)


def test_same_seed_same_episode(ring):
    env = MemphisTrackEnv(track=ring, random_spawn=True)
    runs = []
    for _ in range(2):
        obs, info = env.reset(seed=42)
        rng = np.random.default_rng(0)
        traj = [obs]
        for _ in range(30):
            obs, *_ = env.step(int(rng.integers(3)))
            traj.append(obs)
        runs.append(np.array(traj))
    np.testing.assert_array_equal(runs[0], runs[1])
    other, _ = env.reset(seed=43)
    assert not np.array_equal(other, runs[0][0])


def test_lap_completes_and_ends_the_episode(ring):
    from memphis_sumo.envs.pure_pursuit import PurePursuit

    for end_on_lap in (True, False):
        env = MemphisTrackEnv(track=ring, end_on_lap=end_on_lap, max_steps=500)
        pp = PurePursuit(ring.circuit, env.config.speed_mps, env.config.yaw_rate_deg_s)
        _, info = env.reset(seed=0)
        laps_at = None
        for k in range(500):
            _, _, term, trunc, info = env.step(pp.act_info(info))
            if info["lap_completed"] and laps_at is None:
                laps_at = k
            if term or trunc:
                break
        assert laps_at is not None and not info["collision"]
        # ring centreline 612 m at 1.6 m a step: ~383 steps
        assert 370 < laps_at < 400
        assert term == end_on_lap


def test_bad_config_is_a_user_error(ring):
    with pytest.raises(UserError, match="num_sensors"):
        MemphisTrackEnv(track=ring, num_sensors=0)
    with pytest.raises(UserError, match="unknown option"):
        MemphisTrackEnv(track=ring, sensors=3)
    with pytest.raises(UserError, match="dt_s"):
        MemphisTrackEnv(TrackEnvConfig(dt_s=0.0), track=ring)


def test_track_without_circuit_is_a_user_error(ring):
    import dataclasses

    with pytest.raises(UserError, match="has no circuit"):
        MemphisTrackEnv(track=dataclasses.replace(ring, circuit=None))


def test_sensor_count_and_spacing(ring):
    env = MemphisTrackEnv(track=ring, num_sensors=3, sensor_spacing_deg=90.0)
    obs, _ = env.reset(seed=0)
    # left (north) and right (south) at 90 deg: half the 7 m corridor each (3.5 m = 7 px)
    assert obs.shape == (3,)
    np.testing.assert_allclose(obs[[0, 2]], [0.007, 0.007], atol=1e-6)


def test_obstacle_hook_and_vehicle_collision(ring):
    class WithCar(MemphisTrackEnv):
        def _obstacles(self):
            # a parked car 20 px ahead of the fixed start, in pixel coordinates
            x, y = self.track.transform.xy_to_px(112.0, 3.5)
            return np.array([[float(x), float(y), 0.0, 4.5, 1.8]])

    env = WithCar(track=ring)
    obs, _ = env.reset(seed=0)
    # middle sensor: car front at 103.85 m, obstacle rear at 112 - 2.25 m -> 5.9 m = 11.8 px
    assert obs[3] == pytest.approx(11.8 / 1000.0, abs=1e-5)
    for _ in range(20):
        _, r, term, _, info = env.step(STRAIGHT)
        if term:
            break
    assert term and info["collision_type"] == "vehicle" and info["hit_obstacle"] == 0
    assert r == -20.0


@pytest.mark.filterwarnings("ignore:.*alternative render modes")
def test_check_env(ring):
    check_env(MemphisTrackEnv(track=ring, random_spawn=True))
    check_env(MemphisTrackEnv(track=ring, render_mode="rgb_array"))


def test_gymnasium_make_on_the_campus_loop(campus):
    env = gymnasium.make("MemphisTrack-v0", track=campus)
    obs, info = env.reset(seed=0)
    assert obs.shape == (7,) and 0.0 <= info["progress"] < 0.01
    obs, r, term, trunc, info = env.step(STRAIGHT)
    assert r == 5.0 and not term
    env.close()
    check_env(gymnasium.make("MemphisTrack-v0", track=campus, render_mode="rgb_array").unwrapped)


def test_random_spawns_skip_places_where_the_car_does_not_fit():
    """Where the road is too tight for the car's footprint (here a wall across a stretch of
    the circuit) no episode starts; elsewhere the spawns are the same, in the same order."""
    track = ensure_track()
    circuit = track.circuit
    blocked_m = (200.0, 500.0)
    mask = track.mask.copy()
    for s in np.arange(*blocked_m, 0.25):  # block the centreline's pixels along the stretch
        x, y, _ = circuit.pose_at(np.array([s]))[0]
        col, row = track.transform.xy_to_px(np.array([x]), np.array([y]))
        mask[int(row[0]) - 1 : int(row[0]) + 2, int(col[0]) - 1 : int(col[0]) + 2] = False
    walled = dataclasses.replace(track, mask=mask)

    def spawns(t):
        env = MemphisTrackEnv(track=t, random_spawn=True)
        out = []
        for episode in range(60):
            _, info = env.reset(seed=7 if episode == 0 else None)
            out.append((round(info["x_m"], 3), round(info["y_m"], 3), info["collision"]))
        return out

    free, kept = spawns(track), spawns(walled)
    assert not any(c for *_, c in kept)  # no episode started in the wall
    s_of = {(x, y): float(np.ravel(circuit.project(x, y)[0])[0]) for x, y, _ in free}
    inside = [p for p in free if blocked_m[0] - 5 < s_of[p[:2]] < blocked_m[1] + 5]
    assert inside  # the free track does spawn there
    outside = [p for p in free if p not in inside]
    assert kept[: len(outside)] == outside  # the others, unchanged and in order


def test_random_spawns_skip_places_facing_a_wall_a_step_ahead():
    """A pose where the car fits but faces the road's edge within one step (where the
    centreline pivots at a corner) would start its episode in a crash: it is not a spawn."""
    from memphis_sumo.sim.world import CarWorld, SpawnPool
    from memphis_sumo.track.synthetic import ring_track

    track = ring_track()  # right-angle corners: the centreline turns on the spot
    world = CarWorld(track, TrackEnvConfig().car_params(), 1)
    corner = track.circuit.s_m[1]
    before = track.circuit.pose_at(np.array([corner - 0.2, corner - 3.0]))
    assert world.fits(before).all()  # the car fits at both
    assert world.fits_driving_on(before).tolist() == [False, True]  # the first faces the wall
    rng = np.random.default_rng(3)
    drawn = track.circuit.spawn_s(4096, rng, True)
    facing = ~world.fits_driving_on(track.circuit.pose_at(drawn))
    assert facing.sum() > 0  # a few thousand draws do land there
    pool = SpawnPool(world, 4096)
    kept = pool.next_s(4096, np.random.default_rng(3), True)
    assert world.fits_driving_on(track.circuit.pose_at(kept)).all()
