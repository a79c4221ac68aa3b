"""The warm-state cache: bounded, and a state SUMO cannot load is simulated again."""

from __future__ import annotations

import os

from memphis_sumo import paths
from memphis_sumo.scenario import load_scenario
from memphis_sumo.sumo.backend import Backend, sumo_args
from memphis_sumo.sumo.warm_states import prune, start_warmed_up, warm_state_file


def test_prune_keeps_the_most_recently_used_states_and_nothing_else(tmp_path):
    other = tmp_path / "notes.txt"
    other.write_text("not ours")
    for k in range(5):
        state = tmp_path / f"warm-{k}.xml.gz"
        state.write_bytes(b"x")
        os.utime(state, (1000 + k, 1000 + k))
    prune(tmp_path, keep=2)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "notes.txt",
        "warm-3.xml.gz",
        "warm-4.xml.gz",
    ]


def test_prune_skips_a_state_another_process_removed(tmp_path):
    # a dangling link stands for a file that vanished between listing and stat
    (tmp_path / "warm-gone.xml.gz").symlink_to(tmp_path / "missing")
    for k in range(3):
        (tmp_path / f"warm-{k}.xml.gz").write_bytes(b"x")
    prune(tmp_path, keep=1)
    assert len(list(tmp_path.glob("warm-[0-9].xml.gz"))) == 1


def test_a_corrupt_cached_state_is_simulated_again(uofm_network):
    scenario = load_scenario(paths.SCENARIOS_DIR / "light_traffic.toml")
    files = scenario.sumo_files()
    args = sumo_args(str(files.net_file), str(files.routes_file), step_length_s=0.2, seed=987)
    state = warm_state_file(args, 25)
    state.write_bytes(b"this is not a SUMO state")
    backend = Backend("libsumo")
    try:
        start_warmed_up(backend, args, 25)
        assert backend.time_s() == 5.0  # 25 steps of 0.2 s, loaded from the new state
    finally:
        backend.close()
    assert state.stat().st_size > 100
