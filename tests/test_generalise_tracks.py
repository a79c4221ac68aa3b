"""Feasibility of the shipped track set and held-out circuits: the scripted driver (pure
pursuit, the env's own controls) laps every training and held-out circuit from 20 random
spawns. Every learning claim of `memphis-sumo generalise` rests on this."""

from __future__ import annotations

from pathlib import Path

import pytest

from memphis_sumo.experiments.feasibility import lap_counts
from memphis_sumo.scenario.files import load_scenario

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
TRAINING = load_scenario(SCENARIOS / "many_streets.toml")
HOLDOUT = sorted((SCENARIOS / "holdout").glob("*.toml"))


def test_the_held_out_set_is_at_least_4_circuits_on_nets_never_trained_on():
    trained = {str(t.net_file()) for t in TRAINING.tracks}
    held = [load_scenario(p) for p in HOLDOUT]
    nets = {str(s.net_file()) for s in held}
    assert len(held) >= 4 and len(nets) >= 2
    assert not nets & trained
    assert not any("spreewaldring" in n or "A10KW" in n for n in trained)


def test_the_scripted_driver_laps_a_held_out_grid_from_5_spawns():
    [result] = lap_counts(SCENARIOS / "holdout" / "netgen_grid_s101.toml", episodes=5)
    assert result.laps == 5, result


@pytest.mark.slow
@pytest.mark.parametrize("track", TRAINING.tracks, ids=lambda t: t.name)
def test_the_scripted_driver_laps_every_training_track_from_20_spawns(track):
    [result] = lap_counts(track, episodes=20)
    assert result.laps == 20, result


@pytest.mark.slow
@pytest.mark.parametrize("path", HOLDOUT, ids=lambda p: p.stem)
def test_the_scripted_driver_laps_every_held_out_circuit_from_20_spawns(path):
    [result] = lap_counts(path, episodes=20)
    assert result.laps == 20, result


@pytest.mark.parametrize("scenario", [*TRAINING.tracks, *map(load_scenario, HOLDOUT)],
                         ids=lambda s: s.name)  # fmt: skip
def test_every_episode_has_time_for_a_lap(scenario):
    """A lap from any spawn is the whole circuit: the time limit must leave room for one."""
    from memphis_sumo.envs.track_env import cached_track

    config = scenario.env_config()
    reach_m = config.max_steps * config.speed_mps * config.dt_s
    assert reach_m >= 1.2 * cached_track(config).circuit.length_m, scenario.path
