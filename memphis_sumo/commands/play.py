"""`memphis-sumo play`: drive the car yourself with the arrow keys, as in the paper's game."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "play",
        help="drive the track env yourself with the arrow keys",
        description=(
            "Drive the paper's car on the rasterised circuit: hold LEFT or RIGHT to steer, "
            "release to go straight (the three actions of MemphisTrack-v0). The car runs at "
            "constant speed; a crash costs -20 and restarts the episode. Esc or closing the "
            "window quits. The window shows the sensor rays, the trail, reward and progress."
        ),
    )
    p.add_argument(
        "--track-dir",
        type=Path,
        default=None,
        help="a rasterised track directory (default: the embedded campus_loop, built if needed)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the first episode (default: 0)")
    p.add_argument(
        "--random-spawn",
        action="store_true",
        help="start each episode at a random point of the circuit (default: the fixed start)",
    )
    p.add_argument(
        "--view",
        choices=("follow", "full"),
        default="follow",
        help="'follow': a window around the car; 'full': the whole circuit (default: follow)",
    )
    p.add_argument(
        "--size", type=int, default=720, help="window size in pixels, longest side (default: 720)"
    )
    p.add_argument(
        "--fps",
        type=int,
        default=10,
        help="steps per second; 1/dt_s = 5 is real time at the default 0.2 s step (default: 10)",
    )
    p.add_argument(
        "--max-steps",
        type=int,
        default=None,
        help="quit after this many steps in total (default: play until the window is closed)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import dataclasses
    import os

    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    import pygame

    from memphis_sumo.checks import check_int, check_seed
    from memphis_sumo.envs.actions import LEFT, RIGHT, STRAIGHT
    from memphis_sumo.envs.render import TrackRenderer
    from memphis_sumo.envs.track_env import MemphisTrackEnv
    from memphis_sumo.errors import UserError

    for name in ("size", "fps"):
        if getattr(args, name) < 1:
            raise UserError(f"--{name.replace('_', '-')}: expected >= 1, got {getattr(args, name)}")
    if args.max_steps is not None and args.max_steps < 1:
        raise UserError(f"--max-steps: expected >= 1, got {args.max_steps}")
    check_seed(args.seed)
    check_int(args.size, "--size", minimum=1, maximum=8192)
    check_int(args.fps, "--fps", minimum=1, maximum=1000)
    env = MemphisTrackEnv(
        track_dir=args.track_dir, random_spawn=args.random_spawn, render_mode="rgb_array"
    )
    renderer = TrackRenderer(
        env.track.mask,
        view=args.view,
        size_px=max(args.size, 16),
        centreline_px=env.world.centre_px,
        fps=args.fps,
    )
    obs, info = env.reset(seed=args.seed)
    episode, total_steps, episode_reward, best_progress, laps = 1, 0, 0.0, 0.0, 0
    crashes = 0
    running = True
    try:
        while running:
            for event in pygame.event.get() if pygame.display.get_init() else ():
                if event.type == pygame.QUIT or (
                    event.type == pygame.KEYDOWN and event.key == pygame.K_ESCAPE
                ):
                    running = False
            action = STRAIGHT
            if pygame.display.get_init():
                keys = pygame.key.get_pressed()
                if keys[pygame.K_LEFT] and not keys[pygame.K_RIGHT]:
                    action = LEFT
                elif keys[pygame.K_RIGHT] and not keys[pygame.K_LEFT]:
                    action = RIGHT
            obs, reward, term, trunc, info = env.step(action)
            total_steps += 1
            episode_reward += reward
            best_progress = max(best_progress, info["progress"])
            text = (
                f"episode {episode}  step {info['steps']}  reward {episode_reward:+.0f}  "
                f"progress {info['progress'] * 100:5.1f}%  laps {laps}"
            )
            state = dataclasses.replace(env.render_state(), text=text)
            renderer.show(renderer.frame(state), caption=text)
            if term or trunc:
                if info["lap_completed"]:
                    laps += 1
                crashes += bool(info["collision"])
                print(
                    f"episode {episode}: {info['steps']} steps, reward {episode_reward:+.0f}, "
                    f"progress {info['progress'] * 100:.1f}%"
                    + (" (lap!)" if info["lap_completed"] else "")
                    + (f" (crash: {info['collision_type']})" if info["collision"] else "")
                )
                episode += 1
                episode_reward = 0.0
                obs, info = env.reset()
            if args.max_steps is not None and total_steps >= args.max_steps:
                running = False
    finally:
        renderer.close()
        env.close()
    print(
        f"played {total_steps} steps in {episode} episode(s): {laps} lap(s), {crashes} crash(es), "
        f"best progress {best_progress * 100:.1f}%"
    )
    return 0
