"""Sensor benchmark: the paper's pixel-by-pixel ray march vs our kernels, side by side in one run.

Reference (the paper's pygame game): each of the 7 rays is extended one pixel at a time from the
car until the pixel it reads (`Surface.get_at`, one call per pixel, plain Python) is off the
road or 1000 px are reached. Ours: cone steps on a precomputed cone map (`sim.cone`), exact
cell steps near walls, inside one fused numba call per step (kinematics, collision, rays,
progress, reward).

    (a) single car: `gymnasium.make("MemphisTrack-v0")` steps/s; the reference env is the same
        env with its observation replaced by the reference sensor readings.
    (b) batched: car-steps/s of the N-car vector env (default N = 1024), with the share of the
        time spent in the fused kernel (the rest is gymnasium bookkeeping: autoreset, infos);
        the reference runs the same vector env and reads the reference sensors for every car.

Both run on the default circuit (campus_loop) with random spawns and uniformly random actions
(the exploration phase of DQN training), autoresetting crashed cars. The batched figures are the
median of several rounds, with the 1- and 2-thread runs alternating: on this VM the same code's
rate swings by up to 2x from minute to minute. The machine may be shared: run it on a quiet one
for figures to quote.

    python scripts/bench_sensors.py [--seconds S] [--num-cars N] [--rounds R]
"""

from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")


class PaperSensors:
    """The paper's sensor: march each ray 1 px at a time reading pixels off a pygame Surface."""

    def __init__(self, mask: np.ndarray, angles_rad: np.ndarray, max_range: int = 1000) -> None:
        import pygame

        rgb = np.zeros((*mask.shape, 3), dtype=np.uint8)
        rgb[mask] = (255, 255, 255)
        self.surface = pygame.surfarray.make_surface(rgb.transpose(1, 0, 2))
        self.road = self.surface.map_rgb((255, 255, 255))
        self.width, self.height = mask.shape[1], mask.shape[0]
        self.angles = [float(a) for a in angles_rad]
        self.max_range = max_range

    def read(self, x: float, y: float, heading: float) -> list[float]:
        """Distances (px) of each ray from (x, y) px, heading CCW in the world."""
        out = []
        get_at = self.surface.get_at_mapped
        for rel in self.angles:
            a = heading + rel
            dx, dy = math.cos(a), -math.sin(a)
            length = 0
            while length < self.max_range:
                length += 1
                px, py = int(x + dx * length), int(y + dy * length)
                if not (0 <= px < self.width and 0 <= py < self.height):
                    break
                if get_at((px, py)) != self.road:
                    break
            out.append(float(length))
        return out


def exact_distance(mask: np.ndarray, x: float, y: float, a: float, max_range: float) -> float:
    """Exact entry distance into the first blocked pixel, walking cell boundaries (plain Python)."""
    dx, dy = math.cos(a), -math.sin(a)
    h, w = mask.shape
    t = 0.0
    while t < max_range:
        px, py = x + t * dx, y + t * dy
        c, r = math.floor(px), math.floor(py)
        if c < 0 or r < 0 or c >= w or r >= h or not mask[r, c]:
            return t
        tx = (c + 1 - px) / dx if dx > 1e-12 else (c - px) / dx if dx < -1e-12 else 1e30
        ty = (r + 1 - py) / dy if dy > 1e-12 else (r - py) / dy if dy < -1e-12 else 1e30
        t += min(tx, ty) + 1e-9
    return max_range


def reference_obs(world, sensors: PaperSensors, i: int = 0) -> np.ndarray:
    """The paper's sensor readings (normalised) for car i of a CarWorld."""
    from memphis_sumo.sim import batch

    off = world.kernel_params[batch.P_SENSOR_OFFSET_PX]
    x, y, h = world.state[i, batch.X], world.state[i, batch.Y], world.state[i, batch.H]
    d = sensors.read(x + off * math.cos(h), y - off * math.sin(h), h)
    return np.asarray(d, dtype=np.float32) / np.float32(world.params.max_range_px)


def make_reference_env(env, sensors: PaperSensors):
    """The same env, with `_observe` reading the paper's sensors instead of ours."""
    base = env.unwrapped
    base._observe = lambda: reference_obs(base.world, sensors)
    return env


def bench_single(env, seconds: float, seed: int) -> tuple[float, int]:
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, 3, size=1 << 16)
    env.reset(seed=seed)
    steps, t0 = 0, time.perf_counter()
    deadline = t0 + seconds
    while True:
        for k in range(256):
            _, _, term, trunc, _ = env.step(int(actions[(steps + k) & 0xFFFF]))
            if term or trunc:
                env.reset()
        steps += 256
        if time.perf_counter() >= deadline:
            break
    return steps / (time.perf_counter() - t0), steps


