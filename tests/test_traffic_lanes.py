"""Sharing the road (issue 12) with real SUMO: the routed ego, speed control, signals and
violations, the progress reward, SUMO's own collision check, the SUMO-driver baseline."""

from __future__ import annotations

import dataclasses
import math
import re
import subprocess
import sys

import pytest

from memphis_sumo import paths
from memphis_sumo.envs.actions import BRAKE, KEEP, STRAIGHT
from memphis_sumo.envs.traffic_config import TrafficConfig
from memphis_sumo.envs.traffic_env import EGO_ID, MemphisTrafficEnv
from memphis_sumo.errors import UserError
from memphis_sumo.scenario import load_scenario, make_env

LANES = paths.SCENARIOS_DIR / "light_traffic_lanes.toml"


@pytest.fixture(scope="module")
def scenario():
    """light_traffic_lanes with a short warm-up, the 'steer+speed' set (the file's is 'speed')
    and no leader columns: the staged tests steer straight at what they test."""
    s = load_scenario(LANES)
    traffic = dataclasses.replace(
        s.traffic, warmup_s=60.0, action_set="steer+speed", observe_leader=False
    )
    return dataclasses.replace(s, traffic=traffic)


def _env(scenario, **changes):
    s = dataclasses.replace(scenario, traffic=dataclasses.replace(scenario.traffic, **changes))
    return make_env(s)


def _spawn_behind_a_vehicle(env, gap_m: float) -> bool:
    """Reset (seed 2), then respawn the ego `gap_m` behind a vehicle on the circuit that SUMO
    then reports as its leader; False if there is none."""
    env.reset(seed=2)
    api = env.backend._api
    circuit = env.track.circuit
    for vid in api.vehicle.getIDList():
        if vid != EGO_ID and api.vehicle.getRoadID(vid) in set(circuit.edges):
            x, y = api.vehicle.getPosition(vid)
            s_m = float(circuit.project(x, y)[0])
            _, info = env.reset(options={"pose_m": circuit.pose_at(s_m - gap_m)})
            leader = api.vehicle.getLeader(EGO_ID, 60.0)
            if leader and leader[0] == vid and info["collision_type"] is None:
                return True
    return False


def test_routed_ego_sees_its_signals_and_controls_its_speed(scenario):
    env = _env(scenario)
    try:
        base = env.metadata["obs_layout"].size  # rays (and steering, route cues), then these
        assert env.action_space.n == 9 and env.observation_space.shape == (base + 3,)
        obs, info = env.reset(seed=0)
        api = env.backend._api
        route = api.vehicle.getRoute(EGO_ID)
        edges = env.track.circuit.edges
        assert len(route) == 2 * len(edges) and set(route) == set(edges)  # not a one-edge route
        assert api.vehicle.getNextTLS(EGO_ID) and info["signal_state"] is not None
        assert obs[base + 1] in (0.0, 0.5, 1.0) and 0.0 <= obs[base + 2] <= 1.0
        v0 = info["speed_mps"]
        decel = api.vehicletype.getDecel(f"{EGO_ID}_type")
        _, reward, *_, info = env.step(STRAIGHT + 3 * BRAKE)
        assert info["speed_mps"] == pytest.approx(max(v0 - decel * 0.2, 0.0))
        for _ in range(12):
            obs, reward, terminated, truncated, info = env.step(STRAIGHT + 3 * BRAKE)
        assert info["speed_mps"] == 0.0 and not terminated
        assert reward == 0.0  # standing still earns nothing
        assert obs[base] == 0.0  # observed speed
        progress = info["progress"]
        obs, reward, *_, info = env.step(STRAIGHT + 3 * KEEP)
        assert info["progress"] == progress and reward == 0.0
        assert api.vehicle.getRoadID(EGO_ID) in route or api.vehicle.getRoadID(EGO_ID)[0] == ":"
        length_m = env.track.circuit.length_m
        for _ in range(60):  # accelerate: capped by the lane's limit
            before = info["progress"]
            _, reward, terminated, truncated, info = env.step(STRAIGHT + 3 * 1)
            if terminated:
                break
            assert info["speed_mps"] <= info["speed_limit_mps"] + 1e-9
            # paid per metre of progress (0.1 / m in this scenario), not per step
            metres = (info["progress"] - before) * length_m
            assert reward == pytest.approx(0.1 * metres, abs=1e-6) and metres > 0
    finally:
        env.close()


