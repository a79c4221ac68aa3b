"""Frames show the track, the car, its rays and the trail; `play` runs headless for a few steps."""

from __future__ import annotations

import os

import numpy as np
import pytest

from memphis_sumo import cli
from memphis_sumo.envs.actions import LEFT, STRAIGHT
from memphis_sumo.envs.render import CAR_RGB, OBSTACLE_RGB, RAY_RGB, ROAD_RGB, TRAIL_RGB
from memphis_sumo.envs.track_env import MemphisTrackEnv
from memphis_sumo.track.synthetic import ring_track


@pytest.fixture(scope="module")
def ring():
    return ring_track()


def count(frame: np.ndarray, rgb) -> int:
    return int(np.all(frame == np.array(rgb, np.uint8), axis=-1).sum())


def test_rgb_array_frame_draws_state(ring):
    env = MemphisTrackEnv(track=ring, render_mode="rgb_array", render_view="follow")
    env.reset(seed=0)
    for _ in range(10):
        env.step(STRAIGHT)
    before = env.world.state.copy()
    frame = env.render()
    np.testing.assert_array_equal(env.world.state, before)  # rendering only reads
    assert frame.shape == (720, 720, 3) and frame.dtype == np.uint8
    assert count(frame, ROAD_RGB) > 1000
    assert count(frame, CAR_RGB) > 50
    assert count(frame, RAY_RGB) > 50
    assert count(frame, TRAIL_RGB) > 20
    # the car sits in the middle of the follow view
    ys, xs = np.nonzero(np.all(frame == np.array(CAR_RGB, np.uint8), axis=-1))
    assert abs(xs.mean() - 360) < 10 and abs(ys.mean() - 360) < 10


def test_full_view_and_obstacles(ring):
    class WithCar(MemphisTrackEnv):
        def _obstacles(self):
            return np.array([[300.0, 260.0, 0.3, 9.0, 4.0]])

    env = WithCar(track=ring, render_mode="rgb_array", render_size_px=400)
    env.reset(seed=0)
    env.step(LEFT)
    frame = env.render()
    assert frame.shape == (255, 400, 3)
    assert count(frame, OBSTACLE_RGB) > 10


def test_play_runs_headless(capsys, monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    assert os.environ["SDL_VIDEODRIVER"] == "dummy"
    rc = cli.main(["play", "--max-steps", "15", "--fps", "1000", "--size", "200"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "played 15 steps" in out


def test_play_rejects_bad_options(capsys):
    assert cli.main(["play", "--max-steps", "0"]) == 2
    assert "--max-steps" in capsys.readouterr().err


def test_human_mode_opens_a_window(ring, monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    env = MemphisTrackEnv(track=ring, render_mode="human", render_size_px=160)
    env.reset(seed=0)
    for _ in range(3):
        env.step(STRAIGHT)
    import pygame

    assert pygame.display.get_init() and pygame.display.get_surface().get_size() == (160, 102)
    env.close()
    assert not pygame.display.get_init()
