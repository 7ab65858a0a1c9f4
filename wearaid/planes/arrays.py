"""Faster equivalents of numpy calls that the planes stage makes every frame.

At 320x240 the stage has some 15 ms; numpy's general paths cost milliseconds of it on arrays of
tens of thousands of points. Each function here gives numpy's own answer: ``gather`` exactly,
``percentiles`` and ``median`` to rounding (numpy's "linear" method, interpolated in float64
where numpy interpolates float32 input in float32).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray


def gather(
    points: NDArray[np.float32], where: NDArray[np.bool_] | NDArray[np.intp]
) -> NDArray[np.float32]:
    """(N, 3) the points of an organized cloud at ``where``: an (H, W) mask, or flat pixel
    indices, in their order.

    The same as ``points[mask]`` or ``points.reshape(-1, 3)[idx]``, whose fancy indexing of
    3-vectors is 6-9x slower than ``np.take`` (half a 320x240 cloud: 1.8 against 0.2 ms).
    """
    idx = np.flatnonzero(where) if where.dtype == np.bool_ else where
    return np.take(points.reshape(-1, 3), idx, axis=0)


def percentiles(values: NDArray[np.floating], qs: Sequence[float]) -> NDArray[np.float64]:
    """``np.percentile(values, qs)`` (linear interpolation between order statistics), by one
    sort: numpy 2's vectorised sort beats the partition that ``np.percentile`` makes (25,000
    float32 depths: 0.26 against 0.63 ms). ``values`` must be finite and not empty."""
    ordered = np.sort(np.asarray(values).ravel()).astype(np.float64)
    last = len(ordered) - 1
    at = np.asarray(qs, dtype=np.float64) / 100.0 * last
    below = np.floor(at).astype(np.intp)
    above = np.minimum(below + 1, last)
    frac = at - below
    return np.asarray(ordered[below] + (ordered[above] - ordered[below]) * frac,
                      dtype=np.float64)


def median(values: NDArray[np.floating]) -> float:
    """``np.median(values)`` by one sort (25,000 float32: 0.17 against 0.35 ms). ``values``
    must be finite and not empty."""
    ordered = np.sort(np.asarray(values).ravel())
    half = len(ordered) // 2
    if len(ordered) % 2:
        return float(ordered[half])
    return float(np.mean(ordered[half - 1:half + 1]))
