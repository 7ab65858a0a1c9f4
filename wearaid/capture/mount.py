"""The IMU's mounting checked against the ground: ``wearaid imu --calibrate``.

Walking on level ground, the ground plane's normal (from the planes stage, in the camera's
frame) is gravity; the IMU's up should be the same vector. Over many frames their mean
directions give the rotation that takes the IMU's up onto the ground's: the correction of
``imu.iio.camera_from_imu``. Only the part of a mounting error that tilts the up can be seen
this way (a turn about gravity itself leaves the up where it was), and that is the part the
planes stage uses.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from wearaid.errors import DataError


@dataclass(frozen=True)
class MountCorrection:
    """What a walk on level ground says of the IMU's mounting.

    Attributes
    ----------
    rotation : (3, 3) the rotation taking the IMU's up onto the ground's, camera frame
        (``rotation @ camera_from_imu`` is the corrected mounting)
    rotation_vector_deg : (3,) the same as axis times angle, degrees about the camera's x
        (pitch), y and z
    angle_deg : its angle: how far the mounting was off
    frames : the frame pairs it rests on
    residual_deg : (frames,) each pair's angle after the correction (the scatter of both)
    """

    rotation: NDArray[np.float64]
    rotation_vector_deg: NDArray[np.float64]
    angle_deg: float
    frames: int
    residual_deg: NDArray[np.float64]


def rotation_vector_between(a: NDArray[np.float64], b: NDArray[np.float64]) -> (
    NDArray[np.float64]
):
    """The smallest rotation taking unit vector ``a`` onto unit vector ``b``, as axis times
    angle (radians)."""
    axis = np.cross(a, b)
    s = float(np.linalg.norm(axis))
    if s < 1e-12:
        return np.zeros(3)
    out: NDArray[np.float64] = axis / s * math.atan2(s, float(a @ b))
    return out


def rotation_between(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """The smallest rotation (3, 3) taking unit vector ``a`` onto unit vector ``b``."""
    matrix, _ = cv2.Rodrigues(rotation_vector_between(a, b))
    return np.asarray(matrix, dtype=np.float64)


def mount_correction(imu_ups: Sequence[NDArray[np.float64]],
                     ground_normals: Sequence[NDArray[np.float64]],
                     min_frames: int = 10) -> MountCorrection:
    """The correction of the IMU's mounting from pairs of (IMU up, ground normal).

    Raises
    ------
    DataError
        Fewer than ``min_frames`` pairs (no level ground seen long enough).
    """
    if len(imu_ups) != len(ground_normals):
        raise ValueError("imu_ups and ground_normals: one of each per frame")
    if len(imu_ups) < min_frames:
        raise DataError(f"imu calibration: {len(imu_ups)} frames with level ground near the "
                        f"walker, at least {min_frames} needed: walk on level, open ground")
    imu = np.asarray(imu_ups, dtype=np.float64)
    ground = np.asarray(ground_normals, dtype=np.float64)
    imu /= np.linalg.norm(imu, axis=1, keepdims=True)
    ground /= np.linalg.norm(ground, axis=1, keepdims=True)
    mean_imu = imu.mean(axis=0)
    mean_ground = ground.mean(axis=0)
    vector = np.degrees(rotation_vector_between(mean_imu / np.linalg.norm(mean_imu),
                                                mean_ground / np.linalg.norm(mean_ground)))
    matrix, _ = cv2.Rodrigues(np.radians(vector))
    rotation = np.asarray(matrix, dtype=np.float64)
    cos = np.clip(np.einsum("ij,ij->i", imu @ rotation.T, ground), -1.0, 1.0)
    return MountCorrection(rotation=rotation, rotation_vector_deg=vector,
                           angle_deg=float(np.linalg.norm(vector)), frames=len(imu),
                           residual_deg=np.degrees(np.arccos(cos)))
