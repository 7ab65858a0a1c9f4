"""The depth stage's inner loop, compiled with numba: trimming foreground fattening.

A matching window that straddles a depth edge is won by the stronger texture, usually the
nearer surface's, so the nearer surface's disparity spreads over up to half a window of the
background beside it ("foreground fattening"). The left-right check does not catch it where the
background next to the edge is occluded in the other image, because there is nothing for the
check to disagree with. A pole in front of pavement then has a band of pavement at the pole's
depth: an upright strip where the ground is.

The image says where the edge truly is. A pixel whose disparity is the foreground's, but which
is separated from the foreground's bulk by a strong intensity edge and joined to the background
with none, lies on the background's side of the object's outline: its disparity is the
foreground's borrowed, and it is dropped (not moved to the background's depth: its own match is
unknown).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba
import numpy as np
from numpy.typing import NDArray

_F = TypeVar("_F", bound=Callable[..., Any])


def _jit(fn: _F) -> _F:
    """Compile with numba (cached on disk, releasing the GIL), keeping the signature for mypy."""
    return cast(_F, numba.njit(cache=True, nogil=True)(fn))


@_jit
def mark_fattened_rows(disp: NDArray[np.float32], edges: NDArray[np.float32], reach: int,
                       jump_px: float, jump_share: float, min_edge: float, look_through: int,
                       hole_px: int, out: NDArray[np.bool_]) -> None:
    """Set ``out`` where a pixel's disparity is borrowed from a nearer surface along its row.

    For each known pixel and each direction along the row, the farther surface begins where
    the disparity drops by ``jump`` = max(``jump_px``, ``jump_share`` x the pixel's) or more
    from one known pixel to the next (a slanted ground's gradual change is no edge) and stays
    down at the next known pixel (one low match is noise); or at a hole (unknown pixels) whose
    first known pixel beyond, at most ``look_through`` on, is that much lower, or which is at
    least ``hole_px`` long (the band occluded in the other image, before a background too
    plain to match). A hole that ends on the same surface ends the search. If that begins
    within ``reach``, with no intensity edge of ``min_edge`` on the way, and such an edge (and
    twice the strongest on the way) lies within ``reach`` on the other side before the
    disparity drops there, the pixel is the background's with the object's disparity.

    Parameters
    ----------
    disp : (H, W) float32, pixels, NaN unknown
    edges : (H, W) float32, the intensity change between each pixel and the one left of it
    out : (H, W) bool, set (never cleared) where the pixel is fattened

    The search goes from event to event (an unknown pixel, or a change of at least
    ``jump_px`` between two known neighbours), found by per-row indexes, and is written out
    in this one loop: a helper taking the arrays costs their reference counts on every call,
    which were most of the time (12 ms a frame against 0.7).
    """
    height, width = disp.shape
    known_after = np.empty(width, dtype=np.int64)  # first known column at or after c
    known_before = np.empty(width, dtype=np.int64)  # ... at or before c
    event_after = np.empty(width, dtype=np.int64)  # first event at or after c
    event_before = np.empty(width, dtype=np.int64)  # ... at or before c
    is_event = np.empty(width, dtype=np.bool_)
    for y in range(height):
        for c in range(width):
            v = disp[y, c]
            event = not math.isfinite(v)
            if not event and c + 1 < width and math.isfinite(disp[y, c + 1]):
                event = abs(v - disp[y, c + 1]) >= jump_px
            is_event[c] = event
        after, e_after = width, width
        for c in range(width - 1, -1, -1):
            if math.isfinite(disp[y, c]):
                after = c
            if is_event[c]:
                e_after = c
            known_after[c] = after
            event_after[c] = e_after
        before, e_before = -1, -1
        for c in range(width):
            if math.isfinite(disp[y, c]):
                before = c
            if is_event[c]:
                e_before = c
            known_before[c] = before
            event_before[c] = e_before
        for x in range(width):
            a = disp[y, x]
            if not math.isfinite(a):
                continue
            jump = max(jump_px, jump_share * a)
            floor = a - jump
            for step in (-1, 1):
                # ---- where the farther surface begins in this direction (0: not in reach)
                k_bg = 0
                pos = x
                while True:
                    if step > 0:
                        e = event_after[pos]
                        if e >= width:
                            break
                        unknown = not math.isfinite(disp[y, e])
                        k = e - x if unknown else e + 1 - x
                        prev = disp[y, e - 1] if unknown else disp[y, e]
                        c = e if unknown else e + 1
                    else:
                        e = event_before[pos - 1] if pos >= 1 else -1
                        if e < 0:
                            break
                        unknown = not math.isfinite(disp[y, e])
                        k = x - e
                        prev = disp[y, e + 1]
                        c = e
                    if k > reach:
                        break
                    if not unknown:
                        if disp[y, c] <= prev - jump:
                            c2 = -2
                            if step > 0 and c + 1 < width:
                                c2 = known_after[c + 1]
                            elif step < 0 and c >= 1:
                                c2 = known_before[c - 1]
                            if 0 <= c2 < width and abs(c2 - c) <= 2 and disp[y, c2] <= prev - jump:
                                k_bg = k
                            break
                        pos = c  # a rise, or a drop smaller than this pixel's jump: go on
                        continue
                    beyond = known_after[c] if step > 0 else known_before[c]
                    if 0 <= beyond < width:
                        n = abs(beyond - c)
                        if n <= look_through and disp[y, beyond] <= prev - jump:
                            k_bg = k
                    else:
                        n = width - c if step > 0 else c + 1
                    if n >= hole_px:
                        k_bg = k
                    break
                if k_bg == 0:
                    continue
                # ---- an outline between the pixel and the background: the object's own.
                # (edges[y, c] is the change between c - 1 and c; stepping by -1 from c + 1 to c
                # crosses edges[y, c + 1])
                toward_bg = 0.0
                for k in range(1, k_bg + 1):
                    c = x + step * k
                    toward_bg = max(toward_bg, edges[y, c] if step > 0 else edges[y, c + 1])
                if toward_bg >= min_edge:
                    continue
                # ---- an outline on the other side, before the disparity drops there: the
                # pixel is background beside the object, carrying the object's disparity
                for k in range(1, reach + 1):
                    c = x - step * k
                    if c < 0 or c >= width:
                        break
                    v = disp[y, c]
                    if math.isfinite(v) and v < floor:
                        break
                    crossed = edges[y, c] if step < 0 else edges[y, c + 1]
                    if crossed >= min_edge and crossed >= 2.0 * toward_bg:
                        out[y, x] = True
                        break
                if out[y, x]:
                    break
