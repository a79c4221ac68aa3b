"""U-bends too tight for the car: found on a drawn hairpin, left out of random loops of a real
net whose only loops double back (A10KW), and warned about by the rasterise check."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import street_nets

from memphis_sumo.envs.track_env import TrackEnvConfig
from memphis_sumo.errors import UserError
from memphis_sumo.scenario.files import load_scenario
from memphis_sumo.track.bends import min_u_bend_gap_m, tight_u_bends
from memphis_sumo.track.check import check_track
from memphis_sumo.track.circuit import Circuit
from memphis_sumo.track.geo import GeoTransform
from memphis_sumo.track.netdata import read_net
from memphis_sumo.track.sampling import random_loops

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"


def stadium(gap_m: float, straight_m: float = 100.0) -> Circuit:
    """Two straights `gap_m` apart, driven opposite ways, joined by half circles."""
    r = gap_m / 2.0
    a = np.linspace(-np.pi / 2, np.pi / 2, 40)
    east = np.column_stack([np.linspace(0.0, straight_m, 50), np.full(50, -r)])
    turn_east = np.column_stack([straight_m + r * np.cos(a), r * np.sin(a)])
    west = np.column_stack([np.linspace(straight_m, 0.0, 50), np.full(50, r)])
    turn_west = np.column_stack([-r * np.cos(a), -r * np.sin(a)])
    return Circuit.from_centreline("stadium", ["e"], np.vstack([east, turn_east, west, turn_west]))


def test_the_default_gap_is_the_default_cars_turning_circle_less_a_lanes_play():
    car = TrackEnvConfig()
    gap = min_u_bend_gap_m(car.speed_mps, car.yaw_rate_deg_s, car.car_width_m)
    assert gap == min_u_bend_gap_m()  # bends' defaults are TrackEnvConfig's
    assert gap == pytest.approx(2 * 8.0 / np.radians(90.0) - (3.2 - 1.8))


@pytest.mark.parametrize("gap_m, bends", [(6.0, 2), (8.0, 2), (9.6, 0), (30.0, 0)])
def test_a_hairpin_closer_than_the_car_turns_is_found_at_both_ends(gap_m, bends):
    found = tight_u_bends(stadium(gap_m), min_u_bend_gap_m())
    assert len(found) == bends
    for bend in found:
        assert bend.gap_m == pytest.approx(gap_m, abs=0.2)
        assert bend.x_m < 0.0 + 30 or bend.x_m > 100.0 - 30  # near a turn, not mid-straight


def test_a_divided_street_driven_out_and_back_far_apart_is_no_bend():
    """East along y = 0 and, after a 1.4 km detour, west along y = 6: opposite and 6 m
    apart, but each way round from one to the other is a long drive, not a turn round."""
    corners = [
        (0, 0),
        (300, 0),
        (300, 400),
        (600, 400),
        (600, 6),
        (-300, 6),
        (-300, -400),
        (0, -400),
    ]
    circuit = Circuit.from_centreline("long way round", ["e"], np.array(corners, dtype=float))
    assert tight_u_bends(circuit, min_u_bend_gap_m()) == []


def test_random_loops_of_a10kw_all_double_back_so_none_is_sampled():
    """Every loop of the wheel's A10KW net turns round where a divided one-lane street ends
    (~6 m between its halves): without the gap they are sampled, with it the error says why."""
    net = read_net(street_nets.a10kw())
    assert random_loops(net, 1, 4, 800, 3000)  # U-turn-free by SUMO's flags
    with pytest.raises(UserError, match="U-bends narrower than 8.8 m"):
        random_loops(net, 1, 4, 800, 3000, min_u_bend_gap_m=min_u_bend_gap_m())
    scenario = load_scenario(SCENARIOS / "pending" / "a10kw.toml")
    with pytest.raises(UserError, match=r"a10kw.toml: \[track\] circuit = 'random'.*U-bends"):
        scenario.track_config()
    # a car that turns on the spot (a huge yaw rate) could drive them: the gap is the car's
    nimble = dataclasses.replace(scenario.env, yaw_rate_deg_s=900.0)
    assert dataclasses.replace(scenario, env=nimble).track_config().edges


def test_the_rasterise_check_warns_about_a_tight_u_bend():
    circuit = stadium(6.0)
    transform = GeoTransform(x_min_m=-20.0, y_max_m=20.0, m_per_px=0.5, width_px=280, height_px=80)
    road = np.ones((80, 280), dtype=bool)
    report = check_track(road, transform, circuit)
    assert not report.ok and len(report.u_bends) == 2
    assert any("doubles back more tightly than the car" in line for line in report.lines())
    wide = check_track(road, transform, stadium(12.0))
    assert wide.ok and "check: the circuit never doubles back" in wide.lines()[-1]


def test_train_and_evaluate_warn_about_a_track_with_a_tight_u_bend():
    from memphis_sumo.envs.multi_track import laps_out_of_reach
    from memphis_sumo.envs.track_env import MemphisTrackEnv
    from memphis_sumo.track.build import Track

    transform = GeoTransform(x_min_m=-20.0, y_max_m=20.0, m_per_px=0.5, width_px=280, height_px=80)
    road = np.ones((80, 280), dtype=bool)
    for gap_m, bends in ((6.0, 2), (12.0, 0)):
        track = Track(road, transform, stadium(gap_m), "stadium", approximate=False)
        lines = laps_out_of_reach(MemphisTrackEnv(track=track))
        assert len(lines) == bends
        assert all("track 'stadium': the circuit doubles back" in line for line in lines)