def test_crossing_a_red_stop_line_is_a_violation(scenario):
    env = _env(scenario, end_on_red=True)
    try:
        circuit = env.track.circuit
        for seed in range(1, 6):  # a spawn blocked by a queue at the light moves elsewhere
            _, info = env.reset(seed=seed)
            s_now = float(circuit.project(info["x_m"], info["y_m"])[0])
            pose = circuit.pose_at(s_now + info["signal_distance_m"] - 12.0)
            _, info = env.reset(options={"pose_m": pose})
            api = env.backend._api
            tls, _link, dist, _state = api.vehicle.getNextTLS(EGO_ID)[0]
            if dist < 20.0:
                break
        else:
            pytest.skip("every spawn before a light was blocked")
        n = len(api.trafficlight.getRedYellowGreenState(tls))
        api.trafficlight.setRedYellowGreenState(tls, "r" * n)
        for _ in range(30):
            _, reward, terminated, truncated, info = env.step(STRAIGHT + 3 * KEEP)
            if terminated or truncated:
                break
        assert info["red_light_violation"] and info["red_light_violations"] == 1
        assert terminated and info["collision_type"] is None  # end_on_red ended it
        assert reward < 0  # the penalty outweighs the metres driven this step
    finally:
        env.close()


def test_our_collision_matches_sumos_on_a_staged_crash(scenario):
    """Drive the routed ego into the vehicle ahead on its lane: our rectangle test and SUMO's
    own collision check (--collision.action warn) flag the same vehicle within a step."""
    env = _env(scenario, sumo_collisions=True)
    try:
        if not _spawn_behind_a_vehicle(env, 20.0):
            pytest.skip("no vehicle on the circuit to stage the crash with")
        ours = sumo = None
        for k in range(200):
            *_, terminated, truncated, info = env.step(STRAIGHT + 3 * 1)
            if sumo is None and EGO_ID in info["sumo_colliding"]:
                sumo = k
            if info["collision_type"] is not None:
                ours = k
                break
        assert info["collision_type"] == "vehicle", info["collision_type"]
        assert sumo is not None and abs(sumo - ours) <= 1
    finally:
        env.close()


def _ttc_from_sumo(env):
    """Time to collision recomputed from SUMO: the leader's bumper-to-bumper gap / the speed at
    which the ego closes in on it (inf with no leader in range or none closing in)."""
    api = env.backend._api
    found = api.vehicle.getLeader(EGO_ID, env.traffic.leader_range_m)
    if not found or not found[0]:
        return math.inf
    gap = found[1] + api.vehicle.getMinGap(EGO_ID)
    closing = env.speed_mps - api.vehicle.getSpeed(found[0])
    if gap > env.traffic.leader_range_m or closing <= 1e-6:
        return math.inf
    return max(gap, 0.0) / closing


def test_time_to_collision_on_a_staged_approach(scenario):
    """Accelerating at the vehicle ahead on the ego's lane: info['ttc_s'] equals the time to
    collision recomputed from SUMO's leader each step, and it falls as the gap closes."""
    env = _env(scenario)
    try:
        if not _spawn_behind_a_vehicle(env, 30.0):
            pytest.skip("no vehicle on the circuit to stage the approach with")
        ttcs = []
        for _ in range(100):
            *_, terminated, truncated, info = env.step(STRAIGHT + 3 * 1)
            assert info["ttc_s"] == pytest.approx(_ttc_from_sumo(env), rel=1e-12, abs=1e-12)
            ttcs.append(info["ttc_s"])
            if terminated or truncated:
                break
        finite = [t for t in ttcs if math.isfinite(t)]
        assert len(finite) >= 5 and min(finite) < 2.0 < max(finite)
    finally:
        env.close()


def test_sumo_driver_laps_the_route_without_collisions(scenario):
    from memphis_sumo.experiments.sumo_driver import run_sumo_driver

    env = _env(scenario)
    try:
        lap = run_sumo_driver(env, seed=3)
        assert lap.lap_completed and lap.collisions == 0
        length = env.track.circuit.length_m
        assert lap.distance_m == pytest.approx(length, rel=0.05)
        assert 2.0 < lap.mean_speed_mps < 20.0
        assert lap.lap_time_s == pytest.approx(lap.distance_m / lap.mean_speed_mps, rel=0.15)
        env.reset(seed=3)  # the env restarts SUMO for the ego afterwards
    finally:
        env.close()


