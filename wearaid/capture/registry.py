"""The camera and IMU backends that config can name."""

from __future__ import annotations

from typing import Any

from wearaid.capture.base import Imu, StereoCamera
from wearaid.registry import load_backend

#: camera.backend -> factory ``(config: Config, **options) -> StereoCamera``
CAMERA_BACKENDS = {
    "sim": "wearaid.sim.camera:open_sim_camera",
    "opencv": "wearaid.capture.opencv:open_opencv_camera",
    "replay": "wearaid.capture.replay:open_replay_camera",
}

#: imu.backend -> factory ``(config: Config, **options) -> Imu | None``; sim and replay take
#: ``camera=`` (the camera whose frames they accompany)
IMU_BACKENDS = {
    "iio": "wearaid.capture.iio:open_iio_imu",
    "sim": "wearaid.sim.camera:open_sim_imu",
    "none": "wearaid.capture.imu:open_no_imu",
    "replay": "wearaid.capture.imu:open_replay_imu",
}


def open_camera(config: Any, **options: Any) -> StereoCamera:
    """Open the stereo camera that ``config.camera.backend`` names."""
    factory = load_backend("camera.backend", config.camera.backend, CAMERA_BACKENDS)
    camera: StereoCamera = factory(config, **options)
    return camera


def open_imu(config: Any, **options: Any) -> Imu | None:
    """Open the IMU that ``config.imu.backend`` names (None for ``none``)."""
    factory = load_backend("imu.backend", config.imu.backend, IMU_BACKENDS)
    imu: Imu | None = factory(config, **options)
    return imu
