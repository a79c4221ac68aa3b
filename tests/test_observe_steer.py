"""The steering column (`observe_steer`) and the observation layout the agents read from it."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from memphis_sumo.agents.algorithms import GreedyPolicy, make_config, torch_update, update
from memphis_sumo.agents.buffer import Batch
from memphis_sumo.agents.checkpoint import load_policy, model_payload, save_checkpoint
from memphis_sumo.agents.networks import NumpyActor, QNetwork
from memphis_sumo.agents.priority import PriorityPolicy, priority_actions
from memphis_sumo.envs.actions import LEFT, RIGHT, STRAIGHT
from memphis_sumo.envs.observation import ObsLayout, layout_of, route_feature, steer_feature
from memphis_sumo.envs.track_env import MemphisTrackEnv
from memphis_sumo.envs.vector_env import MemphisTrackVectorEnv
from memphis_sumo.errors import UserError

RATE = {"steering": "rate", "observe_steer": True}
SEQUENCE = (LEFT, LEFT, STRAIGHT, RIGHT, RIGHT, RIGHT, RIGHT, LEFT)


def test_the_column_follows_the_steering_level_in_both_envs():
    env = MemphisTrackEnv(**RATE)
    vec = MemphisTrackVectorEnv(2, **RATE)
    assert env.observation_space.shape == (8,) and vec.single_observation_space.shape == (8,)
    assert env.metadata["obs_layout"] == ObsLayout(7, 3) == layout_of(vec, 8)
    pose = env.world.spawn_poses_m(1, np.random.default_rng(0), False)[0]
    obs, _ = env.reset(options={"pose_m": pose})
    vec_obs, _ = vec.reset(options={"poses_m": np.array([pose, pose])})
    assert obs[7] == 0.5
    levels = []
    for action in SEQUENCE:
        obs, _, terminated, _, _ = env.step(action)
        assert not terminated
        vec_obs, *_ = vec.step(np.array([action, action]))
        levels.append(round((obs[7] - 0.5) * 6))
        np.testing.assert_array_equal(vec_obs[0], obs)
    assert levels == [1, 2, 2, 1, 0, -1, -2, -1]
    assert obs[7] == pytest.approx(steer_feature(-1, 3))
    # the rays are the same readings as without the column
    plain = MemphisTrackEnv(steering="rate")
    plain.reset(options={"pose_m": pose})
    for action in SEQUENCE:
        plain_obs, *_ = plain.step(action)
    np.testing.assert_array_equal(plain_obs, obs[:7])
    assert "obs_layout" in plain.metadata and plain.metadata["obs_layout"] == ObsLayout(7)


def test_observe_steer_needs_rate_steering():
    with pytest.raises(UserError, match="observe_steer: needs steering = 'rate'"):
        MemphisTrackEnv(observe_steer=True)


def test_log_transform_only_on_the_rays_in_torch_numpy_and_the_fast_update():
    torch.manual_seed(0)
    net = QNetwork(8, 3, input_transform="log", log_columns=7)
    obs = np.random.default_rng(0).random((32, 8), dtype=np.float32)
    x = obs.copy()
    x[:, :7] = np.log1p(1000 * x[:, :7]) / np.log1p(1000)
    with torch.no_grad():
        expected = net.layers(torch.from_numpy(x)).numpy()
        np.testing.assert_allclose(net(torch.from_numpy(obs)).numpy(), expected, rtol=1e-5)
    np.testing.assert_allclose(NumpyActor(net)(obs), expected, rtol=1e-5, atol=1e-6)
    # the compiled update against torch's on such a network
    gen = torch.Generator().manual_seed(1)
    nets = []
    for fast in (True, False):
        torch.manual_seed(0)
        online = QNetwork(8, 3, input_transform="log", log_columns=7)
        target = QNetwork(8, 3, input_transform="log", log_columns=7)
        target.load_state_dict(online.state_dict())
        from memphis_sumo.agents.algorithms import make_optimizer

        opt = make_optimizer(online, 1e-3, fast=fast)
        gen.manual_seed(1)
        for _ in range(10):
            batch = Batch(
                torch.rand(64, 8, generator=gen), torch.randint(0, 3, (64,), generator=gen),
                torch.randn(64, generator=gen), torch.rand(64, 8, generator=gen),
                torch.zeros(64), torch.zeros(64),
            )  # fmt: skip
            step = update if fast else torch_update
            step(online, target, opt, batch, gamma=0.97, double_q=False, loss="huber",
                 max_grad_norm=10.0)  # fmt: skip
        nets.append(online)
    torch.testing.assert_close(nets[0].flat, nets[1].flat, rtol=0, atol=1e-5)


def test_rate_aware_rule_turns_the_wheel_toward_the_free_side_and_back():
    layout = ObsLayout(rays=3, steer_levels=3)
    left_free, balanced = [0.9, 0.5, 0.1], [0.5, 0.5, 0.5]
    rows = np.array(
        [
            [*left_free, steer_feature(0, 3)],  # turn left: raise the level
            [*left_free, steer_feature(3, 3)],  # full left lock already: hold it
            [*balanced, steer_feature(2, 3)],  # straight road: back toward straight
            [*balanced, steer_feature(-1, 3)],
            [*balanced, steer_feature(0, 3)],
        ]
    )
    assert list(priority_actions(rows, 0.1, layout)) == [LEFT, STRAIGHT, RIGHT, LEFT, STRAIGHT]
    # without a steering column in the layout: the paper's rule on the rays only
    assert list(priority_actions(rows[:, :3], 0.1)) == [LEFT, LEFT, STRAIGHT, STRAIGHT, STRAIGHT]
    assert list(PriorityPolicy(layout).act(rows)) == [LEFT, STRAIGHT, RIGHT, LEFT, STRAIGHT]


def test_checkpoints_keep_the_layout_and_older_ones_read_all_rays(tmp_path):
    cfg = make_config("modified-dqn", "tuned")
    layout = ObsLayout(7, 3)
    net = QNetwork(8, 3, cfg.hidden_sizes, cfg.input_transform, log_columns=7)
    path = tmp_path / "m.pt"
    save_checkpoint(path, model_payload(cfg, net, 8, layout))
    policy = load_policy(path, obs_size=8)
    assert isinstance(policy, GreedyPolicy) and policy.layout == layout
    assert policy.net.log_columns == 7
    payload = torch.load(path, weights_only=True)
    del payload["obs_layout"]  # a checkpoint from before layouts
    torch.save(payload, path)
    old = load_policy(path)
    assert old.layout == ObsLayout(8) and old.net.log_columns == 8
    payload["obs_layout"] = {"rays": 8, "steer_levels": 3}  # 9 columns named, 8 observed
    torch.save(payload, path)
    with pytest.raises(UserError, match="obs_layout .* fitting 8 observation columns"):
        load_policy(path)


def test_progress_reward_pays_per_metre_forward_and_charges_backward():
    env = MemphisTrackEnv(steering="rate", reward_step=0.0, reward_progress_per_m=2.0)
    pose = env.world.spawn_poses_m(1, np.random.default_rng(0), False)[0]
    step_m = env.config.speed_mps * env.config.dt_s
    rewards = {}
    for name, heading in (("forward", pose[2]), ("backward", pose[2] + np.pi)):
        env.reset(options={"pose_m": (pose[0], pose[1], heading)})
        rewards[name] = [env.step(STRAIGHT)[1] for _ in range(3)]
    np.testing.assert_allclose(rewards["forward"], 2.0 * step_m, rtol=0.02)
    np.testing.assert_allclose(rewards["backward"], -2.0 * step_m, rtol=0.02)
    # the crash step pays the crash penalty alone, not the progress driven into the wall
    env.reset(options={"pose_m": (pose[0], pose[1], pose[2] + np.pi / 4)})
    steps = []
    while not (out := env.step(STRAIGHT))[2]:
        steps.append(out[1])
    assert steps and min(steps) > 0.0 and out[1] == env.config.reward_crash
    paper = MemphisTrackEnv(steering="rate")  # the default: +5 a step whichever way
    paper.reset(options={"pose_m": (pose[0], pose[1], pose[2] + np.pi)})
    assert paper.step(STRAIGHT)[1] == 5.0


def test_track_maps_cache_holds_a_whole_track_set(monkeypatch):
    """Each env of a track set asks for every track's maps: a cache smaller than the set
    rebuilt them all for every env (the PPO baseline's 8 envs took ~100 s)."""
    from memphis_sumo.sim import maps

    built = []
    monkeypatch.setattr(maps, "_CACHE", {})
    monkeypatch.setattr(maps, "build_track_maps", lambda mask: built.append(1) or object())
    masks = [np.arange(64).reshape(8, 8) % (k + 2) == 0 for k in range(7)]
    for _ in range(8):  # eight envs of a 7-track set
        for mask in masks:
            maps.cached_track_maps(mask)
    assert len(built) == 7


def test_route_cues_point_at_the_circuit_ahead():
    """Each cue is the bearing of the centreline point that far ahead along the route."""
    env = MemphisTrackEnv(steering="rate", observe_steer=True, route_cue_m=(10.0, 40.0))
    assert env.observation_space.shape == (10,)
    assert env.metadata["obs_layout"] == ObsLayout(7, 3, 2)
    circuit = env.track.circuit
    rng = np.random.default_rng(3)
    for _ in range(20):
        pose = env.world.spawn_poses_m(1, rng, True)[0]
        obs, info = env.reset(options={"pose_m": pose})
        s_m = env.world.state[0, 3] * env.world.m_per_px  # arc length of the projection
        for col, ahead in ((8, 10.0), (9, 40.0)):
            s_t = (s_m + ahead) % circuit.length_m
            tx = np.interp(s_t, circuit.s_m, circuit.centreline_m[:, 0])
            ty = np.interp(s_t, circuit.s_m, circuit.centreline_m[:, 1])
            bearing = np.arctan2(ty - info["y_m"], tx - info["x_m"]) - info["heading_rad"]
            bearing = (bearing + np.pi) % (2 * np.pi) - np.pi
            assert obs[col] == pytest.approx(route_feature(bearing), abs=2e-3)
    with pytest.raises(UserError, match="route_cue_m: expected at most 4 distances > 0"):
        MemphisTrackEnv(route_cue_m=(10.0, -1.0))


def test_traffic_rules_see_the_rays_and_the_traffic_columns_only():
    """The rules read speed and signal right after the rays: the steering and route columns
    between them are dropped first."""
    from memphis_sumo.experiments.traffic_baselines import RaysAndTraffic

    class Recorder:
        name, obs_size = "recorder", 10

        def act(self, obs):
            self.seen = obs
            return np.zeros(len(obs), dtype=np.int64)

    rule = RaysAndTraffic(Recorder(), ObsLayout(7, 3, 2))
    assert rule.obs_size == 13
    obs = np.arange(26, dtype=np.float32).reshape(2, 13)
    rule.act(obs)
    np.testing.assert_array_equal(rule.policy.seen, obs[:, [0, 1, 2, 3, 4, 5, 6, 10, 11, 12]])
