"""A Linux IIO accelerometer and gyroscope as files: what a kernel driver shows in sysfs."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from wearaid.capture.iio import STANDARD_GRAVITY_MPS2
from wearaid.planes.geometry import up_from_pitch

ACCEL_SCALE = 0.002394  # m/s² per count: a BMI160 at +-8 g
GYRO_SCALE = 0.001065  # rad/s per count: +-2000 deg/s
#: an IMU mounted x forward, y left, z up; rows: the camera's x (right), y (down), z (forward)
MOUNT = ((0.0, -1.0, 0.0), (0.0, 0.0, -1.0), (1.0, 0.0, 0.0))


def write_accel(device: Path, accel_mps2: np.ndarray) -> None:
    for axis, value in zip("xyz", accel_mps2, strict=True):
        (device / f"in_accel_{axis}_raw").write_text(f"{round(value / ACCEL_SCALE)}\n")


def make_device(root: Path, index: int, name: str, accel_mps2: np.ndarray,
                gyro: bool = True) -> Path:
    """An IIO device folder as a kernel driver lays it out."""
    device = root / f"iio:device{index}"
    device.mkdir(parents=True)
    (device / "name").write_text(name + "\n")
    (device / "in_accel_scale").write_text(f"{ACCEL_SCALE}\n")
    write_accel(device, accel_mps2)
    if gyro:
        (device / "in_anglvel_scale").write_text(f"{GYRO_SCALE}\n")
        for axis in "xyz":
            (device / f"in_anglvel_{axis}_raw").write_text("0\n")
    return device


def still_gravity(pitch_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """The up in the camera frame of an eyepiece pitched down by ``pitch_deg``, and what the
    accelerometer of MOUNT reads then (+g along up, in the IMU's axes)."""
    up_cam = up_from_pitch(pitch_deg)
    up_imu = np.array(MOUNT).T @ up_cam
    return up_cam, STANDARD_GRAVITY_MPS2 * up_imu
