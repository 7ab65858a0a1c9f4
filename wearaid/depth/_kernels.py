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
def _background_step(disp: NDArray[np.float32], y: int, x: int, step: int, jump: float,
                     reach: int, look_through: int, hole_px: int) -> int:
    """How many pixels from (y, x) along the row in direction ``step`` a farther surface
    begins, 0 when none does within ``reach``.

    It begins where the disparity drops by ``jump`` or more from one known pixel to the next
    (a slanted ground's gradual change is no edge) and stays down at the next known pixel
    (one low match is noise). A hole (unknown pixels) is looked through to its first known
    pixel, at most ``look_through`` away: the farther surface when that one is ``jump``
    lower, or when the hole is at least ``hole_px`` long (the band occluded in the other image,
    before a background too plain to match); a hole that ends on the same surface ends the
    search.
    """
    width = disp.shape[1]
    prev = disp[y, x]
    for k in range(1, reach + 1):
        c = x + step * k
        if c < 0 or c >= width:
            return 0
        v = disp[y, c]
        if np.isfinite(v):
            if v <= prev - jump:
                c2 = c + step
                while 0 <= c2 < width and abs(c2 - c) <= 2 and not np.isfinite(disp[y, c2]):
                    c2 += step
                if 0 <= c2 < width and abs(c2 - c) <= 2 and disp[y, c2] <= prev - jump:
                    return k
                return 0
            prev = v
            continue
        n = 0
        while 0 <= c < width and n < look_through and not np.isfinite(disp[y, c]):
            c += step
            n += 1
        if 0 <= c < width and np.isfinite(disp[y, c]) and disp[y, c] <= prev - jump:
            return k
        if n >= hole_px:
            return k
        return 0
    return 0


@_jit
def _edge(edges: NDArray[np.float32], y: int, c: int, step: int) -> float:
    """The intensity edge crossed stepping from column c - step to c (``edges[y, x]`` is the
    one between x - 1 and x)."""
    return float(edges[y, c] if step > 0 else edges[y, c + 1])


@_jit
def mark_fattened_rows(disp: NDArray[np.float32], edges: NDArray[np.float32], reach: int,
                       jump_px: float, jump_share: float, min_edge: float, look_through: int,
                       hole_px: int, out: NDArray[np.bool_]) -> None:
    """Set ``out`` where a pixel's disparity is borrowed from a nearer surface along its row.

    Parameters
    ----------
    disp : (H, W) float32, pixels, NaN unknown
    edges : (H, W) float32, the intensity change between each pixel and the one left of it
    reach : how far from a depth edge fattening is sought (about half the matching window)
    jump_px, jump_share : a depth edge is a drop in disparity of at least
        max(jump_px, jump_share x the pixel's disparity)
    min_edge : the intensity change that counts as an object's outline
    look_through, hole_px : see :func:`_background_step`
    out : (H, W) bool, set (never cleared) where the pixel is fattened
    """
    height, width = disp.shape
    for y in range(height):
        for x in range(width):
            a = disp[y, x]
            if not np.isfinite(a):
                continue
            jump = max(jump_px, jump_share * a)
            floor = a - jump
            for step in (-1, 1):
                k_bg = _background_step(disp, y, x, step, jump, reach, look_through, hole_px)
                if k_bg == 0:
                    continue
                # An outline between the pixel and the background: the pixel is the object's.
                toward_bg = 0.0
                for k in range(1, k_bg + 1):
                    toward_bg = max(toward_bg, _edge(edges, y, x + step * k, step))
                if toward_bg >= min_edge:
                    continue
                # An outline on the other side, before the disparity drops there: the pixel
                # is background beside the object, carrying the object's disparity.
                for k in range(1, reach + 1):
                    c = x - step * k
                    if c < 0 or c >= width:
                        break
                    v = disp[y, c]
                    if np.isfinite(v) and v < floor:
                        break
                    e = _edge(edges, y, c, -step)
                    if e >= min_edge and e >= 2.0 * toward_bg:
                        out[y, x] = True
                        break
                if out[y, x]:
                    break
