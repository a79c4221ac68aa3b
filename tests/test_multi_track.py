"""Track sets: several tracks as one env (single and batched), from scenario files."""

from __future__ import annotations

import numpy as np
import pytest

from memphis_sumo import paths
from memphis_sumo.envs.multi_track import MultiTrackEnv, MultiTrackVectorEnv
from memphis_sumo.errors import UserError
from memphis_sumo.scenario import TrackSet, env_factories, load_scenario, make_env

TRACK_SET = paths.SCENARIOS_DIR / "embedded_loops.toml"


@pytest.fixture(scope="module")
def track_set(uofm_network) -> TrackSet:
    loaded = load_scenario(TRACK_SET)
    assert isinstance(loaded, TrackSet)
    return loaded


def test_a_track_set_lists_its_tracks_with_the_shared_env_table(track_set):
    assert [t.name for t in track_set.tracks] == ["campus_loop", "university_district_loop"]
    configs = track_set.env_configs()
    assert all(c.random_spawn for c in configs)
    assert configs[0].track.circuit != configs[1].track.circuit


def test_single_env_draws_each_track_and_a_seed_repeats_its_draw(track_set):
    env = make_env(track_set)
    assert isinstance(env, MultiTrackEnv)
    drawn = {env.reset(seed=s)[1]["track_name"] for s in range(12)}
    assert drawn == {"campus_loop", "university_district_loop"}
    first = env.reset(seed=5)
    again = env.reset(seed=5)
    np.testing.assert_array_equal(first[0], again[0])
    assert first[1]["track"] == again[1]["track"]
    obs, reward, *_, info = env.step(2)
    assert reward == 5.0 and info["track"] == again[1]["track"]
    env.close()


def test_batched_track_set_evaluation_matches_sequential_episode_by_episode(track_set):
    from memphis_sumo.agents.evaluate import (
        evaluate_policy,
        evaluate_track_set_batched,
        vector_env_like,
    )
    from memphis_sumo.agents.priority import PriorityPolicy

    env = make_env(track_set)
    policy = PriorityPolicy()
    sequential = evaluate_policy(policy, env, 9, seed=300)
    batched = evaluate_track_set_batched(
        policy, env, 9, 300, lambda k, cars: vector_env_like(env.envs[k], cars)
    )
    assert [r.seed for r in batched] == list(range(300, 309))
    assert batched == sequential
    assert {env.draw_track(300 + k)[0] for k in range(9)} == {0, 1}  # both tracks were driven
    env.close()


def test_vector_env_gives_each_track_a_block_of_cars(track_set):
    _, make_vec = env_factories(TRACK_SET)
    vec = make_vec(5)
    assert isinstance(vec, MultiTrackVectorEnv)
    obs, infos = vec.reset(seed=0)
    assert obs.shape == (5, 7) and infos["track"].tolist() == [0, 0, 0, 1, 1]
    rng = np.random.default_rng(0)
    for _ in range(50):
        obs, rewards, terminated, truncated, infos = vec.step(rng.integers(0, 3, 5))
    assert obs.shape == (5, 7) and rewards.shape == terminated.shape == (5,)
    assert set(infos) >= {"progress", "collision_type", "track"}
    vec.close()


def test_training_on_a_track_set_runs(tmp_path, track_set):
    from memphis_sumo.agents.algorithms import make_config
    from memphis_sumo.agents.train import TrainConfig, train

    make_env_fn, make_vec = env_factories(TRACK_SET, max_steps=50)
    config = TrainConfig(
        agent=make_config("dqn", learning_starts=50),
        episodes=6,
        num_envs=2,
        eval_every_steps=100,
        eval_episodes=1,
        confirm_episodes=0,
    )
    result = train(config, tmp_path / "run", make_env_fn, make_vec, progress_bar=False)
    assert result.episodes == 6 and (tmp_path / "run" / "best.pt").is_file()


@pytest.mark.parametrize(
    "tracks, message",
    [
        ('["missing.toml"]', "missing.toml not found"),
        ('["light_traffic.toml"]', "has SUMO traffic"),
        ("[]", "non-empty list"),
        ('["campus_loop.toml", "campus_loop.toml"]', "two tracks are named 'campus_loop'"),
    ],
)
def test_bad_track_sets_are_one_line_errors(tmp_path, tracks, message):
    for name in ("campus_loop.toml", "light_traffic.toml"):
        (tmp_path / name).write_text((paths.SCENARIOS_DIR / name).read_text())
    path = tmp_path / "set.toml"
    path.write_text(f"tracks = {tracks}\n")
    with pytest.raises(UserError, match=message):
        load_scenario(path)


def test_sumo_prefix_resolves_inside_the_sumo_installation(tmp_path):
    from memphis_sumo.sumo.locate import sumo_home

    path = tmp_path / "ring.toml"
    path.write_text('[network]\nnet_file = "sumo:tools/game/A10KW/osm.net.xml"\n')
    scenario = load_scenario(path)
    assert scenario.network.net_file == sumo_home() / "tools/game/A10KW/osm.net.xml"


def test_the_agent_table_belongs_to_the_track_set_not_its_tracks(tmp_path):
    campus = (paths.SCENARIOS_DIR / "campus_loop.toml").read_text()
    (tmp_path / "campus_loop.toml").write_text(campus + "\n[agent]\nlearning_rate = 1e-4\n")
    path = tmp_path / "set.toml"
    path.write_text('tracks = ["campus_loop.toml"]\n')
    with pytest.raises(UserError, match=r"campus_loop\.toml: \[agent\]: a track of the set"):
        load_scenario(path)
    (tmp_path / "campus_loop.toml").write_text(campus)
    path.write_text('tracks = ["campus_loop.toml"]\n\n[agent]\ndemo_steps = 100\n')
    assert load_scenario(path).agent == {"demo_steps": 100}


def test_a_time_limit_shorter_than_a_lap_is_named(tmp_path, track_set, capsys, caplog):
    """No episode can lap where the limit is shorter than the circuit: say so, per track."""
    from memphis_sumo.envs.multi_track import laps_out_of_reach

    env = MultiTrackEnv(track_set.env_configs(), ["campus", "district"], max_steps=2500)
    # 2500 steps of 1.6 m = 4 km: the 2.9 km campus loop fits, the 5.0 km district loop not
    [line] = laps_out_of_reach(env)
    assert line.startswith("track 'district': an episode ends after 2500 steps (4000 m)")
    assert laps_out_of_reach(make_env(TRACK_SET)) == []  # the shipped limits leave room
    [single] = laps_out_of_reach(env.envs[1])  # one track env: named by its circuit
    assert single.startswith("track 'university_district_loop': an episode ends after 2500")

    from memphis_sumo.agents.train import TrainConfig, train
    from memphis_sumo.cli import main

    model = tmp_path / "run" / "best.pt"
    config = TrainConfig(max_env_steps=20, eval_every_steps=100, eval_episodes=1,
                         confirm_episodes=0)  # fmt: skip
    train(config, tmp_path / "run", lambda: make_env(TRACK_SET), progress_bar=False)
    assert model.is_file() and "evaluation: track" not in caplog.text
    short = lambda: make_env(TRACK_SET, max_steps=100)  # noqa: E731
    train(config, tmp_path / "short", short, progress_bar=False)
    assert "evaluation: track 'campus_loop': an episode ends after 100 steps" in caplog.text
    code = main(["evaluate", "--model", str(model), "--scenario", str(TRACK_SET),
                 "--episodes", "1", "--max-episode-steps", "1000"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 0 and "memphis-sumo evaluate: warning: track 'campus_loop'" in err
