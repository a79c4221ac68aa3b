"""Progress along a closed polyline (the circuit's centreline): per-car projection kernels.

Plain arrays in, arc length out, in whatever unit the arrays share (metres or pixels): the
circuit (track/), the batched step (sim/batch.py) and the scripted driver all call these.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def progress_kernel(cx, cy, s_cum, x, y, hint_index, window):  # pragma: no cover - numba
    """Arc length of (x, y)'s projection on the closed polyline (cx, cy), and its segment.

    Searches segments `hint_index - window .. hint_index + window` (wrapping around the loop),
    so a per-step call costs O(window); `hint_index < 0` searches all segments (use at reset).
    Units are whatever cx/cy/s_cum/x/y share (metres or pixels). Returns `(s, index)` with
    `0 <= s < length` and `index` the segment to pass as the next hint. Runs once per car and
    step, so the loop keeps to squared distances and one division per segment.
    """
    n_seg = len(cx) - 1
    if hint_index < 0 or 2 * window + 1 >= n_seg:
        i, count = 0, n_seg
    else:
        i, count = hint_index - window, 2 * window + 1
        if i < 0:
            i += n_seg
    best_d2 = np.inf
    best_t = 0.0
    best_i = 0
    for _ in range(count):
        dx = cx[i + 1] - cx[i]
        dy = cy[i + 1] - cy[i]
        seg2 = dx * dx + dy * dy
        t = 0.0
        if seg2 > 0.0:
            t = min(1.0, max(0.0, ((x - cx[i]) * dx + (y - cy[i]) * dy) / seg2))
        ex = x - cx[i] - t * dx
        ey = y - cy[i] - t * dy
        d2 = ex * ex + ey * ey
        if d2 < best_d2:
            best_d2, best_t, best_i = d2, t, i
        i += 1
        if i == n_seg:
            i = 0
    s = s_cum[best_i] + best_t * (s_cum[best_i + 1] - s_cum[best_i])
    if s >= s_cum[n_seg]:
        s -= s_cum[n_seg]
    return s, best_i


@numba.njit(cache=True, nogil=True)
def progress_batch(cx, cy, s_cum, xs, ys, hints, window, out_s, out_index):  # pragma: no cover
    """`progress_kernel` for N cars: fills out_s[N] and out_index[N] (also the next hints)."""
    for n in range(len(xs)):
        s, i = progress_kernel(cx, cy, s_cum, xs[n], ys[n], hints[n], window)
        out_s[n] = s
        out_index[n] = i


@numba.njit(cache=True, nogil=True, inline="always")
def point_ahead(cx, cy, s_cum, s, index, ahead):  # pragma: no cover - numba
    """The point `ahead` along the closed polyline from arc length `s` on segment `index`
    (what `progress_kernel` returned): the route point a navigation cue points at."""
    n_seg = len(cx) - 1
    length = s_cum[n_seg]
    target = s + ahead % length
    i = index
    for _ in range(n_seg + 1):  # at most once round the loop
        if s_cum[i + 1] >= target:
            break
        i += 1
        if i == n_seg:
            i = 0
            target -= length
    span = s_cum[i + 1] - s_cum[i]
    t = min(1.0, max(0.0, (target - s_cum[i]) / span)) if span > 0.0 else 0.0
    return cx[i] + t * (cx[i + 1] - cx[i]), cy[i] + t * (cy[i + 1] - cy[i])