def test_signals_required_on_a_net_without_any(tmp_path):
    from memphis_sumo.envs.track_env import TrackEnvConfig
    from memphis_sumo.sumo.locate import binary
    from memphis_sumo.track import RasteriseConfig

    net = tmp_path / "grid.net.xml"
    subprocess.run(
        [str(binary("netgenerate")), "--grid", "--grid.number", "3", "-o", str(net)],
        check=True, capture_output=True,
    )  # fmt: skip
    track = RasteriseConfig(net=net, circuit="sq", edges=("A0B0", "B0B1", "B1A1", "A1A0"))
    traffic = TrafficConfig(ego_route=True, observe_signal=True)
    with pytest.raises(UserError, match="need traffic lights"):
        MemphisTrafficEnv(net, None, traffic, config=TrackEnvConfig(track=track))


def test_unknown_action_set_is_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(LANES.read_text().replace('action_set = "speed"', 'action_set = "fly"'))
    r = subprocess.run(
        [sys.executable, "-m", "memphis_sumo.cli", "traffic", "--scenario", str(bad),
         "--policy", "priority"],
        capture_output=True, text=True,
    )  # fmt: skip
    assert r.returncode == 2
    lines = [line for line in r.stderr.strip().splitlines() if "pyarrow" not in line]
    assert len(lines) == 1 and "action_set" in lines[0] and "fly" in lines[0], r.stderr


def test_rate_steering_moves_the_ego_in_sumo_as_in_our_kinematics(scenario):
    """The lanes scenarios steer by rate: LEFT, LEFT, STRAIGHT turn 6 + 12 + 12 degrees (the
    level rises, STRAIGHT holds it), and the pose pushed to SUMO is the one the kernel steps to."""
    from memphis_sumo.envs.actions import LEFT

    env = _env(scenario)
    try:
        assert env.config.steering == "rate" and env.config.steer_levels == 3
        _, info = env.reset(seed=3)
        h0 = info["heading_rad"]
        for a in (LEFT, LEFT, STRAIGHT):
            *_, terminated, truncated, info = env.step(a + 3 * KEEP)
            assert not (terminated or truncated)
            fx, fy, angle = env._ego_front_m(*env.pose_px())
            api = env.backend._api
            assert api.vehicle.getAngle(EGO_ID) == pytest.approx(angle % 360.0, abs=1e-6)
            x, y = api.vehicle.getPosition(EGO_ID)
            assert abs(x - fx) < 0.05 and abs(y - fy) < 0.05
        turned = math.degrees(math.remainder(info["heading_rad"] - h0, 2 * math.pi))
        assert turned == pytest.approx(30.0, abs=1e-6)
    finally:
        env.close()


@pytest.mark.parametrize("action_set", ["speed", "steer+speed"])
def test_the_lane_keeping_rule_laps_light_traffic(action_set):
    """`--policy speed-aware` on light_traffic_lanes, with the env's lane follower steering
    ('speed') or the rule steering by rate ('steer+speed'): seed 30001 is a lap without a
    red-light violation, under the lane's speed limit, slower than SUMO's driver."""
    from memphis_sumo.agents.evaluate import run_episode
    from memphis_sumo.agents.lane_rule import LaneKeepingPolicy
    from memphis_sumo.commands.traffic import speed_aware_policy

    s = load_scenario(LANES)
    env = make_env(
        dataclasses.replace(s, traffic=dataclasses.replace(s.traffic, action_set=action_set))
    )
    try:
        policy = speed_aware_policy(env)
        assert isinstance(policy, LaneKeepingPolicy) and policy.steering == (action_set != "speed")
        infos = []
        episode = run_episode(policy, env, 30001, on_step=lambda e, k, info: infos.append(info))
        assert episode.lap_completed and not episode.crashed
        assert infos[-1]["red_light_violations"] == 0
        speeds = [info["speed_mps"] for info in infos[1:]]
        assert max(speeds) <= 14.0 and 4.0 < sum(speeds) / len(speeds) < 11.7
    finally:
        env.close()


