"""scripts/traffic_learning.py's verdicts: the issue's goals and the metrics worse than the rule."""

from __future__ import annotations

import importlib.util
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "traffic_learning.py"


def _script():
    spec = importlib.util.spec_from_file_location("traffic_learning", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _summary(**changes):
    s = {
        "lap_completion_rate": 1.0,
        "collisions_vehicle_per_km": 0.0,
        "collisions_road_per_km": 0.0,
        "red_light_violations": 0,
        "mean_speed_mps": 11.0,
        "mean_lap_time_s": 265.0,
        "min_ttc_s": 1.0,
        "sumo_driver": {"mean_speed_mps": 11.7},
    }
    return {**s, **changes}


def test_worse_than_the_rule_names_each_metric_it_loses():
    worse = _script().worse_than_rule
    rule = _summary(mean_speed_mps=6.5, mean_lap_time_s=425.0, lap_completion_rate=0.9)
    assert worse(_summary(), rule) == []
    assert worse(_summary(min_ttc_s=0.1), rule) == ["min_ttc_s"]
    no_lap = _summary(lap_completion_rate=0.0, mean_lap_time_s=None)
    assert worse(no_lap, rule) == ["lap_completion_rate", "mean_lap_time_s"]


def test_goals_follow_the_scenario():
    checks = _script().goal_checks
    rule = _summary(mean_speed_mps=6.5, mean_lap_time_s=425.0)
    light = checks("light_traffic_lanes", _summary(lap_completion_rate=0.85), rule)
    assert light["laps >= 90%"] is False and light["red-light violations <= 0"] is True
    rush = checks(
        "rush_hour_lanes", _summary(lap_completion_rate=0.85, red_light_violations=2), rule
    )
    assert rush["laps >= 70%"] is True and "red-light violations <= 0" not in rush
    assert rush["worse than the rule on"] == "lap_completion_rate, red_light_violations"
    slow = checks("rush_hour_lanes", _summary(mean_speed_mps=6.0), rule)
    assert slow["speed >= 60% of SUMO's driver"] is False  # 6.0 / 11.7 < 0.6