def bench_vector(venv, seconds: float, seed: int, sensors: PaperSensors | None, min_steps=1):
    """(car-steps/s, steps, share of the time spent in the fused kernel) of the N-car env."""
    n = venv.num_envs
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, 3, size=(64, n))
    venv.reset(seed=seed)
    world_step = venv.world.step
    in_kernel = [0.0]

    def timed_step(*args):
        t = time.perf_counter()
        world_step(*args)
        in_kernel[0] += time.perf_counter() - t

    venv.world.step = timed_step
    steps, t0 = 0, time.perf_counter()
    try:
        while True:
            venv.step(actions[steps % 64])
            if sensors is not None:  # the reference reads every car's rays the paper's way
                for i in range(n):
                    reference_obs(venv.world, sensors, i)
            steps += 1
            if steps >= min_steps and time.perf_counter() - t0 >= seconds:
                break
    finally:
        del venv.world.step  # back to the bound method
    elapsed = time.perf_counter() - t0
    return steps * n / elapsed, steps, in_kernel[0] / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="time per measurement (3)")
    parser.add_argument("--num-cars", type=int, default=1024, help="cars in the batch (1024)")
    parser.add_argument("--seed", type=int, default=0, help="seed of spawns and actions (0)")
    parser.add_argument(
        "--rounds", type=int, default=5, help="batched measurements per setting (5): the median"
    )
    args = parser.parse_args()
    if args.rounds < 1 or args.seconds <= 0 or args.num_cars < 1:
        parser.error("--rounds and --num-cars must be >= 1, --seconds > 0")

    import gymnasium

    import memphis_sumo  # noqa: F401
    from memphis_sumo.envs.vector_env import MemphisTrackVectorEnv
    from memphis_sumo.sim.batch import P_SENSOR_OFFSET_PX
    from memphis_sumo.track import ensure_track

    track = ensure_track()
    print(
        f"track: {track.name}, {track.mask.shape[1]} x {track.mask.shape[0]} px at "
        f"{track.transform.m_per_px} m/px, circuit {track.circuit.length_m:.0f} m; "
        f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}"
    )
    env = gymnasium.make("MemphisTrack-v0", track=track, random_spawn=True)
    sensors = PaperSensors(track.mask, env.unwrapped.world.angles, 1000)
    ref_env = make_reference_env(
        gymnasium.make("MemphisTrack-v0", track=track, random_spawn=True), sensors
    )
    # warm up (numba compile/cache load) and check both sensors agree on real states
    bench_single(env, 0.2, args.seed)
    e = env.unwrapped
    e.reset(seed=1)
    rng = np.random.default_rng(1)
    vs_exact, vs_march, skipped, n_rays = 0.0, 0.0, 0, 0
    for _ in range(300):
        obs, *_, info = e.step(int(rng.integers(3)))
        if info["collision"]:
            e.reset()
            continue
        ours = obs.astype(np.float64) * e.config.max_range_px
        march = reference_obs(e.world, sensors).astype(np.float64) * e.config.max_range_px
        x, y, h = e.world.state[0, :3]
        off = e.world.kernel_params[P_SENSOR_OFFSET_PX]
        ox, oy = x + off * math.cos(h), y - off * math.sin(h)
        exact = [exact_distance(track.mask, ox, oy, h + a, 1000.0) for a in e.world.angles]
        vs_exact = max(vs_exact, float(np.abs(ours - exact).max()))
        vs_march = max(vs_march, float((march - ours).max()))
        skipped += int(((march - ours) > 1.0).sum())
        n_rays += len(ours)
    print(
        f"agreement on {n_rays} rays: |ours - exact grid walk| <= {vs_exact:.1e} px; the paper's "
        f"1-px march reads up to {vs_march:.1f} px more ({skipped} rays where it stepped over "
        "a pixel corner; elsewhere < 1 px)"
    )

    ours_a, n_a = bench_single(env, args.seconds, args.seed)
    ref_a, n_ra = bench_single(ref_env, args.seconds, args.seed)
    print(
        f"(a) single car env.step: ours {ours_a:12,.0f} steps/s   reference {ref_a:10,.0f} "
        f"steps/s   ratio {ours_a / ref_a:8.1f}x   (target >= 20,000; {n_a} / {n_ra} steps)"
    )
    from memphis_sumo.sim.cone import build_cone_map

    t = time.perf_counter()
    cone = build_cone_map(track.mask)
    print(
        f"cone map: {cone.sectors} sectors, {cone.table.nbytes / 1e6:.1f} MB, built in "
        f"{time.perf_counter() - t:.2f} s (once per process and track)"
    )
    venv = MemphisTrackVectorEnv(args.num_cars, track=track, random_spawn=True)
    rounds: dict[bool, list[tuple[float, int, float]]] = {False: [], True: []}
    for _ in range(args.rounds):  # the two settings alternate, so both see the same machine
        for parallel in (False, True):
            venv.world.parallel = parallel
            bench_vector(venv, 0.2, args.seed, None)
            rounds[parallel].append(bench_vector(venv, args.seconds, args.seed, None))
    import numba

    ref_b, n_rb, _ = bench_vector(venv, args.seconds, args.seed, sensors, min_steps=1)
    for parallel, runs in rounds.items():
        how = f"{numba.get_num_threads()} threads" if parallel else "1 thread"
        rates = sorted(r[0] for r in runs)
        ours_b = float(np.median(rates))
        share = float(np.median([r[2] for r in runs]))
        print(
            f"(b) batched, N = {args.num_cars}, {how}: ours {ours_b:12,.0f} car-steps/s   "
            f"reference {ref_b:10,.0f} car-steps/s   ratio {ours_b / ref_b:8.1f}x   "
            f"(target >= 1,000,000; median of {len(runs)} rounds of {args.seconds:g} s, range "
            f"{rates[0]:,.0f}..{rates[-1]:,.0f}; {sum(r[1] for r in runs)} / {n_rb} steps; "
            f"{100 * share:.0f}% of it in the fused kernel: {ours_b / share:,.0f} car-steps/s "
            "there)"
        )


if __name__ == "__main__":
    main()