def test_speed_action_set_keeps_the_lane(scenario):
    """action_set 'speed': 3 actions (keep, accelerate, brake); the env steers along the
    driving lane, so accelerating down the route stays within a lane's half-width play of the
    centreline until the first bend, and the speed follows the actions."""
    env = _env(scenario, action_set="speed")
    try:
        assert env.action_space.n == 3
        _, info = env.reset(seed=4)
        circuit = env.track.circuit
        worst = 0.0
        for _ in range(25):  # 5 s, up to ~60 m
            _, _, terminated, truncated, info = env.step(1)
            if terminated or truncated:
                break
            worst = max(worst, abs(float(circuit.project(info["x_m"], info["y_m"])[1])))
        assert worst < 0.5, f"{worst:.2f} m off the lane centre"
        v = info["speed_mps"]
        *_, info = env.step(2)
        assert info["speed_mps"] < v
        with pytest.raises(ValueError, match="KEEP, ACCELERATE, BRAKE"):
            env.step(3)
    finally:
        env.close()


def test_the_speed_set_env_passes_gymnasiums_checker(scenario):
    from gymnasium.utils.env_checker import check_env

    env = _env(scenario, action_set="speed", observe_leader=True)
    try:
        check_env(env, skip_render_check=True)
    finally:
        env.close()


def test_the_priority_rule_cannot_drive_the_speed_set(capsys):
    """The paper's rule only steers: on a 'speed' scenario it is a one-line error."""
    from memphis_sumo.cli import main

    assert main(["traffic", "--scenario", str(LANES), "--policy", "priority"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'speed'" in err[0] and "speed-aware" in err[0]


def test_the_leader_observation_is_the_gap_to_the_vehicle_ahead(scenario):
    """observe_leader: the two last columns are the bumper-to-bumper gap to the vehicle SUMO
    names as the ego's leader (/ leader_range_m) and its speed (/ speed_norm_mps)."""
    env = _env(scenario, observe_leader=True)
    try:
        t = env.traffic
        assert env.observation_space.shape[0] == env.metadata["obs_layout"].size + 5
        if not _spawn_behind_a_vehicle(env, 20.0):
            pytest.skip("no vehicle on the circuit to measure the gap to")
        obs, *_, info = env.step(STRAIGHT + 3 * KEEP)
        api = env.backend._api
        vid, sumo_gap = api.vehicle.getLeader(EGO_ID, t.leader_range_m)
        gap = sumo_gap + api.vehicle.getMinGap(EGO_ID)
        assert 10.0 < gap < 25.0 and info["leader_gap_m"] == pytest.approx(gap, abs=1e-6)
        assert obs[-2] == pytest.approx(gap / t.leader_range_m, abs=1e-6)
        assert obs[-1] == pytest.approx(api.vehicle.getSpeed(vid) / t.speed_norm_mps, abs=1e-6)
    finally:
        env.close()


@pytest.mark.parametrize(
    ("changes", "expected"),
    [
        (
            {"ego_route": False, "action_set": "steer", "observe_signal": False},
            "observe_leader needs ego_route",
        ),
        ({"leader_range_m": 200.0}, "leader_range_m (200.0) must be <= context_radius_m"),
        ({"reward_ttc": 1.0}, "reward_ttc is a penalty: expected <= 0, got 1.0"),
        ({"reward_ttc": -1.0, "ttc_margin_s": 0.0}, "ttc_margin_s must be > 0"),
    ],
)
def test_bad_leader_settings(changes, expected):
    traffic = dataclasses.replace(
        TrafficConfig(ego_route=True, observe_leader=True, context_radius_m=80.0), **changes
    )
    with pytest.raises(ValueError, match=re.escape(expected)):
        traffic.validate()


def test_closing_in_on_the_vehicle_ahead_costs_reward_ttc(scenario):
    """reward_ttc: a step with a time to collision under ttc_margin_s pays the metres driven
    plus reward_ttc * (1 - ttc / margin); the others the metres alone."""
    env = _env(scenario, reward_ttc=-1.0, ttc_margin_s=2.0)
    try:
        if not _spawn_behind_a_vehicle(env, 30.0):
            pytest.skip("no vehicle on the circuit to stage the approach with")
        length_m = env.track.circuit.length_m
        penalised = 0
        *_, info = env.step(STRAIGHT + 3 * KEEP)
        for _ in range(100):
            before = info["progress"]
            _, reward, terminated, truncated, info = env.step(STRAIGHT + 3 * 1)
            if terminated or truncated:
                break
            expected = 0.1 * (info["progress"] - before) * length_m
            if info["ttc_s"] < 2.0:
                expected -= 1.0 - info["ttc_s"] / 2.0
                penalised += 1
            assert reward == pytest.approx(expected, abs=1e-6)
        assert penalised >= 2
    finally:
        env.close()
