"""Pictures of what the eyepiece saw: planes tinted by class, hazards marked and named."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from wearaid.capture.base import LABEL_HORIZONTAL, LABEL_OTHER, LABEL_VERTICAL
from wearaid.pipeline import FrameResult

#: BGR tints: horizontal red, vertical blue, other green (as the seed's figures).
_TINT = {LABEL_HORIZONTAL: (40, 40, 230), LABEL_VERTICAL: (230, 90, 30),
         LABEL_OTHER: (60, 200, 60)}


def _project(result: FrameResult, x: float, y_rel: float, z: float) -> tuple[int, int] | None:
    cam = result.model.body_rotation.T @ np.array([x, y_rel, z])
    if cam[2] <= 0.05:
        return None
    K = result.depth.K
    u = K[0, 0] * cam[0] / cam[2] + K[0, 2]
    v = K[1, 1] * cam[1] / cam[2] + K[1, 2]
    h, w = result.depth.left.shape
    if not (-w <= u <= 2 * w and -h <= v <= 2 * h):
        return None
    return round(u), round(v)


def annotate(result: FrameResult, scale: int = 2, expected: list[Any] | None = None) -> (
    NDArray[np.uint8]
):
    """The frame's left image with planes tinted and hazards marked, as BGR uint8."""
    grey = result.depth.left
    img = cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR).astype(np.float32)
    for label, colour in _TINT.items():
        mask = result.model.labels == label
        img[mask] = 0.6 * img[mask] + 0.4 * np.array(colour, np.float32)
    img = np.asarray(cv2.resize(img.astype(np.uint8), None, fx=scale, fy=scale,
                                interpolation=cv2.INTER_NEAREST))
    cam_h = result.model.camera_height_m if math.isfinite(result.model.camera_height_m) else 1.6
    for e in expected or []:
        p = _project(result, e.x_m, -cam_h, e.z_m)
        if p is not None:
            cv2.circle(img, (p[0] * scale, p[1] * scale), 6, (200, 200, 200), 1, cv2.LINE_AA)
    for h in result.hazards:
        b = math.radians(h.bearing_deg)
        x, z = h.distance_m * math.sin(b), h.distance_m * math.cos(b)
        lift = h.height_m if h.type.value in ("obstacle", "head_obstacle", "wall") else 0.0
        p = _project(result, x, -cam_h + max(lift, 0.0) * 0.5, z)
        text = f"{h.type.value} {h.distance_m:.1f}m"
        if h.steps:
            text += f" x{h.steps}"
        if p is None:
            continue
        pt = (int(np.clip(p[0] * scale, 0, img.shape[1] - 1)),
              int(np.clip(p[1] * scale, 0, img.shape[0] - 1)))
        cv2.drawMarker(img, pt, (0, 255, 255), cv2.MARKER_TILTED_CROSS, 14, 2)
        cv2.putText(img, text, (pt[0] + 8, pt[1] - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    (0, 255, 255), 1, cv2.LINE_AA)
    cv2.putText(img, f"t={result.source_t_s:5.2f}s  {result.timings_ms['total']:.0f} ms",
                (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    return np.asarray(img, dtype=np.uint8)


class WalkOverlay:
    """Writes an annotated image sequence of a walk (``000000.png``, ...) into a folder."""

    def __init__(self, folder: Path, every: int = 1) -> None:
        self.folder = folder
        self.every = max(1, every)
        folder.mkdir(parents=True, exist_ok=True)
        self.count = 0

    def add(self, result: FrameResult, expected: list[Any] | None = None) -> None:
        """Draw and write one frame (every ``every``-th)."""
        if self.count % self.every == 0:
            cv2.imwrite(str(self.folder / f"{result.index:06d}.png"),
                        annotate(result, expected=expected))
        self.count += 1
