"""The look-ahead driver: pure pursuit, unless the env's own kernel shows it crashing ahead.

It proves circuits drivable that pure pursuit cannot lap (narrow streets, where pure pursuit
cuts the inner corner), and it is pure pursuit, action for action, where pure pursuit is safe.
"""

from __future__ import annotations

from memphis_sumo.envs.planner import Planner
from memphis_sumo.envs.pure_pursuit import PurePursuit, drive_episodes
from memphis_sumo.envs.track_env import MemphisTrackEnv
from memphis_sumo.scenario.factories import make_env
from memphis_sumo.track import ensure_track

NARROW_GRID = """
name = "narrow_grid"
[network]
generate = {type = "grid", seed = 2, grid_number = 5, grid_length_m = 100, perturb_m = 20, lanes = 1}
[track]
circuit = "random"
random_seed = 1
length_m = [600, 2000]
mode = "circuit"
m_per_px = 0.5
[env]
steering = "rate"
random_spawn = true
[traffic]
enabled = false
"""


def _lapped(infos: list[dict]) -> list[bool]:
    return [bool(i["lap_completed"]) and not bool(i["collision"]) for i in infos]


def test_it_laps_a_one_lane_grid_loop_where_pure_pursuit_cuts_a_corner(tmp_path):
    scenario = tmp_path / "narrow_grid.toml"
    scenario.write_text(NARROW_GRID)
    env = make_env(scenario, max_steps=4000)
    pursuit = drive_episodes(env, PurePursuit.for_env(env), 3, seed=1000)
    assert not any(_lapped(pursuit)), pursuit  # it cuts into the inner corner of a sharp turn
    driver = Planner.for_env(env)
    planned = drive_episodes(env, driver, 3, seed=1000)
    assert all(_lapped(planned)), [(i["progress"], i["x_m"], i["y_m"]) for i in planned]
    assert driver.searched > 0  # it left pure pursuit where that would have crashed


def test_it_is_pure_pursuit_action_for_action_where_pure_pursuit_is_safe():
    env = MemphisTrackEnv(track=ensure_track(), random_spawn=True, steering="rate")
    pursuit, driver = PurePursuit.for_env(env), Planner.for_env(env)
    _, info = env.reset(seed=1000)
    pursuit.reset()
    driver.reset()
    for _ in range(400):
        action = driver.act_info(info)
        assert action == pursuit.act_info(info)
        _, _, term, trunc, info = env.step(action)
        if term or trunc:
            break
    assert driver.searched == 0 and not info["collision"]
