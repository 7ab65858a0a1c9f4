"""The pair's disparity offset, read off the ground against gravity.

A right camera turned about its y axis since calibration (a yaw) adds one offset to every
disparity (0.1 degree: 0.43 px at the eyepiece's 246 px focal length). Rows do not show it, so
the row alignment (``wearaid.depth.alignment``) cannot; the depth it biases grows with distance,
and at 0.2 degrees the hazards' heights are 8 cm further off (docs/notes/session16.md).

A ground plane stays a plane under an offset but tilts. In inverse depth over the normalised
image coordinates, ``1/Z = a X + b Y + c``; gravity ``n`` (unit, up, camera frame) and the
camera's height ``h`` make the ground ``(a, b, c) = -n / h``, and an offset ``delta`` (px) adds
``delta / (f B)`` to ``c`` alone. So ``1/h`` follows from ``a`` and ``b``, and the offset from
``c``. One frame's reading spreads by half a pixel or more (the IMU's own error: a degree of
pitch is 0.36 px at 30 degrees and 1.65 m), and a slope in the walking direction reads as an
offset too (the simulated ramp: +0.5 px over its walk), so a stream keeps the median of many
frames, and reports it: the offset is measured, not undone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from wearaid.depth.config import DepthConfig


def ground_offset_px(
    normal: NDArray[np.float64], offset: float, up: NDArray[np.float64], fb_px_m: float
) -> float | None:
    """The disparity offset (px) that leaves the ground plane ``normal . P + offset = 0``
    (camera frame) square to gravity ``up`` (unit), for a pair of focal length times baseline
    ``fb_px_m``; None where the plane or the view cannot tell (the plane through the camera, or
    the camera looking straight down, where gravity lies along the optical axis)."""
    across = float(up[0] ** 2 + up[1] ** 2)
    if abs(offset) < 1e-6 or across < 1e-3:
        return None
    abc = -np.asarray(normal, dtype=np.float64) / offset  # the plane in inverse depth
    inv_height = -(up[0] * abc[0] + up[1] * abc[1]) / across
    return float(fb_px_m * (abc[2] + up[2] * inv_height))


@dataclass(frozen=True)
class OffsetState:
    """What a stream knows of its pair's disparity offset: the latest frames' readings, oldest
    first, their median once ``offset_min_frames`` are in (``estimate``, px), and whether it
    lies beyond ``offset_max_px`` (``drifted``)."""

    measured: tuple[float, ...] = ()
    estimate: float | None = None
    drifted: bool = False


def update_offset(state: OffsetState, measured: float | None, config: DepthConfig) -> OffsetState:
    """The stream's offset after one more frame's reading (None: the frame gave none)."""
    if measured is None:
        return state
    history = (*state.measured, measured)[-config.offset_history:]
    if len(history) < config.offset_min_frames:
        return OffsetState(history)
    estimate = float(np.median(history))
    return OffsetState(history, estimate, abs(estimate) > config.offset_max_px)
