"""Footprint collision (mask and SAT) and kinematics against brute-force references."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from memphis_sumo.sim.collision import footprint_collision
from memphis_sumo.sim.kinematics import step_kinematics


def corners(x, y, h, hl, hw):
    ux, uy = math.cos(h), -math.sin(h)
    vx, vy = -uy, ux
    return np.array(
        [
            [x + a * hl * ux + b * hw * vx, y + a * hl * uy + b * hw * vy]
            for a, b in ((1, 1), (1, -1), (-1, -1), (-1, 1))
        ]
    )


def rect_overlaps_square(poly: np.ndarray, c: int, r: int) -> bool:
    """Exact SAT between a convex polygon and the unit square of pixel (r, c)."""
    sq = np.array([[c, r], [c + 1, r], [c + 1, r + 1], [c, r + 1]], float)
    for p in (poly, sq):
        for i in range(len(p)):
            e = p[(i + 1) % len(p)] - p[i]
            n = np.array([-e[1], e[0]])
            a, b = poly @ n, sq @ n
            if a.max() < b.min() or b.max() < a.min():
                return False
    return True


@settings(max_examples=80, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    x=st.floats(8, 32),
    y=st.floats(8, 32),
    h=st.floats(-math.pi, math.pi),
    hl=st.floats(0.5, 6),
    hw=st.floats(0.3, 3),
)
def test_mask_collision_matches_exact_overlap(seed, x, y, h, hl, hw):
    rng = np.random.default_rng(seed)
    mask = rng.random((40, 40)) > 0.02
    got, _ = footprint_collision(mask, x, y, h, hl, hw)
    # exact: does the rectangle overlap a blocked pixel? Cases within 1e-6 px of touching one
    # (a shrunk rectangle misses but a grown one hits) may go either way.
    grown = corners(x, y, h, hl + 1e-6, hw + 1e-6)
    shrunk = corners(x, y, h, hl - 1e-6, hw - 1e-6)
    blocked = list(zip(*np.nonzero(~mask), strict=False))
    hits_grown = any(rect_overlaps_square(grown, c, r) for r, c in blocked)
    hits_shrunk = any(rect_overlaps_square(shrunk, c, r) for r, c in blocked)
    if hits_shrunk:
        assert got == "road"
    if not hits_grown:
        assert got is None


@settings(max_examples=150, deadline=None)
@given(
    x2=st.floats(-10, 10),
    y2=st.floats(-10, 10),
    h1=st.floats(-math.pi, math.pi),
    h2=st.floats(-math.pi, math.pi),
    hl2=st.floats(0.5, 5),
    hw2=st.floats(0.5, 3),
)
def test_vehicle_collision_matches_polygon_sat(x2, y2, h1, h2, hl2, hw2):
    mask = np.ones((100, 100), bool)
    a = corners(50, 50, h1, 4, 1.5)
    b = corners(50 + x2, 50 + y2, h2, hl2, hw2)
    sep = False
    for p in (a, b):
        for i in range(4):
            e = p[(i + 1) % 4] - p[i]
            n = np.array([-e[1], e[0]])
            pa, pb = a @ n, b @ n
            if pa.max() < pb.min() - 1e-9 or pb.max() < pa.min() - 1e-9:
                sep = True
    obstacles = np.array([[0.0, 0.0, 0.0, 1.0, 1.0], [50 + x2, 50 + y2, h2, hl2, hw2]])
    kind, idx = footprint_collision(mask, 50, 50, h1, 4, 1.5, obstacles=obstacles)
    if sep:
        assert kind is None and idx == -1
    else:
        assert kind == "vehicle" and idx == 1


def test_leaving_the_raster_is_a_collision():
    mask = np.ones((20, 20), bool)
    assert footprint_collision(mask, 10, 10, 0.0, 3, 1)[0] is None
    assert footprint_collision(mask, 18.5, 10, 0.0, 3, 1)[0] == "road"
    assert footprint_collision(mask, -1, 10, 0.0, 3, 1)[0] == "road"


def test_rectangle_wider_than_a_run_cap():
    """Free runs are capped at 255 px: a 580 px long footprint still sees one blocked pixel."""
    mask = np.ones((12, 600), bool)
    assert footprint_collision(mask, 300, 6, 0.0, 290, 2)[0] is None
    mask[7, 480] = False
    assert footprint_collision(mask, 300, 6, 0.0, 290, 2)[0] == "road"


def test_kinematics_circle_and_straight():
    x = np.array([0.0, 0.0, 0.0])
    y = np.array([0.0, 0.0, 0.0])
    h = np.array([0.0, 0.0, math.pi / 2])
    n = 36
    for _ in range(n):  # LEFT, RIGHT, STRAIGHT: 10 deg a step -> a full circle in 36 steps
        step_kinematics(x, y, h, np.array([0, 1, 2]), 1.0, math.radians(10))
    np.testing.assert_allclose([x[0], y[0]], [0, 0], atol=1e-9)  # closed circle
    np.testing.assert_allclose([x[1], y[1]], [0, 0], atol=1e-9)
    assert abs(h[0]) < 1e-9 and abs(h[1]) < 1e-9
    # straight north: row decreases (row 0 is the north edge)
    np.testing.assert_allclose([x[2], y[2]], [0, -36], atol=1e-9)
    # left turns counter-clockwise in the world: from east, the first step moves north (y_px < 0)
    x, y, h = np.zeros(1), np.zeros(1), np.zeros(1)
    step_kinematics(x, y, h, np.array([0]), 1.0, math.radians(10))
    assert y[0] < 0 and h[0] > 0
