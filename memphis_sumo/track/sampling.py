"""Random circuits: distinct closed loops of a length range sampled from any SUMO net, seeded.

A loop is the shortest path from a random edge to a second random edge reachable from it and
the shortest path back, over passenger edges without U-turns (the same graph as
`circuit.route_edges`). It is kept if it drives no edge twice, no undivided two-way street
both ways (an out-and-back), its length lies in the range and its edge set is new, and, given
the car's `min_u_bend_gap_m` (`track.bends`), if it never doubles back more tightly than the
car can turn round (a divided street driven out and back through a hairpin at its end).
"""

from __future__ import annotations

import math

import numpy as np

from memphis_sumo.errors import UserError
from memphis_sumo.track.bends import tight_u_bends
from memphis_sumo.track.circuit import (
    Circuit,
    _dijkstra,
    _path,
    _repeats,
    _successors,
    build_circuit,
    edge_centreline,
)
from memphis_sumo.track.netdata import NetData
from memphis_sumo.track.raster import reverse_edges

TRIES_PER_CIRCUIT = 200  # start edges tried per wanted circuit before giving up


def random_loops(
    net: NetData,
    count: int,
    seed: int,
    min_length_m: float,
    max_length_m: float,
    min_u_bend_gap_m: float | None = None,
) -> list[tuple[str, ...]]:
    """`count` distinct edge loops (in driving order) of min..max metres of edges, seeded;
    with `min_u_bend_gap_m`, none that doubles back more tightly (`tight_u_bends`)."""
    if count < 1:
        raise UserError(f"random circuits: count {count!r}: expected >= 1")
    if not (0 < min_length_m <= max_length_m and math.isfinite(max_length_m)):
        raise UserError(
            f"random circuits: length range {min_length_m!r}..{max_length_m!r} m: expected "
            "0 < min <= max"
        )
    rng = np.random.default_rng(seed)
    succ = _successors(net)
    reverse = reverse_edges(net)
    starts = sorted(e for e, out in succ.items() if out)
    if not starts:
        raise UserError(f"{net.path}: no passenger edge with a way on (no loops possible)")
    seen: set[frozenset[str]] = set()
    loops: list[tuple[str, ...]] = []
    trees: dict[str, tuple[dict, dict]] = {}

    def tree(e: str):
        if e not in trees:
            trees[e] = _dijkstra(net, succ, e)
        return trees[e]

    tries = 0
    while len(loops) < count and tries < TRIES_PER_CIRCUIT * count:
        tries += 1
        a = starts[int(rng.integers(len(starts)))]
        dist, prev = tree(a)
        far = sorted(b for b, d in dist.items() if 0.2 * min_length_m <= d <= max_length_m)
        if not far:
            continue
        b = far[int(rng.integers(len(far)))]
        back_dist, back_prev = tree(b)
        if a not in back_dist:
            continue
        loop = _path(prev, a, b) + _path(back_prev, b, a)[1:-1]
        length = sum(net.edges[e].length_m for e in loop)
        if not (min_length_m <= length <= max_length_m) or len(loop) < 2:
            continue
        key = frozenset(loop)
        if key in seen or _repeats(net, loop, reverse) != (1, 1):
            continue
        seen.add(key)
        if min_u_bend_gap_m is not None and _doubles_back(net, loop, reverse, min_u_bend_gap_m):
            continue
        loops.append(tuple(loop))
    if len(loops) < count:
        bends = ""
        if min_u_bend_gap_m is not None:
            bends = f" or U-bends narrower than {min_u_bend_gap_m:.1f} m (too tight for the car to turn)"
        raise UserError(
            f"{net.path}: found {len(loops)} of {count} distinct loops of "
            f"{min_length_m:g}-{max_length_m:g} m without U-turns{bends} in {tries} tries "
            "(try a wider length range or fewer circuits)"
        )
    return loops


def _doubles_back(net: NetData, loop: list[str], reverse: dict[str, str], gap_m: float) -> bool:
    """The loop's edges (without the junction joins, which only round the bends off) come
    back alongside themselves closer than `gap_m`."""
    pieces = np.vstack([edge_centreline(net, e, reverse) for e in loop])
    return bool(tight_u_bends(Circuit.from_centreline("candidate", loop, pieces), gap_m))


def random_circuits(
    net: NetData,
    count: int,
    seed: int,
    min_length_m: float,
    max_length_m: float,
    name: str | None = None,
    min_u_bend_gap_m: float | None = None,
) -> list[Circuit]:
    """`random_loops` as Circuits named `<name>-<seed>-<i>` (name: the net file's stem)."""
    stem = name or net.path.name.split(".")[0]
    loops = random_loops(net, count, seed, min_length_m, max_length_m, min_u_bend_gap_m)
    return [
        build_circuit(net, f"{stem}-random{seed}-{i}", edges=loop) for i, loop in enumerate(loops)
    ]
