"""Settings of the eyepiece capture and the IMU."""

from __future__ import annotations

from dataclasses import dataclass

from wearaid.schema import param


@dataclass(frozen=True)
class CameraConfig:
    """Which stereo camera backend is used and how it is opened."""

    backend: str = param("opencv", help="stereo camera backend: sim, opencv or replay")
    calibration: str = param("", help="path of the stereo calibration YAML (opencv, replay)")


@dataclass(frozen=True)
class ImuConfig:
    """Which IMU backend gives the gravity-up vector."""

    backend: str = param("none", help="IMU backend: sim or none (up estimated from the data)")
