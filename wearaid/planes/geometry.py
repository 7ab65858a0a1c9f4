"""Gravity and the body frame (DESIGN.md, "Conventions").

Camera frame: OpenCV's (x right, y down, z forward). Body frame: origin on the ground straight
below the camera, y up, z the horizontal projection of the optical axis, x right.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from wearaid.errors import DataError


def unit(vector: NDArray[np.float64] | list[float] | tuple[float, ...], name: str = "vector") -> (
    NDArray[np.float64]
):
    """``vector`` normalised; a DataError naming ``name`` unless a finite non-zero 3-vector."""
    arr = np.asarray(vector, dtype=np.float64).reshape(-1)
    norm = float(np.linalg.norm(arr)) if arr.shape == (3,) else 0.0
    if arr.shape != (3,) or not np.all(np.isfinite(arr)) or norm < 1e-9:
        raise DataError(f"{name}: expected a finite non-zero 3-vector, got {vector!r}")
    return arr / norm


def valid_points(points: NDArray[np.float32]) -> NDArray[np.bool_]:
    """(H, W) True where an organized cloud's point is finite and in front of the camera.

    The same as ``isfinite(points).all(axis=2) & (z > 0)``, without its strided reduction (7x
    faster at 320x240).
    """
    z = points[..., 2]
    valid: NDArray[np.bool_] = (np.isfinite(points[..., 0]) & np.isfinite(points[..., 1])
                                & (z > 0) & (z < np.inf))
    return valid


def up_from_pitch(pitch_deg: float) -> NDArray[np.float64]:
    """The up vector in the camera frame of a level camera pitched down by ``pitch_deg``."""
    p = math.radians(pitch_deg)
    return np.array([0.0, -math.cos(p), -math.sin(p)])


def body_rotation(up: NDArray[np.float64]) -> NDArray[np.float64]:
    """(3, 3) rotation whose rows are the body axes x, y, z expressed in the camera frame.

    ``p_body = R @ p_cam + [0, camera_height, 0]``.
    """
    y_axis = unit(up, "up")
    forward = np.array([0.0, 0.0, 1.0]) - y_axis[2] * y_axis
    if np.linalg.norm(forward) < 1e-6:  # looking straight down: use the image's top as forward
        forward = np.array([0.0, -1.0, 0.0]) - y_axis[1] * y_axis
    z_axis = forward / np.linalg.norm(forward)
    x_axis = np.cross(z_axis, y_axis)
    return np.stack([x_axis, y_axis, z_axis])


def to_body(
    points: NDArray[np.floating], rotation: NDArray[np.float64], camera_height_m: float
) -> NDArray[np.float64]:
    """Camera-frame points (..., 3) to the body frame."""
    out = np.asarray(points, dtype=np.float64) @ rotation.T
    out[..., 1] += camera_height_m
    return out


def bearing_deg(x_right: NDArray[np.float64] | float, z_forward: NDArray[np.float64] | float) -> (
    NDArray[np.float64]
):
    """Bearing in the horizontal plane: 0 ahead, positive to the right, in (-180, 180]."""
    b = np.degrees(np.arctan2(x_right, z_forward))
    return np.where(b <= -180.0, b + 360.0, b)
