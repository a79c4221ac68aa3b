"""The side-by-side traffic table (demo report, docs/results/traffic): rates per km and the
ratios against SUMO's driver, from real summaries of episode records."""

from __future__ import annotations

from memphis_sumo.experiments.sumo_driver import SumoDriverLap
from memphis_sumo.experiments.traffic_runs import TrafficEpisode, summarise_traffic
from memphis_sumo.report.traffic_report import comparison_markdown


def _episode(seed: int, lap: bool, distance_m: float, collision: str | None) -> TrafficEpisode:
    return TrafficEpisode(
        seed=seed, reward=0.0, steps=2000, lap_completed=lap, progress=1.0 if lap else 0.5,
        distance_m=distance_m, collision=collision, collision_vehicle=None,
        collision_oncoming=False, mean_vehicles_nearby=1.0, mean_vehicles_running=40.0,
        max_vehicles_running=50, teleported=0, sumo_error=None, red_light_violations=1,
        mean_speed_mps=6.0, lap_time_s=400.0 if lap else None, min_ttc_s=1.5,
    )  # fmt: skip


def test_comparison_rows_are_against_the_sumo_driver():
    driver = [SumoDriverLap(seed, True, 250.0, 12.0, 3000.0, 0) for seed in (1, 2)]
    rule = summarise_traffic(
        [_episode(1, True, 3000.0, None), _episode(2, False, 1000.0, "vehicle")],
        driver, scenario_name="light_traffic_lanes",
    )  # fmt: skip
    table = comparison_markdown([("speed-aware rule", rule)], rule["sumo_driver"])
    header, _, row, anchor = table.splitlines()
    cells = dict(zip(header.split(" | "), row.split(" | "), strict=True))
    assert cells["laps"] == "50%"
    assert cells["vehicle collisions / km"] == "0.25"  # 1 in 4 km
    assert cells["red-light violations"] == "2"
    assert cells["speed vs SUMO driver"] == "0.50"  # 6 / 12 m/s
    assert cells["lap time vs SUMO driver"] == "1.60"  # 400 / 250 s
    assert anchor.startswith("| SUMO driver (anchor) |") and "| 250.0 | 1.00 |" in anchor
