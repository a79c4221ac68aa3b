"""Ray casting and the distance field against brute-force references (hypothesis)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from memphis_sumo.sim.distance import distance_field
from memphis_sumo.sim.rays import cast_rays


def blocked(mask: np.ndarray, px: float, py: float) -> bool:
    c, r = math.floor(px), math.floor(py)
    h, w = mask.shape
    return c < 0 or r < 0 or c >= w or r >= h or not mask[r, c]


def march(mask, x, y, a, max_range, step):
    """Brute force: extend the ray `step` px at a time until it reads a blocked pixel."""
    dx, dy = math.cos(a), -math.sin(a)
    n = int(max_range / step)
    for k in range(n + 1):
        t = k * step
        if blocked(mask, x + t * dx, y + t * dy):
            return t
    return max_range


def exact_entry(mask, x, y, a, max_range):
    """Exact reference: walk cell boundaries (Amanatides-Woo) in plain Python."""
    dx, dy = math.cos(a), -math.sin(a)
    t = 0.0
    while t < max_range:
        px, py = x + t * dx, y + t * dy
        if blocked(mask, px, py):
            return t
        c, r = math.floor(px), math.floor(py)
        tx = (c + 1 - px) / dx if dx > 1e-12 else (c - px) / dx if dx < -1e-12 else 1e30
        ty = (r + 1 - py) / dy if dy > 1e-12 else (r - py) / dy if dy < -1e-12 else 1e30
        t += min(tx, ty) + 1e-9
    return max_range


def pixel_span(mask, x, y, a, t_hit):
    """(entry, exit) distances of the ray in the blocked pixel it enters at t_hit."""
    dx, dy = math.cos(a), -math.sin(a)
    t = t_hit + 1e-5
    c, r = math.floor(x + t * dx), math.floor(y + t * dy)
    if not blocked(mask, x + t * dx, y + t * dy):
        return t_hit, t_hit  # the ray only grazed a blocked pixel's corner: a span of ~0
    lo, hi = -math.inf, math.inf
    for o, d, cell in ((x, dx, c), (y, dy, r)):
        if abs(d) < 1e-12:
            continue
        ta, tb = (cell - o) / d, (cell + 1 - o) / d
        lo, hi = max(lo, min(ta, tb)), min(hi, max(ta, tb))
    return lo, hi


def random_mask(seed: int, h: int, w: int, density: float) -> np.ndarray:
    rng = np.random.default_rng(seed)
    m = rng.random((h, w)) >= density
    m[h // 2 - 2 : h // 2 + 3, w // 2 - 2 : w // 2 + 3] = True  # free start area
    return m


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    h=st.integers(12, 60),
    w=st.integers(12, 60),
    density=st.floats(0.0, 0.15),
    ox=st.floats(-2.0, 2.0),
    oy=st.floats(-2.0, 2.0),
    heading=st.floats(-math.pi, math.pi),
)
def test_rays_match_brute_force(seed, h, w, density, ox, oy, heading):
    mask = random_mask(seed, h, w, density)
    x, y = w / 2 + ox * 0.5, h / 2 + oy * 0.5
    angles = np.radians(np.linspace(90, -90, 13))
    max_range = 80.0
    got = cast_rays(mask, [x], [y], [heading], angles, max_range)[0]
    for j, rel in enumerate(angles):
        a = heading + rel
        exact = exact_entry(mask, x, y, a, max_range)
        # a ray passing within ~1e-6 px of a pixel corner may enter either neighbour (the
        # kernel nudges each step by 1e-6 px): then either side's answer is right
        side = (1e-5 * math.sin(a), 1e-5 * math.cos(a))
        answers = [exact] + [
            exact_entry(mask, x + k * side[0], y + k * side[1], a, max_range) for k in (-1, 1)
        ]
        assert min(abs(got[j] - e) for e in answers) < 1e-3, (j, got[j], answers)
        if abs(got[j] - exact) >= 1e-3:
            continue  # the corner case above: the march comparison below assumes no ambiguity
        coarse = march(mask, x, y, a, max_range, 1.0)
        # the 1-px march overshoots the exact entry by < 1 px unless it stepped over the corner
        # of the blocked pixel we hit: then the ray's span inside that pixel holds no whole-pixel
        # sample. The overshoot is measured from `exact`, not from our float32 reading, which
        # may round an entry of 3 + 4e-16 down to 3.0 and fake an overshoot of exactly 1 px.
        assert got[j] <= coarse + 1e-3
        if coarse - exact >= 1.0:
            t_in, t_out = pixel_span(mask, x, y, a, got[j])
            assert math.floor(t_out - 1e-6) < math.ceil(t_in + 1e-6), (t_in, t_out, coarse)


def street_grid(seed: int, size: int = 420) -> np.ndarray:
    """Streets 7-15 px wide on a jittered grid, with a few blocked islands: long corridors
    where rays take many cone jumps, walk along walls and jump again."""
    rng = np.random.default_rng(seed)
    m = np.zeros((size, size), bool)
    for k in range(5):
        at = 20 + k * 90 + int(rng.integers(-8, 9))
        width = int(rng.integers(7, 16))
        m[at : at + width, 5 : size - 5] = True
        m[5 : size - 5, at : at + width] = True
    for _ in range(12):
        r, c = rng.integers(0, size - 4, size=2)
        m[r : r + 3, c : c + 3] = False
    return m


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_long_rays_on_streets_match_the_exact_walk(seed):
    """Rays up to 1000 px down streets (cone jumps capped at 254 px, walks, jumps again)."""
    mask = street_grid(seed)
    rng = np.random.default_rng(seed)
    rows, cols = np.nonzero(mask)
    pick = rng.integers(len(rows), size=6)
    x = cols[pick] + rng.random(6)
    y = rows[pick] + rng.random(6)
    heading = rng.uniform(-math.pi, math.pi, 6)
    angles = np.radians(np.linspace(60, -60, 7))
    got = cast_rays(mask, x, y, heading, angles, 1000.0)
    for i in range(6):
        for j, rel in enumerate(angles):
            a = heading[i] + rel
            exact = exact_entry(mask, x[i], y[i], a, 1000.0)
            side = (1e-5 * math.sin(a), 1e-5 * math.cos(a))  # corner ambiguity, as above
            answers = [exact] + [
                exact_entry(mask, x[i] + k * side[0], y[i] + k * side[1], a, 1000.0)
                for k in (-1, 1)
            ]
            assert min(abs(got[i, j] - e) for e in answers) < 1e-3, (i, j, got[i, j], answers)


def test_rays_known_geometry():
    mask = np.zeros((200, 300), bool)
    mask[20:180, 20:280] = True
    mask[60:140, 60:240] = False
    d = cast_rays(mask, [40.0], [100.0], [math.pi / 2], np.radians([0, -90, 90, 45]), 1000.0)[0]
    np.testing.assert_allclose(d, [80.0, 20.0, 20.0, 20.0 * math.sqrt(2)], atol=1e-4)
    # capped at max_range in a long open corridor
    d = cast_rays(mask, [40.0], [100.0], [math.pi / 2], [0.0], 50.0)[0]
    assert d[0] == 50.0
    # from a blocked pixel: zero
    assert cast_rays(mask, [100.0], [100.0], [0.0], [0.0], 1000.0)[0, 0] == 0.0


def test_rays_batch_and_obstacles():
    mask = np.ones((100, 100), bool)
    obstacles = np.array([[60.0, 50.0, 0.0, 5.0, 2.0], [30.0, 20.0, math.pi / 4, 3.0, 3.0]])
    d = cast_rays(
        mask, [50.0, 50.0], [50.0, 50.0], [0.0, math.pi], [0.0], 1000.0, obstacles=obstacles
    )
    assert abs(d[0, 0] - 5.0) < 1e-6  # east: into the rectangle's near face at x=55
    assert abs(d[1, 0] - 50.0) < 1e-4  # west: the raster edge at x=0
    # a rotated obstacle hit face-on along its own axis
    rot = np.array([[50.0, 30.0, math.pi / 2, 4.0, 1.0]])  # long axis points north (up)
    d = cast_rays(mask, [50.0], [50.0], [math.pi / 2], [0.0], 1000.0, obstacles=rot)
    assert abs(d[0, 0] - 16.0) < 1e-6


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    cx=st.floats(10, 90),
    cy=st.floats(10, 90),
    h=st.floats(-math.pi, math.pi),
    hl=st.floats(0.5, 8),
    hw=st.floats(0.5, 4),
    a=st.floats(-math.pi, math.pi),
)
def test_ray_obstacle_matches_fine_march(seed, cx, cy, h, hl, hw, a):
    mask = np.ones((100, 100), bool)
    ob = np.array([[cx, cy, h, hl, hw]])
    x, y = 50.0, 50.0

    def inside(px, py):
        ux, uy = math.cos(h), -math.sin(h)
        rx, ry = px - cx, py - cy
        return abs(rx * ux + ry * uy) <= hl and abs(-rx * uy + ry * ux) <= hw

    got = cast_rays(mask, [x], [y], [a], [0.0], 1000.0, obstacles=ob)[0, 0]
    dx, dy = math.cos(a), -math.sin(a)
    ref = exact_entry(mask, x, y, a, 1000.0)
    t = 0.0
    while t < ref:
        if inside(x + t * dx, y + t * dy):
            ref = t
            break
        t += 0.005
    assert got <= ref + 1e-6
    assert ref - got < 0.01 or not inside(x + (ref - 0.005) * dx, y + (ref - 0.005) * dy)


def test_distance_field_matches_brute_force():
    rng = np.random.default_rng(0)
    for _ in range(15):
        m = rng.random((rng.integers(1, 25), rng.integers(1, 25))) < 0.85
        d = distance_field(m)
        h, w = m.shape
        padded = np.ones((h + 2, w + 2), bool)
        padded[1:-1, 1:-1] = ~m
        br, bc = np.nonzero(padded)
        rr, cc = np.mgrid[0:h, 0:w]
        ref = np.sqrt(((rr[..., None] + 1 - br) ** 2 + (cc[..., None] + 1 - bc) ** 2).min(-1))
        np.testing.assert_allclose(d, ref, atol=1e-4)
        assert d.dtype == np.float32
